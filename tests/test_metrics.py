"""Evaluation metrics (training/metrics.py; paper §4.2, DESIGN §10): FMD, GANimator
diversity and coverage, foot contacts / skating and jitter."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from motions_runtime.bodyparts import body_parts
from motions_runtime.canonical import canonical_skeleton
from motions_runtime.errors import MotionsError
from motions_runtime.features import character_length
from motions_runtime.motion import Motion
from motions_training import metrics as M

from conftest import shared


# ----------------------------------------------------------------------------- FMD
def _exact_moments(rng, n, mean, var):
    """n samples whose sample mean and (unbiased) covariance are exactly mean, diag(var)."""
    x = rng.standard_normal((n, len(mean)))
    x -= x.mean(0)
    x = x @ np.linalg.inv(np.linalg.cholesky(np.cov(x, rowvar=False))).T
    return x * np.sqrt(var) + mean


def test_fmd_self_and_same_distribution(rng):
    a = rng.standard_normal((500, 16))
    assert M.frechet_distance(a, a) < 1e-6
    b = rng.standard_normal((20000, 4))
    c = rng.standard_normal((20000, 4))
    assert M.frechet_distance(b, c) < 0.01


def test_fmd_grows_with_mean_shift(rng):
    a = rng.standard_normal((20000, 4))
    b = rng.standard_normal((20000, 4))
    d = np.array([0.6, 0.0, 0.8, 0.0])  # unit direction
    vals = [M.frechet_distance(a, b + s * d) for s in (0.0, 1.0, 2.0)]
    assert vals[0] < vals[1] < vals[2]
    assert vals[1] == pytest.approx(1.0, abs=0.05)
    assert vals[2] == pytest.approx(4.0, abs=0.08)


def test_fmd_known_answer_diagonal(rng):
    # mu_a = 0, mu_b = (1, 2); S_a = diag(1, 4), S_b = diag(4, 9):
    # |dmu|^2 = 5, tr = (1 + 4 - 2*2) + (4 + 9 - 2*6) = 2  ->  7.
    a = _exact_moments(rng, 300, np.zeros(2), np.array([1.0, 4.0]))
    b = _exact_moments(rng, 400, np.array([1.0, 2.0]), np.array([4.0, 9.0]))
    assert M.frechet_distance(a, b) == pytest.approx(7.0, abs=1e-9)
    assert M.frechet_from_stats(np.zeros(2), np.diag([1.0, 4.0]), np.array([1.0, 2.0]),
                                np.diag([4.0, 9.0])) == pytest.approx(7.0, abs=1e-12)
    mu, cov = M.gaussian_fit(b)
    np.testing.assert_allclose(mu, [1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(cov, np.diag([4.0, 9.0]), atol=1e-9)


def test_fmd_fewer_samples_than_dims_and_bad_shapes(rng):
    a, b = rng.standard_normal((5, 40)), rng.standard_normal((7, 40)) + 1.0
    d = M.frechet_distance(a, b)
    assert np.isfinite(d) and d > 10.0  # mean shift of 1 in 40 dims dominates
    assert M.frechet_distance(a, a) < 1e-4
    with pytest.raises(MotionsError):
        M.frechet_distance(a, rng.standard_normal((7, 39)))
    with pytest.raises(MotionsError):
        M.frechet_distance(a[:1], b)
    with pytest.raises(MotionsError):
        M.gaussian_fit(np.zeros(5))


# ----------------------------------------------------------------------------- diversity
def _smooth_features(rng, n=150, d=12):
    """A smooth random trajectory (like per-frame motion features)."""
    return np.cumsum(rng.standard_normal((n, d)), axis=0) * 0.1


def test_diversity_of_source_itself_is_zero(rng):
    src = _smooth_features(rng)
    assert abs(M.global_diversity(src, src)) < 1e-9
    assert abs(M.local_diversity(src, src)) < 1e-9
    assert M.coverage([src], src) == 1.0


def test_diversity_of_shuffled_copy_is_positive(rng):
    src = _smooth_features(rng)
    shuffled = src[rng.permutation(len(src))]
    assert M.global_diversity(shuffled, src) > 0.1
    assert M.local_diversity(shuffled, src) > 0.1
    # a short, reversed clip covers few source windows; a tight threshold covers none
    assert M.coverage([src[::-1][:40]], src) < 0.5
    assert M.coverage([shuffled], src, threshold=1e-6) == 0.0


def test_glo_d_of_concatenated_source_pieces(rng):
    src = _smooth_features(rng)
    gen = np.concatenate([src[90:130], src[10:45], src[50:85]])  # 40 + 35 + 35 frames
    assert abs(M.global_diversity(gen, src)) < 1e-9
    # pieces shorter than 30 frames cannot be matched exactly by >= 30-frame segments
    short = np.concatenate([src[100:120], src[10:30], src[60:80]])
    assert M.global_diversity(short, src) > 1e-3
    assert M.global_diversity(short, src, min_segment=20) < 1e-9
    # Loc-D: windows that straddle a cut do not occur in the source, but most windows do
    assert 0.0 < M.local_diversity(gen, src) < M.local_diversity(src[rng.permutation(150)], src)


def test_glo_d_brute_force_small(rng):
    """The DP against an exhaustive search over tilings on a tiny case."""
    src, gen = rng.standard_normal((9, 3)), rng.standard_normal((8, 3))
    c = M.cost_matrix(gen, src).astype(np.float64)
    m = 3

    def best(i):  # min cost of tiling gen frames [i, T)
        if i == len(gen):
            return 0.0
        out = np.inf
        for length in range(m, len(gen) - i + 1):
            for k in range(len(src) - length + 1):
                cost = sum(c[i + j, k + j] for j in range(length))
                out = min(out, cost + best(i + length))
        return out

    assert M.global_diversity(gen, src, min_segment=m) == pytest.approx(best(0) / len(gen), rel=1e-6)
    # short clips: the segment minimum falls to min(T, S); an untileable length still works
    assert np.isfinite(M.global_diversity(gen[:5], src, min_segment=30))
    assert np.isfinite(M.global_diversity(rng.standard_normal((45, 3)), rng.standard_normal((40, 3))))


def test_diversity_bad_shapes(rng):
    with pytest.raises(MotionsError):
        M.global_diversity(rng.standard_normal((40, 3)), rng.standard_normal((40, 4)))
    with pytest.raises(MotionsError):
        M.local_diversity(rng.standard_normal(40), rng.standard_normal((40, 1)))


def test_diversity_long_clips_bounded_memory_and_time(rng):
    t = s = 2000
    gen, src = rng.standard_normal((t, 147)), rng.standard_normal((s, 147))
    tracemalloc.start()
    t0 = time.perf_counter()
    glo = M.global_diversity(gen, src)
    loc = M.local_diversity(gen, src)
    elapsed = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert np.isfinite(glo) and np.isfinite(loc) and glo > 0 and loc > 0
    c_bytes = t * s * 4  # the float32 cost matrix
    assert peak < c_bytes + 24e6, f"peak {peak / 1e6:.0f} MB"
    assert elapsed < 20.0  # ~1-2 s on one core; generous for a loaded CI box


# ----------------------------------------------------------------------------- physics
def _static(frames=30, fps=30.0, velocity=(0.0, 0.0, 0.0)):
    sk = canonical_skeleton()
    t = np.arange(frames)[:, None] / fps
    root = sk.offsets[0] + t * np.asarray(velocity)
    return Motion(sk, np.tile(sk.rest_rot, (frames, 1, 1)), root, fps, "static")


def test_foot_skating_planted_and_sliding():
    still = _static()
    feet = body_parts(still.skeleton).feet
    assert len(feet) == 2
    assert M.foot_contacts(still).all()
    assert M.foot_skating(still) == pytest.approx(0.0, abs=1e-12)
    slide = _static(velocity=(0.3, 0.0, 0.4))  # 0.5 m/s horizontally
    expected = 0.5 / character_length(slide.skeleton)
    assert M.foot_skating(slide) == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(M.foot_skating(slide, per_frame=True), expected, rtol=1e-9)
    # the same slide with a speed test on contacts: no foot counts as in contact
    assert M.foot_skating(slide, speed_tol=0.5 * expected) == 0.0
    assert M.foot_skating(slide, feet=[]) == 0.0


def test_foot_contacts_height_rule():
    m = _static(frames=20, velocity=(0.0, 0.0, 0.0))
    lift = np.zeros((20, 3))
    lift[10:, 1] = 0.5  # the whole body rises 0.5 m half-way: feet leave their lowest height
    m = m.replace(root_pos=m.root_pos + lift)
    c = M.foot_contacts(m)
    assert c.shape == (20, 2) and c[:10].all() and not c[10:].any()
    assert np.isnan(M.foot_skating(m, per_frame=True)[10:]).all()


def test_jitter_constant_velocity_and_noise(rng):
    steady = _static(velocity=(1.0, 0.2, -0.5))
    assert M.jitter(steady) < 1e-9
    noisy = steady.replace(root_pos=steady.root_pos + rng.normal(0, 0.01, steady.root_pos.shape))
    j = M.jitter(noisy)
    assert j > 1.0
    assert M.jitter(noisy, per_frame=True).shape == (28,)


def test_metrics_on_real_horse_walk():
    from motions_runtime.formats import load_motion

    m = load_motion(shared("characters", "zeroad", "horse.glb"), "walk")
    feet = body_parts(m.skeleton).feet
    assert len(feet) >= 2
    c = M.foot_contacts(m)
    assert c.shape == (m.num_frames, len(feet)) and c.any()
    s, j = M.foot_skating(m), M.jitter(m)
    assert np.isfinite(s) and s >= 0.0 and np.isfinite(j) and j > 0.0
    assert M.foot_skating(m, per_frame=True).shape == (m.num_frames - 1,)


def test_metrics_import_without_torch():
    import subprocess
    import sys
    from pathlib import Path

    code = "import motions_training.metrics as m, numpy as np; x = np.eye(3); print(m.frechet_distance(x, x))"
    r = subprocess.run([sys.executable, str(Path(__file__).with_name("torchless.py")), "-c", code],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
