"""GenMM (Li et al., SIGGRAPH 2023, "Example-based Motion Synthesis via Generative Motion
Matching"), implemented from the paper's description: a training-free baseline that makes
new motion out of one example by multi-scale patch nearest-neighbour matching and blending.

    example features X (F, D)  ──► pyramid X_1 .. X_S (linear resampling in time,
                                    coarsest ≈ ``coarse_patches`` × ``patch_size`` frames,
                                    each level 1 / ``pyr_factor`` longer)
    Z_1 = (1 − noise) · resample(X_1 or the guide, T_1) + noise · N(0, 1)
                                    (the random initial guess: pure noise by default)
    per level s:  Z_s = resample(Z_{s-1}, T_s);  ``steps`` times:
        match:  every patch of Z_s (``patch_size`` consecutive frames, stride 1) picks its
                nearest example patch under the normalised distance
                    D̃_ij = D_ij / (alpha + min_k D_kj)                  (paper Eq. 2)
                (D = mean squared difference of the flattened patches; the denominator is
                the completeness term: an example patch that no synthesised patch is near
                yet looks closer, so every part of the example gets used)
        blend:  every frame = the mean of the matched patches' values that cover it
    → Z_S (T, D)

It works on the character's *normalised* features (``motions_runtime.features``:
6-D joint rotations and the root's vx, vz, y, standardised per channel by
:class:`~motions_runtime.features.NormStats`), so every channel weighs the same in the
patch distance. ``genmm_generate`` is the algorithm on feature arrays; ``genmm_clips``
runs it on ``Motion`` clips.

Harmonisation (how the evaluation's "GenMM" baseline takes a style prompt, the patch
analogue of SinMDM's ILVR): with a ``guide`` the coarsest level starts from the guide
(the character's source clip) instead of the example, so the output keeps the guide's
coarse timing and is made of the example's (the style motion's) patches.

numpy only (no torch); one clip of a few hundred frames takes well under a second on one
core (docs/results.md gives the measured wall time).
"""

from __future__ import annotations

import logging
import numpy as np

from motions_runtime.errors import MotionsError
from motions_runtime.spec import CANONICAL_FPS
from motions_runtime.features import NormStats, character_length, features_to_motion, motion_to_features
from motions_runtime.motion import Motion

log = logging.getLogger(__name__)

__all__ = ["GenMMError", "genmm_clips", "genmm_generate", "match_and_blend", "nearest_patch_distance",
           "pyramid_lengths", "resample_time"]

#: the paper's settings
PATCH_SIZE = 11
ALPHA = 0.01
STEPS = 3
PYR_FACTOR = 0.75
COARSE_PATCHES = 5.0


class GenMMError(MotionsError):
    """GenMM cannot run on these inputs."""


def pyramid_lengths(length: int, coarse_ratio: float, pyr_factor: float = PYR_FACTOR) -> list[int]:
    """Lengths of the temporal pyramid, coarsest first, ending at ``length``: the coarsest
    is ``round(length · coarse_ratio)``, each next one ``1 / pyr_factor`` times longer
    (at least one frame more). ``coarse_ratio >= 1`` gives the single level ``[length]``."""
    if not 0.0 < pyr_factor < 1.0:
        raise GenMMError(f"pyr_factor must be in (0, 1), got {pyr_factor}")
    lengths = [max(1, int(round(length * min(coarse_ratio, 1.0))))]
    while lengths[-1] < length:
        lengths.append(max(lengths[-1] + 1, int(round(lengths[-1] / pyr_factor))))
    lengths[-1] = length
    return lengths


def resample_time(x: np.ndarray, length: int) -> np.ndarray:
    """Linear resampling of (F, D) along time to (length, D); first and last frames are kept
    (align-corners)."""
    f = x.shape[0]
    if length == f:
        return x.copy()
    if f == 1:
        return np.repeat(x, length, axis=0)
    pos = np.linspace(0.0, f - 1, length)
    i0 = np.minimum(np.floor(pos).astype(int), f - 2)
    w = (pos - i0)[:, None]
    return x[i0] * (1.0 - w) + x[i0 + 1] * w


def _patches(x: np.ndarray, p: int) -> np.ndarray:
    """(F, D) → (F - p + 1, p · D): every window of ``p`` frames, flattened."""
    win = np.lib.stride_tricks.sliding_window_view(x, p, axis=0)     # (F-p+1, D, p)
    return np.ascontiguousarray(win.transpose(0, 2, 1)).reshape(win.shape[0], -1)


def _sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean squared difference between rows of a (n1, d) and b (n2, d) → (n1, n2)."""
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.maximum(d, 0.0) / a.shape[1]


def match_and_blend(z: np.ndarray, example_patches: np.ndarray, patch_size: int, alpha: float) -> np.ndarray:
    """One match-and-blend step (module docstring): (T, D) → (T, D)."""
    t, d = z.shape
    dist = _sq_dist(_patches(z, patch_size), example_patches)          # (T-p+1, N)
    nn = np.argmin(dist / (alpha + dist.min(axis=0, keepdims=True)), axis=1)
    chosen = example_patches[nn].reshape(len(nn), patch_size, d)       # (T-p+1, p, D)
    out = np.zeros_like(z)
    count = np.zeros((t, 1))
    for k in range(patch_size):                                         # patch i covers frames i..i+p-1
        out[k:k + len(nn)] += chosen[:, k]
        count[k:k + len(nn)] += 1.0
    return out / count


def genmm_generate(source_feats: np.ndarray, frames: int, rng: np.random.Generator, *,
                   patch_size: int = PATCH_SIZE, alpha: float = ALPHA, steps: int = STEPS,
                   pyr_factor: float = PYR_FACTOR, coarse_patches: float = COARSE_PATCHES,
                   noise: float = 1.0, levels: int | None = None,
                   guide: np.ndarray | None = None) -> np.ndarray:
    """GenMM synthesis (module docstring) of ``frames`` frames from one example.

    Args:
        source_feats: (F, D) example features, normalised (about unit scale per channel).
        frames: T, the output length (>= ``patch_size``).
        rng: the random initial guess's generator (the only randomness).
        patch_size: frames per patch (paper: 11; odd or even both work).
        alpha: the completeness weight of the normalised distance (paper: 0.01).
        steps: match-and-blend iterations per pyramid level (paper: 3).
        pyr_factor: length ratio between consecutive levels (paper: 0.75).
        coarse_patches: the coarsest example level is this many patches long (paper: 5);
            an example shorter than that has one level.
        noise: the coarsest initial guess is ``(1 - noise) · start + noise · N(0, 1)``, where
            ``start`` is the coarsest example (or the guide) stretched to the output's
            coarsest length: 1 (default) is the paper's random initial guess (unit noise is
            the scale of normalised features), 0 a deterministic start.
        levels: keep only the finest ``levels`` pyramid levels (None: all; 1: full
            resolution only).
        guide: optional (G, D) features (same normalisation) that the coarsest level starts
            from instead of the example (harmonisation).

    Returns:
        (frames, D) float64 features in the example's normalisation.

    Raises:
        GenMMError: the example or the output is shorter than a patch, or bad settings.
    """
    x = np.asarray(source_feats, np.float64)
    if x.ndim != 2 or not np.all(np.isfinite(x)):
        raise GenMMError(f"GenMM: source features must be a finite (F, D) array, got shape {x.shape}")
    if patch_size < 1 or x.shape[0] < patch_size or frames < patch_size:
        raise GenMMError(f"GenMM: the example ({x.shape[0]} frames) and the output ({frames}) must be at least "
                         f"one patch ({patch_size} frames) long")
    if not (alpha > 0 and steps >= 1 and 0.0 <= noise <= 1.0):
        raise GenMMError(f"GenMM: need alpha > 0, steps >= 1, noise in [0, 1]; got {alpha}, {steps}, {noise}")
    f = x.shape[0]
    src_len = pyramid_lengths(f, coarse_patches * patch_size / f, pyr_factor)
    if levels is not None:
        if levels < 1:
            raise GenMMError(f"GenMM: levels must be >= 1, got {levels}")
        src_len = src_len[-levels:]
    syn_len = [max(patch_size, int(round(frames * n / f))) for n in src_len[:-1]] + [frames]
    example_patches = [_patches(resample_time(x, n), patch_size) for n in src_len]
    if guide is None:
        z = resample_time(resample_time(x, src_len[0]), syn_len[0])     # the coarsest example, stretched
    else:
        g = np.asarray(guide, np.float64)
        if g.ndim != 2 or g.shape[1] != x.shape[1] or g.shape[0] < 2 or not np.all(np.isfinite(g)):
            raise GenMMError(f"GenMM: the guide must be a finite (G >= 2, {x.shape[1]}) array, got {g.shape}")
        z = resample_time(g, syn_len[0])
    if noise > 0:
        z = (1.0 - noise) * z + noise * rng.standard_normal(z.shape)
    for lvl, (n_syn, patches) in enumerate(zip(syn_len, example_patches)):
        if lvl > 0:
            z = resample_time(z, n_syn)
        for _ in range(steps):
            z = match_and_blend(z, patches, patch_size, alpha)
    log.debug("GenMM: example levels %s, output levels %s", src_len, syn_len)
    return z


def nearest_patch_distance(generated: np.ndarray, source: np.ndarray, patch_size: int = PATCH_SIZE) -> float:
    """Mean over the generated clip's patches of the mean squared difference to the nearest
    source patch, (T, D) and (F, D) features: 0 when every patch is copied from the source."""
    return float(_sq_dist(_patches(np.asarray(generated, np.float64), patch_size),
                          _patches(np.asarray(source, np.float64), patch_size)).min(axis=1).mean())


def genmm_clips(example: Motion, frames: int, variations: int, seed: int, *, guide: Motion | None = None,
                fps: float = CANONICAL_FPS, **kw) -> list[Motion]:
    """``variations`` GenMM clips of ``frames`` frames at ``fps`` on the example's skeleton.

    Features: ``motion_to_features`` in character lengths, normalised by
    :class:`NormStats` fitted on the example (and the ``guide``, a clip on the same
    skeleton, when given). Seed ``i`` of the variations uses
    ``np.random.default_rng([seed, i])``. ``kw`` goes to :func:`genmm_generate`.
    """
    sk = example.skeleton
    if guide is not None and guide.skeleton.num_joints != sk.num_joints:
        raise GenMMError(f"GenMM: the guide has {guide.skeleton.num_joints} joints, the example {sk.num_joints}")
    unit = character_length(sk)
    feats = motion_to_features(example.resample(fps), unit)
    g = None if guide is None else motion_to_features(guide.resample(fps), unit)
    stats = NormStats.fit([feats] + ([g] if g is not None else []))
    xn = stats.normalize(feats)
    gn = None if g is None else stats.normalize(g)
    out = []
    for i in range(variations):
        z = genmm_generate(xn, frames, np.random.default_rng([seed, i]), guide=gn, **kw)
        out.append(features_to_motion(stats.denormalize(z), sk, fps, unit, name=f"genmm-{i}"))
    return out

