"""The evaluation harness: ranking, ILVR, the classifiers, SinMDM, and
``motions-eval --quick`` end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from motions_runtime import diffusion as dif
from motions_runtime.errors import MotionsError

REPO = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- ILVR
def test_temporal_lowpass_keeps_constants_and_removes_alternation():
    const = np.full((2, 37, 3), 1.5)
    assert np.allclose(dif.temporal_lowpass(const, 4), 1.5)
    alt = np.where(np.arange(40) % 2 == 0, 1.0, -1.0)[None, :, None] * np.ones((1, 1, 2))
    assert np.abs(dif.temporal_lowpass(alt, 4)).max() < 1e-12
    x = np.random.default_rng(0).standard_normal((1, 20, 2))
    assert np.array_equal(dif.temporal_lowpass(x, 1), x)
    with pytest.raises(MotionsError):
        dif.temporal_lowpass(x, 0)


def test_ilvr_guide_replaces_low_frequencies_and_keeps_high_ones():
    rng = np.random.default_rng(0)
    sched = dif.cosine_schedule(1000)
    t = np.arange(64)[None, :, None]
    ref = np.sin(2 * np.pi * t / 64.0) * np.ones((1, 1, 3))                 # slow
    x = 3.0 + np.where(t % 2 == 0, 0.5, -0.5) * np.ones((2, 1, 3))          # offset + fast
    out = dif.ilvr_guide(ref, sched, 8, np.random.default_rng(1))(x, 0)
    lp = dif.temporal_lowpass
    # low band now the (almost noise-free at t=0) reference's; high band untouched
    assert np.abs(lp(out, 8) - lp(ref * np.sqrt(sched.alpha_bar(0)), 8)).max() < 0.1
    assert np.allclose(out - lp(out, 8), x - lp(x, 8), atol=0.1)
    # ``stop_below`` leaves the late steps free
    free = dif.ilvr_guide(ref, sched, 8, rng, stop_below=10)(x, 5)
    assert np.array_equal(free, x)


def test_sample_guide_is_called_and_shape_checked():
    sched = dif.cosine_schedule(100)
    calls = []

    def guide(x, t_prev):
        calls.append(t_prev)
        return x

    dif.sample(lambda x, t: np.zeros_like(x), sched, (1, 8, 2), sampler=dif.Sampler.DDIM, steps=5,
               rng=np.random.default_rng(0), guide=guide)
    assert len(calls) == 4 and min(calls) >= 0           # every step but the last
    with pytest.raises(MotionsError, match="guide returned shape"):
        dif.sample(lambda x, t: np.zeros_like(x), sched, (1, 8, 2), sampler=dif.Sampler.DDIM, steps=3,
                   rng=np.random.default_rng(0), guide=lambda x, t: x[:, :4])


# ----------------------------------------------------------------------------- ranking
def test_mean_ranks_known_answer():
    from motions_training.evaluation import RANKED, bootstrap_best, mean_ranks

    def row(m, src, **v):
        base = {k: 0.0 for k in RANKED}
        return {"method": m, "source": src, "prompt": "p"} | base | v

    rows = [row("a", "s1", content_fmd=1.0, style_fmd=1.0, glo_d=2.0),
            row("b", "s1", content_fmd=2.0, style_fmd=2.0, glo_d=1.0),
            row("a", "s2", content_fmd=1.0),
            row("b", "s2", content_fmd=3.0)]
    overall, by = mean_ranks(rows, ["a", "b"])
    assert by["a"]["content_fmd"] == 1.0 and by["b"]["content_fmd"] == 2.0
    assert by["a"]["glo_d"] == 1.25 and by["b"]["glo_d"] == 1.75       # higher is better; a tie in s2
    assert by["a"]["foot_skating"] == 1.5                                 # all ties share the mean rank
    assert overall["a"] < overall["b"]

    # a wins every group: best in every resampling
    assert bootstrap_best(rows, ["a", "b"], n=50) == {"a": 1.0, "b": 0.0}
    # one group each: {s1, s1} (p = 1/4) a alone, {s2, s2} b alone, mixed (1/2) a tie for both
    split = [row("a", "s1", content_fmd=1.0), row("b", "s1", content_fmd=2.0),
             row("a", "s2", content_fmd=2.0), row("b", "s2", content_fmd=1.0)]
    boot = bootstrap_best(split, ["a", "b"], n=400)
    assert abs(boot["a"] - 0.75) < 0.1 and abs(boot["b"] - 0.75) < 0.1


# ----------------------------------------------------------------------------- job plan
def test_plan_jobs_groups_style_motions_and_puts_long_trainings_first():
    from motions_training.evaluation import EvalConfig
    from motions_training.evaluation.protocol import PROBE_METHOD, build_prompts
    from motions_training.evaluation.runner import plan_jobs

    cfg = EvalConfig(sources=("human_walk",), methods=("motions", "sinmdm", "genmm", "genmm_star"), styles=("old",),
                     prompt_kinds=("motion", "text", "text_unseen"), probe_bundles=("wuson-walk",),
                     probe_species=("wolf_walk",))
    prompts = build_prompts(cfg)
    # both texts retrieve the same bank window: one SinMDM / GenMM job serves them
    info = {"old/text": {"style_motion": "bank window 3 (old)"}, "old/text_unseen": {"style_motion": "bank window 3 (old)"}}
    jobs = plan_jobs(cfg, prompts, info)
    assert jobs[0].method == PROBE_METHOD and jobs[0].source == "wolf_walk" and jobs[0].prompts == ("old/text",)
    assert jobs[1].method == "motions"
    by = {}
    for j in jobs:
        by.setdefault(j.method, []).append(j.prompts)
    for m in ("sinmdm", "genmm"):
        assert sorted(by[m]) == [("old/motion",), ("old/text", "old/text_unseen")]
    assert by["genmm_star"] == [("old/motion", "old/text", "old/text_unseen")]
    assert by["bundle"] == [("old/text",)]


# ----------------------------------------------------------------------------- classifiers
def test_classifier_separates_separable_data_and_descriptor_is_fixed_length():
    from motions_runtime.canonical import canonical_skeleton
    from motions_runtime.motion import Motion
    from motions_training.evaluation import Classifier, motion_descriptor

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(-2, 1, (40, 5)), rng.normal(2, 1, (40, 5))])
    y = np.repeat([0, 1], 40)
    c = Classifier(["a", "b"]).fit(x, y)
    assert c.accuracy(x, y) > 0.95
    sk = canonical_skeleton()
    for f in (12, 60):
        q = np.zeros((f, sk.num_joints, 4))
        q[..., 3] = 1
        d = motion_descriptor(Motion(sk, q, np.zeros((f, 3)) + [0, 0.9, 0], 30.0))
        assert d.shape == (2 * (sk.num_joints * 6 + 3) + 2 * sk.num_joints,)


# ----------------------------------------------------------------------------- SinMDM
def test_sinmdm_trains_and_samples_with_ilvr(tmp_path):
    from motions_runtime.formats import load_motion
    from motions_training.sinmdm import load_sinmdm, sample_sinmdm, train_sinmdm
    from motions_training.train_character import CharacterTrainConfig

    m = load_motion(REPO / "data/characters/zeroad/chicken.glb", "walk")
    cfg = CharacterTrainConfig(model="tiny", steps=3, batch=2, log_every=1)
    path = train_sinmdm(tmp_path / "run", m, cfg)
    model, extra = load_sinmdm(path)
    assert extra.step == 3 and len((tmp_path / "run" / "log.jsonl").read_text().splitlines()) == 3
    out = sample_sinmdm(model, extra, frames=40, variations=2, steps=3, reference=m)
    assert len(out) == 2 and out[0].num_frames == 40 and out[0].skeleton.names == m.skeleton.names
    assert all(np.isfinite(o.local_rot).all() for o in out)
    assert all(o.translated == m.translated for o in out) and m.translated  # the chicken's animated translations
    with pytest.raises(MotionsError):
        load_sinmdm(tmp_path / "missing.safetensors")


# ----------------------------------------------------------------------------- end to end
def test_motions_eval_quick_writes_results_and_pictures(tmp_path):
    from motions_training.evaluation import BASELINE_SET, METHODS, METRICS
    from motions_training.evaluation.cli import main

    out, docs = tmp_path / "work", tmp_path / "docs"
    assert main(["--quick", "--out", str(out), "--docs", str(docs)]) == 0
    js = json.loads((docs / "results-quick.json").read_text())
    assert set(js["mean_rank"]) == set(METHODS)
    assert {"motions", "sinmdm", "sinmdm_star", "genmm", "genmm_star"} <= set(js["mean_rank"])
    base = js["mean_rank_vs_baselines"]
    assert set(base) == set(BASELINE_SET) and abs(np.mean(list(base.values())) - (len(BASELINE_SET) + 1) / 2) < 1e-9
    sources = {r["source"] for r in js["rows"]}
    assert sources == {"human_walk", "chicken_walk"}
    # the source itself through the action classifier: a human source's content accuracy
    ref = js["source_reference"]
    assert 0.0 <= ref["human_walk"]["content_acc"] <= 1.0 and "content_acc" not in ref["chicken_walk"]
    assert {r["prompt_kind"] for r in js["rows"]} == {"motion", "text_unseen"}
    assert len(js["rows"]) == len(METHODS) * 2 * 2
    for r in js["rows"]:
        assert {"method", "source", "prompt_kind"} <= set(r)
        assert all(np.isfinite(r[k]) for k in METRICS), r
        assert r["samples"] == 2 and r["frames"] >= 2 * 19
    # SinMDM* and GenMM* ignore the prompt; SinMDM (style motion + ILVR) does not copy the source
    for m in ("sinmdm_star", "genmm_star"):
        star = [r for r in js["rows"] if r["method"] == m and r["source"] == "human_walk"]
        assert star[0]["glo_d"] == star[1]["glo_d"]
    # GenMM's wall time is in the job log and the report
    genmm_jobs = [j for j in js["jobs"] if j["method"] in ("genmm", "genmm_star")]
    assert genmm_jobs and all(j["seconds_per_clip"] > 0 and j["steps"] == 0 for j in genmm_jobs)
    # the probe: per (source, method, prompt), and the study (a committed bundle, a default-preset species)
    probe = js["probe"]
    g = probe["methods"]["chicken_walk"]["genmm_star"]
    assert set(g["prompts"]) == {"old/motion", "old/text_unseen"}
    assert {"speed_ratio", "spread_ratio", "seed_distance"} <= set(g["prompts"]["old/motion"])
    assert g["style_separation"] == 0.0            # the same samples for both prompts
    assert set(probe["study"]) == {"wuson-walk", "chicken_walk"}
    assert all(np.isfinite(f["speed_ratio"]) for s in probe["study"].values() for f in s["prompts"].values())
    for m in METHODS:
        png = docs / f"results-quick-{m}.png"
        assert png.exists() and png.stat().st_size > 5000
    md = (docs / "results-quick.md").read_text()
    assert "## Human (canonical) sources" in md and "## Non-human sources" in md and "Best balance" in md
    assert "## Wall time per method" in md and "## The motion probe" in md and "| genmm |" in md
    # resumable: a second run trains nothing and gives the same rows
    jobs_before = (out / "jobs.jsonl").read_text()
    assert main(["--quick", "--out", str(out), "--docs", str(docs)]) == 0
    assert (out / "jobs.jsonl").read_text() == jobs_before
    js2 = json.loads((docs / "results-quick.json").read_text())
    assert [r["content_fmd"] for r in js2["rows"]] == [r["content_fmd"] for r in js["rows"]]


def test_motions_eval_rejects_unknown_names(tmp_path, capsys):
    from motions_training.evaluation import EvalConfig, EvalError, evaluate

    with pytest.raises(EvalError, match="unknown source"):
        evaluate(EvalConfig(sources=("nope",)), tmp_path, tmp_path, REPO / "models/style/model.safetensors", "x")


def test_committed_run_is_reused_only_when_trained_with_the_default_preset():
    """The probe study reuses models/characters/<species>-walk only for the same clip, the
    same stage-1 model and the default preset (bookkeeping fields aside)."""
    from dataclasses import replace

    from motions_training.evaluation.methods import committed_run
    from motions_training.evaluation.protocol import REPO, SOURCES

    style = REPO / "models" / "style" / "model.safetensors"
    src = SOURCES["wolf_walk"]
    assert committed_run(src, style) == REPO / "models" / "characters" / "wolf-walk"
    assert committed_run(replace(src, animation="idle"), style) is None       # another clip
    assert committed_run(src, REPO / "models" / "style" / "other.safetensors") is None
    assert committed_run(SOURCES["deer_walk"], style) is None                  # no committed run
    # the chicken's walk (a 19-frame cycle) now trains at 38 fps: its 30-fps run is not the default
    import json

    run = REPO / "models" / "characters" / "chicken-walk"
    if json.loads((run / "config.json").read_text())["train"]["fps"] == 30.0:
        assert committed_run(SOURCES["chicken_walk"], style) is None


def test_samples_of_a_model_at_another_rate_are_brought_to_the_protocol_rate():
    """A model trained at 17 fps (a long cycle) is asked for the protocol's 30-fps length in
    its own frames, and its samples come back at 30 fps and exactly that length."""
    from motions_training.evaluation.methods import at_protocol_rate, model_frames
    from motions_runtime.canonical import canonical_skeleton
    from motions_runtime.motion import Motion

    assert model_frames(218, 17.0) == 124 and model_frames(218, 30.0) == 218 and model_frames(4, 10.0) == 8
    sk = canonical_skeleton()
    q = np.tile(sk.rest_rot[None], (124, 1, 1))
    out = at_protocol_rate([Motion(sk, q, np.zeros((124, 3)), 17.0)], 218)
    assert out[0].fps == 30.0 and out[0].num_frames == 218


def test_motions_eval_seed_flag_reaches_the_protocol(tmp_path, monkeypatch):
    """``--seed`` replicates the whole protocol (training, prompt bank, sampling): the
    config that ``evaluate`` receives carries it; without the flag it is the protocol's 0."""
    from motions_training import evaluation
    from motions_training.evaluation.cli import main

    seen = []

    def fake(cfg, out, docs, *a, **k):
        seen.append(cfg)
        return {"mean_rank": {}}

    monkeypatch.setattr(evaluation, "evaluate", fake)
    assert main(["--quick", "--seed", "3", "--out", str(tmp_path), "--docs", str(tmp_path)]) == 0
    assert main(["--quick", "--out", str(tmp_path), "--docs", str(tmp_path)]) == 0
    assert [c.seed for c in seen] == [3, 0]
