"""GenMM (runtime/matching.py): known answers of the patch pyramid, match-and-blend and the
whole synthesis on the bundled sample clips."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO


def _features(path: str, animation: str | None):
    from motions_runtime.features import NormStats, character_length, motion_to_features
    from motions_runtime.formats import load_motion

    m = load_motion(REPO / path, animation).resample(30.0)
    x = motion_to_features(m, character_length(m.skeleton))
    return m, NormStats.fit([x]).normalize(x).astype(np.float64)


def test_pyramid_lengths_and_resampling_known_answers():
    from motions_runtime.matching import pyramid_lengths, resample_time

    assert pyramid_lengths(109, 55 / 109) == [55, 73, 97, 109]
    assert pyramid_lengths(39, 55 / 39) == [39]                 # shorter than five patches: one level
    assert pyramid_lengths(10, 0.1, 0.9) == [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    x = np.arange(5.0)[:, None] * [1.0, -2.0]
    assert np.allclose(resample_time(x, 9), np.arange(0, 4.5, 0.5)[:, None] * [1.0, -2.0])
    assert np.array_equal(resample_time(x, 5), x)


def test_match_and_blend_copies_the_only_patch():
    from motions_runtime.matching import _patches, match_and_blend

    ex = np.linspace(0, 1, 3)[:, None] * np.ones((1, 2))       # one 3-frame patch
    out = match_and_blend(np.random.default_rng(0).standard_normal((3, 2)), _patches(ex, 3), 3, 0.01)
    assert np.allclose(out, ex)
    const = np.ones((12, 4)) * 0.7                               # every patch of a constant clip is constant
    assert np.allclose(match_and_blend(np.zeros((20, 4)), _patches(const, 5), 5, 0.01), 0.7)


def test_zero_noise_single_level_reproduces_the_source():
    from motions_runtime.matching import genmm_generate

    _, x = _features("data/characters/wuson/Testwuson.glb", "Wuson_Walk")
    y = genmm_generate(x, x.shape[0], np.random.default_rng(0), noise=0.0, levels=1)
    assert np.abs(y - x).max() < 1e-9
    # the same through the guide path (harmonisation with the example itself)
    g = genmm_generate(x, x.shape[0], np.random.default_rng(0), noise=0.0, levels=1, guide=x)
    assert np.abs(g - x).max() < 1e-9


@pytest.mark.parametrize("path,anim", [("data/characters/wuson/Testwuson.glb", "Wuson_Walk"),
                                       ("data/characters/zeroad/chicken.glb", "walk")])
def test_generated_patches_are_near_the_source_and_seeds_differ(path, anim):
    from motions_runtime.matching import genmm_generate, nearest_patch_distance

    _, x = _features(path, anim)
    a = genmm_generate(x, 2 * x.shape[0], np.random.default_rng(0))
    b = genmm_generate(x, 2 * x.shape[0], np.random.default_rng(1))
    assert a.shape == (2 * x.shape[0], x.shape[1])
    noise = np.random.default_rng(2).standard_normal(a.shape)
    shuffled = x[np.random.default_rng(3).permutation(x.shape[0])]
    # every 11-frame patch is close to a source patch (blending leaves a small residue;
    # measured 0.08 Wuson, 0.13 chicken, against 1.6 / 1.2 for noise and 1.2 / 0.46 for
    # the source's frames shuffled) ...
    near = nearest_patch_distance(a, x)
    assert near < 0.12 * nearest_patch_distance(noise, x) and near < 0.5 * nearest_patch_distance(shuffled, x)
    # ... and two seeds are different clips (measured: about the source's own spread)
    assert np.abs(a - b).mean() > 0.5 * np.abs(x - x.mean(0)).mean()
    assert np.array_equal(a, genmm_generate(x, 2 * x.shape[0], np.random.default_rng(0)))     # seeded


def test_genmm_clips_makes_motions_on_the_skeleton_and_refuses_bad_input():
    from motions_runtime.formats import load_motion
    from motions_runtime.matching import GenMMError, genmm_clips, genmm_generate

    m = load_motion(REPO / "data/characters/zeroad/chicken.glb", "walk")
    ms = genmm_clips(m, 30, 2, seed=0)
    assert len(ms) == 2 and ms[0].num_frames == 30 and ms[0].skeleton.names == m.skeleton.names
    assert all(np.isfinite(c.local_rot).all() for c in ms)
    assert not np.allclose(ms[0].local_rot, ms[1].local_rot)
    with pytest.raises(GenMMError, match="at least one patch"):
        genmm_generate(np.zeros((8, 3)), 20, np.random.default_rng(0))
    with pytest.raises(GenMMError, match="noise"):
        genmm_generate(np.zeros((20, 3)), 20, np.random.default_rng(0), noise=2.0)
    with pytest.raises(GenMMError, match="guide"):
        genmm_generate(np.zeros((20, 3)), 20, np.random.default_rng(0), guide=np.zeros((20, 4)))


def _rhythm(m, period: float) -> float:
    """The clip's joint-rotation autocorrelation at one cycle of the source (best lag within
    +-15 %), over its own power: 1 for a loop played over and over."""
    from motions_runtime import rotations as rot

    q = rot.q_continuous(m.local_rot, axis=0)
    x = q.reshape(q.shape[0], -1)
    x = x - x.mean(0)
    f, power = x.shape[0], np.mean(np.sum(x * x, 1))
    lags = range(int(0.85 * period), int(1.15 * period) + 1)
    return max(float(np.sum(x[:-k] * x[k:]) / (f - k) / power) for k in lags)


def test_the_matching_engine_keeps_a_one_stride_loop_in_step():
    """The spearman's walk is one 49-frame stride that loops. The paper's GenMM joins its
    35 patches out of step (autocorrelation at one stride, four seeds of three strides:
    measured 0.03, no rhythm left); matched as a loop with its phase channel (the engine's
    settings) the clips keep the stride (0.59) and seeds still differ."""
    from motions_runtime.formats import load_motion
    from motions_runtime.matching import genmm_clips, is_loop, matching_motions

    walk = load_motion(REPO / "data/characters/zeroad/human_male_spearman.glb", "walk").resample(30.0)
    assert is_loop(walk) and not is_loop(walk.slice(0, 30))
    frames = 3 * walk.num_frames
    engine = matching_motions(walk, "neutral", frames=frames, variations=4, seed=0, intensity=0.0)
    paper = genmm_clips(walk, frames, 4, seed=0)
    ours, theirs = (np.mean([_rhythm(c, walk.num_frames) for c in cs]) for cs in (engine, paper))
    assert ours > 0.45 and theirs < 0.2, (ours, theirs)
    assert not np.allclose(engine[0].local_rot, engine[1].local_rot, atol=1e-3)
