"""Warm start of a character's TSD model from other characters' trained models
(``train_character.warm_start``, ``motions-train character --init-from``) and the CPU-time
budget and snapshots (``--max-cpu-minutes``, ``--snapshot-cpu-minutes``), on the tiny preset
over a random tiny style model with real canonical statistics (tests/conftest.py)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import REPO  # noqa: E402

WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
FOX = REPO / "data" / "characters" / "zeroad" / "fox.glb"


class _HashText:
    """A stand-in text encoder: a fixed random unit vector per phrase (no model loaded)."""

    dim = 384

    def encode_text(self, texts):
        out = np.stack([np.random.default_rng(abs(hash(t)) % 2**32).standard_normal(self.dim) for t in texts])
        return (out / np.linalg.norm(out, axis=1, keepdims=True)).astype(np.float32)


@pytest.fixture(scope="module")
def prompts(tiny_style_model, tmp_path_factory):
    """prompts.npz of the tiny style model (the real operators' windows, stand-in texts)."""
    from motions_training.style_model import load_checkpoint, style_norm
    from motions_training.train_character import build_prompt_set, default_prompt_sources

    sm, extra = load_checkpoint(tiny_style_model)
    ps = build_prompt_set(sm, style_norm(extra, tiny_style_model), default_prompt_sources(REPO / "data")[:1],
                          _HashText())
    path = tmp_path_factory.mktemp("prompts") / "prompts.npz"
    ps.save(path)
    return path


def _train(run, source, style, prompts, *extra: str) -> int:
    from motions_training.cli import main

    run.mkdir(parents=True, exist_ok=True)
    if not (run / "prompts.npz").exists():
        shutil.copy(prompts, run / "prompts.npz")
    return main(["--threads", "1", "character", str(source), "--out", str(run), "--style-model", str(style),
                 "--batch", "2", "--no-probe", *extra])


@pytest.fixture(scope="module")
def sources(tmp_path_factory, tiny_style_model, prompts):
    """Two trained tiny Wuson models of different seeds (the pool)."""
    root = tmp_path_factory.mktemp("pool")
    out = []
    for seed in (0, 1):
        run = root / f"wuson-{seed}"
        assert _train(run, WUSON, tiny_style_model, prompts, "--animation", "Wuson_Walk", "--config", "tiny",
                      "--steps", "3", "--seed", str(seed)) == 0
        out.append(run / "model.safetensors")
    return out


def _state(path):
    from safetensors.torch import load_file

    return load_file(str(path))


def _fresh(skeleton_file, style_path, seed=5):
    from motions_runtime.features import FeatureLayout
    from motions_training.ship import choose_clip
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import CharacterTrainConfig
    from motions_training.tsd_model import TSDModel, tsd_config

    motion = choose_clip(skeleton_file, None).motion
    sm, _ = load_checkpoint(style_path)
    torch.manual_seed(seed)
    over = CharacterTrainConfig(model="tiny").tsd_overrides(FeatureLayout.for_motion(motion))
    cfg = tsd_config("tiny", motion.skeleton.num_joints, canonical_dim=sm.decoder.config.dim, **over)
    return TSDModel(cfg, motion.skeleton.adjacency(), sm.decoder)


def test_shared_tensors_are_the_sources_and_per_skeleton_ones_stay_fresh(sources, tiny_style_model):
    from motions_training.train_character import is_per_skeleton, shared_tensor_names, warm_start

    src = _state(sources[0])
    warm, cold = _fresh(WUSON, tiny_style_model), _fresh(WUSON, tiny_style_model)   # same seed, same init
    names = warm_start(warm, [sources[0]])
    w, c = dict(warm.named_parameters()), dict(cold.named_parameters())
    assert names["copied"] == shared_tensor_names(warm) and len(names["copied"]) > 50
    assert {"decoder.tet.tokens", "decoder.heads.weight", "encoder.in_proj.weight"} <= set(names["fresh"])
    for n in names["copied"]:
        assert torch.equal(w[n], src[n]), n
    changed = [n for n in names["copied"] if not torch.equal(c[n], src[n])]
    assert len(changed) > 0.8 * len(names["copied"])        # the copy did something
    for n in names["fresh"]:
        assert is_per_skeleton(n, warm.config)
        assert torch.equal(w[n], c[n]), n                     # as initialised
        if n != "decoder.tet.gcl.adjacency" and "detail" not in n:
            assert not torch.equal(w[n], src[n]), n           # not the source's


def test_another_skeleton_gets_the_mean_of_several_sources(sources, tiny_style_model):
    from motions_training.train_character import warm_start

    fox = _fresh(FOX, tiny_style_model)
    a, b = _state(sources[0]), _state(sources[1])
    names = warm_start(fox, sources)
    p = dict(fox.named_parameters())
    assert p["decoder.tet.tokens"].shape[0] != a["decoder.tet.tokens"].shape[0]    # other joints
    for n in names["copied"]:
        torch.testing.assert_close(p[n], (a[n] + b[n]) / 2, rtol=0, atol=1e-6)
    assert any(not torch.equal(a[n], b[n]) for n in names["copied"])


def test_cli_records_the_warm_start_resumes_and_refuses_another_size(sources, tiny_style_model, prompts, tmp_path,
                                                                       capsys):
    from motions_training.train_character import TSD_FORMAT, read_safetensors

    run = tmp_path / "fox"
    assert _train(run, FOX, tiny_style_model, prompts, "--config", "tiny", "--steps", "2",
                  "--init-from", str(sources[0]), "--init-from", str(sources[1])) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert len(cfg["init_from"]) == 2 and cfg["init_from"][0].endswith("model.safetensors")
    _, _, extra, _ = read_safetensors(run / "model.safetensors", (TSD_FORMAT,))
    assert extra["init_from"] == [str(p) for p in sources] and extra["step"] == 2
    assert _train(run, FOX, tiny_style_model, prompts, "--resume", "--steps", "4") == 0
    _, _, extra, _ = read_safetensors(run / "checkpoint.safetensors", (TSD_FORMAT,))
    assert extra["step"] == 4 and json.loads((run / "config.json").read_text())["init_from"] == cfg["init_from"]

    # a checkpoint of another preset (the tiny pool into a run with 4 QnA blocks): one line naming it
    capsys.readouterr()
    bad = tmp_path / "fox-blocks"
    assert _train(bad, FOX, tiny_style_model, prompts, "--config", "tiny", "--qna-blocks", "4", "--steps", "2",
                  "--init-from", str(sources[0])) == 2
    err = capsys.readouterr().err.strip()
    assert str(sources[0]) in err and "not a model of this run's size" in err and len(err.splitlines()) == 1
    assert not (bad / "checkpoint.safetensors").exists()


def test_cpu_budget_stops_and_snapshots_are_saved(tiny_style_model, prompts, tmp_path):
    run = tmp_path / "wuson"
    # any step takes far more than 0.00001 CPU minutes (0.6 ms): one snapshot, then the stop
    assert _train(run, WUSON, tiny_style_model, prompts, "--animation", "Wuson_Walk", "--config", "tiny",
                  "--steps", "50", "--max-cpu-minutes", "0.00001", "--snapshot-cpu-minutes", "0.00001", "1000") == 0
    logs = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    from motions_training.train_character import TSD_FORMAT, read_safetensors

    _, _, extra, _ = read_safetensors(run / "snap-cpu1e-05.safetensors", (TSD_FORMAT,))
    assert extra["step"] == 1 and extra["cpu_minutes"] > 0
    _, _, extra, _ = read_safetensors(run / "model.safetensors", (TSD_FORMAT,))
    assert extra["step"] == 1 and not (run / "snap-cpu1000.safetensors").exists()
    assert logs == [] or logs[-1]["step"] == 1
