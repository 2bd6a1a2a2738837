"""The training-loop toolkit (training/loop.py) and the character spec (runtime/spec.py):
the loop's noising is the runtime's q_sample, configs and specs read back strictly, and a
2-process torchrun-style (gloo) run equals the single-process run with the same global
batch."""

import json
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import REPO


def test_noiser_equals_runtime_q_sample():
    from motions_runtime import diffusion as dif
    from motions_training.loop import Noiser

    sched = dif.cosine_schedule(1000)
    rng = np.random.default_rng(0)
    x0 = rng.standard_normal((5, 7, 11)).astype(np.float32)
    noise = rng.standard_normal(x0.shape).astype(np.float32)
    t = np.array([0, 1, 500, 998, 999])
    noiser = Noiser(sched)
    got = noiser(torch.from_numpy(x0), torch.from_numpy(t), torch.from_numpy(noise)).numpy()
    np.testing.assert_allclose(got, dif.q_sample(sched, x0, t, noise), rtol=1e-6, atol=1e-6)
    ts = noiser.timesteps(np.random.default_rng(1), 64)
    assert ts.dtype == torch.int64 and 0 <= int(ts.min()) and int(ts.max()) < 1000


def test_config_from_dict_refuses_unknown_and_names_missing_keys():
    from motions_training.loop import ConfigError, config_from_dict
    from motions_training.train_character import CharacterTrainConfig
    from motions_training.train_style import StyleTrainConfig

    for cls in (CharacterTrainConfig, StyleTrainConfig):
        d = cls().to_dict()
        assert config_from_dict(cls, d) == cls() == cls.from_dict(json.loads(json.dumps(d)))
        with pytest.raises(ConfigError, match="unknown keys \\['bogus'\\]"):
            cls.from_dict(d | {"bogus": 1})
        with pytest.raises(ConfigError, match="lacks keys \\['seed'\\]"):
            cls.from_dict({k: v for k, v in d.items() if k != "seed"})


def test_committed_run_configs_read_back_without_backfill():
    from motions_training.train_character import CharacterTrainConfig
    from motions_training.train_style import StyleTrainConfig

    for cfg in sorted((REPO / "models" / "characters").glob("*/config.json")):
        CharacterTrainConfig.from_dict(json.loads(cfg.read_text())["train"], str(cfg))
    StyleTrainConfig.from_dict(json.loads((REPO / "models" / "style" / "config.json").read_text())["train"])


def test_character_spec_round_trip_and_strict_keys():
    from motions_runtime.canonical import canonical_skeleton
    from motions_runtime.diffusion import Prediction, cosine_schedule
    from motions_runtime.features import FeatureLayout, NormStats
    from motions_runtime.spec import CharacterSpec, SpecError

    sk = canonical_skeleton()
    lay = FeatureLayout(sk.num_joints)
    spec = CharacterSpec(sk, lay, NormStats(np.zeros(lay.dim), np.ones(lay.dim)), cosine_schedule(1000), 30, 1.5,
                         Prediction.X0, 40, {"torso": ["pelvis"]})
    d = json.loads(json.dumps(spec.to_dict()))
    back = CharacterSpec.from_dict(d)
    assert back.to_dict() == spec.to_dict() and back.layout == lay and back.prediction is Prediction.X0
    with pytest.raises(SpecError, match="unknown keys \\['extra'\\]"):
        CharacterSpec.from_dict(d | {"extra": 1})
    with pytest.raises(SpecError, match="missing keys \\['fps'\\]"):
        CharacterSpec.from_dict({k: v for k, v in d.items() if k != "fps"})
    with pytest.raises(SpecError, match="norm stats have 3 channels"):
        CharacterSpec(sk, lay, NormStats(np.zeros(3), np.ones(3)), cosine_schedule(10), 30, 1, "x0", 40, {})
    man = spec.to_manifest() | {"character": {"source_frames": 40}}
    assert CharacterSpec.from_manifest(man).to_dict() == spec.to_dict()


# ----------------------------------------------------------------------------- torchrun
# The 2-process run, made so that it cannot flake (it aborted once on CI with SIGABRT and
# "terminate called without an active exception" right after gloo started: a C++ std::thread
# destroyed while still joinable, which is what a gloo rank does when its process exits
# without destroy_process_group, e.g. after failing to connect):
# - no port race: the parent process holds the TCPStore on a port the kernel picked (port 0)
#   for the whole run, and the ranks join it as clients (TORCHELASTIC_USE_AGENT_STORE, as
#   torchrun's agent does), instead of a port probed, released and re-bound later;
# - gloo binds to the loopback interface (GLOO_SOCKET_IFNAME=lo) instead of whatever address
#   the machine's hostname resolves to;
# - every rank destroys its process group on the way out, also after an error;
# - the run has a deadline (DDP_TIMEOUT_S) and its processes are killed past it; an abort by
#   SIGABRT is retried once in fresh processes on a fresh store, and named if it recurs.
DDP_TIMEOUT_S = 180.0


@dataclass(frozen=True)
class _Job:
    run: str
    world: int
    port: int


def _train_sinmdm(run: str) -> None:
    from pathlib import Path

    from motions_runtime.formats import load_motion
    from motions_training.sinmdm import train_sinmdm
    from motions_training.train_character import CharacterTrainConfig

    from motions_training.tsd_model import TSD_PRESETS

    motion = load_motion(REPO / "data" / "characters" / "wuson" / "Testwuson.glb", "Wuson_Walk")
    cfg = CharacterTrainConfig(model="tiny", steps=4, batch=4, crop=24, log_every=1, drop_path=0.0, warmup=2)
    # stochastic depth off (SinMDM takes it from the preset): the model's own randomness
    # differs between one and two processes
    qna = TSD_PRESETS["tiny"]["qna"]
    old, qna["drop_path"] = qna["drop_path"], 0.0
    try:
        train_sinmdm(Path(run), motion, cfg)
    finally:
        qna["drop_path"] = old


def _rank(rank: int, job: _Job) -> None:
    """One process of a torchrun-style job (the environment torchrun's agent sets)."""
    os.environ.update({"RANK": str(rank), "WORLD_SIZE": str(job.world), "LOCAL_RANK": str(rank),
                       "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(job.port),
                       "TORCHELASTIC_USE_AGENT_STORE": "True", "GLOO_SOCKET_IFNAME": "lo"})
    torch.set_num_threads(1)
    try:
        _train_sinmdm(job.run)
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def _run_two_ranks(run: Path, timeout_s: float) -> None:
    """Train ``_train_sinmdm`` in 2 gloo processes writing ``run``; raise what a rank raised
    (``ProcessRaisedException`` / ``ProcessExitedException``), fail the test past
    ``timeout_s`` seconds (killing both processes)."""
    from torch.distributed import TCPStore

    store = TCPStore("127.0.0.1", 0, 2, is_master=True, wait_for_workers=False)  # held until we return
    ctx = torch.multiprocessing.spawn(_rank, args=(_Job(str(run), 2, store.port),), nprocs=2, join=False)
    deadline = time.monotonic() + timeout_s
    try:
        while not ctx.join(timeout=max(0.5, deadline - time.monotonic())):
            if time.monotonic() >= deadline:
                pytest.fail(f"the 2-process gloo run did not finish within {timeout_s:.0f} s "
                            f"(store port {store.port}; both processes killed)")
    finally:
        for proc in ctx.processes:
            if proc.is_alive():
                proc.kill()
                proc.join(5)


@pytest.mark.slow
def test_two_gloo_processes_equal_one_process_with_the_same_global_batch(tmp_path, monkeypatch):
    from safetensors.torch import load_file
    from torch.multiprocessing import ProcessExitedException

    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(k, raising=False)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _train_sinmdm(str(tmp_path / "one"))
    finally:
        torch.set_num_threads(threads)
    for attempt in (1, 2):
        two = tmp_path / f"two-{attempt}"
        try:
            _run_two_ranks(two, DDP_TIMEOUT_S)
            break
        except ProcessExitedException as e:
            if e.signal_name != "SIGABRT" or attempt == 2:
                pytest.fail(f"gloo rank {e.error_index} (pid {e.error_pid}) died on attempt {attempt}: {e}")
            warnings.warn(f"gloo rank {e.error_index} aborted (SIGABRT) on attempt 1; retried once", stacklevel=1)
    one, two_log = ([json.loads(x) for x in (d / "log.jsonl").read_text().splitlines()] for d in (tmp_path / "one", two))
    assert [r["step"] for r in one] == [r["step"] for r in two_log] == [1, 2, 3, 4]
    np.testing.assert_allclose([r["loss"] for r in two_log], [r["loss"] for r in one], rtol=1e-4, atol=1e-5)
    w1 = load_file(str(tmp_path / "one" / "model.safetensors"))
    w2 = load_file(str(two / "model.safetensors"))
    assert w1.keys() == w2.keys()
    for k in w1:
        np.testing.assert_allclose(w2[k].numpy(), w1[k].numpy(), rtol=1e-4, atol=1e-5, err_msg=k)


def test_a_config_saved_before_the_later_fields_reads_as_it_was_trained(caplog):
    from motions_runtime.errors import MotionsError
    from motions_training.train_character import CharacterTrainConfig

    # a config.json from before commit 572fee9: no root weight, no foot-term options; one of
    # the morning of 2026-12-17 also lacks the swing term, the velocity term, wrapping crops
    # and the foot term
    d = CharacterTrainConfig().to_dict()
    for k in ("root_weight", "foot_weighting", "foot_grad"):
        d.pop(k)
    with caplog.at_level("WARNING"):
        cfg = CharacterTrainConfig.from_dict(d)
    assert (cfg.root_weight, cfg.foot_weighting, cfg.foot_grad) == (1.0, "uniform", "all")
    assert "root_weight=1.0" in caplog.text
    for k in ("nu_amp", "nu_vel", "cyclic", "nu_foot"):
        d.pop(k)
    cfg = CharacterTrainConfig.from_dict(d)
    assert (cfg.nu_amp, cfg.nu_vel, cfg.cyclic, cfg.nu_foot) == (0.0, 0.0, False, 0.0)
    d.pop("lr")   # not a later field: still refused, and named
    with pytest.raises(MotionsError, match="lacks keys \\['lr'\\]"):
        CharacterTrainConfig.from_dict(d)
