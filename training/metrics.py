"""Evaluation metrics (paper §4.2, Table 1; DESIGN §10). numpy + scipy only, no torch.

- Fréchet motion distance (FMD): Fréchet distance between Gaussian fits of two feature
  sets (the caller passes content or style features of the pre-trained encoder E).
- GANimator diversity (Li et al. 2022, §5): global diversity (Glo-D, a dynamic programme
  tiling the generated clip by source-aligned segments), local diversity (Loc-D, best
  alignment of short windows) and coverage. All use the per-frame cost
  ``C[i, k] = ||gen_i - src_k||`` on caller-given per-frame features; lower = closer to the
  source.
- Physical plausibility on any skeleton: foot contacts, foot skating and jitter, in
  character lengths (``motions_runtime.features.character_length``) per second (squared).

Memory stays bounded for long clips: ``C`` is built in row chunks (float32, T*S*4 bytes)
and window costs are sums of shifted diagonals of ``C``, taken a chunk of rows at a time.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence

import numpy as np
from scipy.spatial.distance import cdist

from motions_runtime.contacts import HEIGHT_TOL, LIFT_FRAC, foot_indices
from motions_runtime.contacts import foot_contacts as runtime_foot_contacts
from motions_runtime.errors import MotionsError
from motions_runtime.features import character_length
from motions_runtime.looping import jump_ratio, loop_poses, seam_ratios
from motions_runtime.motion import Motion

log = logging.getLogger(__name__)

_CHUNK_ELEMS = 1 << 19  # float64 elements per working block (4 MB)


# ----------------------------------------------------------------------------- FMD
def _features(x: np.ndarray, what: str, min_rows: int = 1) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise MotionsError(f"{what} must be a (N, D) array, got shape {x.shape}")
    if x.shape[0] < min_rows or x.shape[1] < 1:
        raise MotionsError(f"{what} needs at least {min_rows} row(s) and 1 column, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise MotionsError(f"{what} contains non-finite values")
    return x


def gaussian_fit(feats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and unbiased covariance (D, D) of features (N, D), N >= 2.

    Raises:
        MotionsError: not a finite 2-D array with at least 2 rows.
    """
    x = _features(feats, "feats", min_rows=2)
    return x.mean(axis=0), np.atleast_2d(np.cov(x, rowvar=False))


def _sqrtm_psd(s: np.ndarray) -> np.ndarray:
    """Square root of a symmetric PSD matrix by eigh (tiny negative eigenvalues clipped)."""
    w, v = np.linalg.eigh(0.5 * (s + s.T))
    return (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T


def frechet_from_stats(mu_a: np.ndarray, cov_a: np.ndarray, mu_b: np.ndarray, cov_b: np.ndarray) -> float:
    """Fréchet distance of two Gaussians: ||mu_a - mu_b||^2 + tr(S_a + S_b - 2 (S_a S_b)^1/2).

    tr((S_a S_b)^1/2) is computed as tr((S_a^1/2 S_b S_a^1/2)^1/2), both roots of symmetric
    PSD matrices (same eigenvalues, numerically stable). Result clipped at 0.
    """
    mu_a, mu_b = np.asarray(mu_a, np.float64), np.asarray(mu_b, np.float64)
    cov_a, cov_b = np.asarray(cov_a, np.float64), np.asarray(cov_b, np.float64)
    ra = _sqrtm_psd(cov_a)
    inner = ra @ cov_b @ ra
    tr_sqrt = float(np.sqrt(np.clip(np.linalg.eigvalsh(0.5 * (inner + inner.T)), 0.0, None)).sum())
    d = float(np.sum((mu_a - mu_b) ** 2) + np.trace(cov_a) + np.trace(cov_b) - 2.0 * tr_sqrt)
    return max(d, 0.0)


def frechet_distance(a: np.ndarray, b: np.ndarray, eps: float = 1e-6) -> float:
    """Fréchet (motion) distance between Gaussian fits of features a (N, D) and b (M, D).

    Paper §4.2 FMD (content or style features of E). When a covariance is singular or
    ill-determined (N <= D or M <= D, or an eigenvalue below ``eps``), ``eps * I`` is added
    to both covariances, so N < D gives a finite value. Units: squared feature units.

    Raises:
        MotionsError: not 2-D, fewer than 2 rows, or different feature sizes D.
    """
    a = _features(a, "a", min_rows=2)
    b = _features(b, "b", min_rows=2)
    if a.shape[1] != b.shape[1]:
        raise MotionsError(f"feature sizes differ: a is {a.shape}, b is {b.shape}")
    mu_a, cov_a = gaussian_fit(a)
    mu_b, cov_b = gaussian_fit(b)
    d = a.shape[1]
    small = min(len(a), len(b)) <= d
    if small or min(np.linalg.eigvalsh(cov_a)[0], np.linalg.eigvalsh(cov_b)[0]) < eps:
        cov_a = cov_a + eps * np.eye(d)
        cov_b = cov_b + eps * np.eye(d)
    return frechet_from_stats(mu_a, cov_a, mu_b, cov_b)


# ----------------------------------------------------------------------------- diversity
def _pair(gen: np.ndarray, src: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g = _features(gen, "gen")
    s = _features(src, "src")
    if g.shape[1] != s.shape[1]:
        raise MotionsError(f"feature sizes differ: gen is {g.shape}, src is {s.shape}")
    return g, s


def cost_matrix(gen: np.ndarray, src: np.ndarray) -> np.ndarray:
    """Per-frame cost C (T, S) float32, C[i, k] = ||gen_i - src_k|| (Euclidean), built in row
    chunks; exact zeros for equal frames (direct differences, not the Gram expansion)."""
    g, s = _pair(gen, src)
    out = np.empty((len(g), len(s)), dtype=np.float32)
    step = max(1, _CHUNK_ELEMS // len(s))
    for i0 in range(0, len(g), step):
        out[i0:i0 + step] = cdist(g[i0:i0 + step], s)
    return out


def _window_costs(c: np.ndarray, w: int) -> Iterator[tuple[int, np.ndarray]]:
    """Yield (a0, M) with M[a, k] = mean_j C[a0 + a + j, k + j] (j < w): the mean per-frame cost
    of generated window a0 + a against source window k, a chunk of rows at a time."""
    t, s = c.shape
    ng, ns = t - w + 1, s - w + 1
    step = max(1, _CHUNK_ELEMS // ns)
    for a0 in range(0, ng, step):
        a1 = min(ng, a0 + step)
        acc = c[a0:a1, 0:ns].astype(np.float64)
        for j in range(1, w):
            acc += c[a0 + j:a1 + j, j:j + ns]
        acc /= w
        yield a0, acc


def local_diversity(gen: np.ndarray, src: np.ndarray, window: int = 15) -> float:
    """GANimator Loc-D: mean over generated windows (``window`` frames, stride 1) of the
    smallest mean per-frame cost of a frame-to-frame alignment with any source window.

    Args:
        gen: (T, D) generated per-frame features; src: (S, D) source features.
        window: frames per window, clipped to min(window, T, S).
    Returns:
        mean per-frame cost (feature units); 0 exactly when every generated window occurs in
        the source.
    """
    c = cost_matrix(gen, src)
    w = max(1, min(int(window), *c.shape))
    total = 0.0
    for _, m in _window_costs(c, w):
        total += float(m.min(axis=1).sum())
    return total / (c.shape[0] - w + 1)


def coverage(gen_list: Sequence[np.ndarray], src: np.ndarray, window: int = 15,
             threshold: float | None = None) -> float:
    """GANimator coverage: the fraction of source windows that are the nearest source window
    (ties included) of at least one window of some generated clip.

    Args:
        gen_list: generated clips, each (T_n, D) per-frame features.
        src: (S, D) source features.
        window: frames per window, clipped to min(window, S, min T_n).
        threshold: if given, a generated window counts only when its nearest mean per-frame
            cost is <= threshold (feature units).
    Returns:
        fraction in [0, 1].
    """
    if len(gen_list) == 0:
        raise MotionsError("coverage needs at least one generated clip")
    s = _features(src, "src")
    w = max(1, min(int(window), len(s), *(np.shape(g)[0] for g in gen_list)))
    covered = np.zeros(len(s) - w + 1, dtype=bool)
    for g in gen_list:
        for _, m in _window_costs(cost_matrix(g, s), w):
            best = m.min(axis=1, keepdims=True)
            hit = m <= best
            if threshold is not None:
                hit &= best <= threshold
            covered |= hit.any(axis=0)
    return float(covered.mean())


def _tiling_cost(c: np.ndarray, m: int) -> float:
    """Minimal total cost of tiling all T generated frames by segments of >= m frames, each
    aligned to consecutive source frames; inf when no tiling exists.

    DP over generated frames, O(T*S) time, O((m+1)*S) working memory:
      P[i]    = best cost of tiling gen frames [0, i) (P[0] = 0),
      G[i, k] = best cost of a tiling of [0, i] whose open segment (length >= m) ends at
                (gen i, src k) = min(G[i-1, k-1] + C[i, k], P[i-m+1] + W[i, k]),
      P[i+1]  = min_k G[i, k],
    with W[i, k] the cost of the m-frame diagonal ending at (i, k), a difference of diagonal
    prefix sums kept in a ring of m+1 rows.
    """
    t, s = c.shape
    ring = np.zeros((m + 1, s))
    p = np.full(t + 1, np.inf)
    p[0] = 0.0
    g_prev = np.full(s, np.inf)
    for i in range(t):
        ci = c[i].astype(np.float64)
        dp = ring[i % (m + 1)]
        dp[0] = ci[0]
        dp[1:] = ci[1:] + (ring[(i - 1) % (m + 1)][:-1] if i > 0 else 0.0)
        g = np.full(s, np.inf)
        g[1:] = g_prev[:-1] + ci[1:]
        if i >= m - 1 and np.isfinite(p[i - m + 1]):
            w = dp[m - 1:].copy()
            if i >= m:
                w[1:] -= ring[(i - m) % (m + 1)][:s - m]
            np.maximum(w, 0.0, out=w)
            np.minimum(g[m - 1:], p[i - m + 1] + w, out=g[m - 1:])
        p[i + 1] = g.min()
        g_prev = g
    return float(p[t])


def global_diversity(gen: np.ndarray, src: np.ndarray, min_segment: int = 30) -> float:
    """GANimator Glo-D: mean per-frame cost of the best tiling of the generated clip by
    segments of >= ``min_segment`` consecutive frames, each aligned to a run of consecutive
    source frames (gen i + j <-> src k + j); see ``_tiling_cost``.

    Args:
        gen: (T, D) generated per-frame features; src: (S, D) source features.
        min_segment: shortest segment in frames. If T or S is shorter, min(T, S) is used; if
            the clip still cannot be tiled (segments are at most S frames long, e.g. S = 40,
            T = 45, m = 30) the minimum is halved until it can (logged).
    Returns:
        total cost / T (feature units); 0 exactly for gen == src and for any gen made of
        >= min_segment-frame consecutive pieces of src.
    """
    c = cost_matrix(gen, src)
    m = max(1, min(int(min_segment), *c.shape))
    while True:
        total = _tiling_cost(c, m)
        if np.isfinite(total) or m == 1:
            return total / c.shape[0]
        log.info("Glo-D: %d generated frames cannot be tiled by %d..%d-frame segments; trying %d",
                 c.shape[0], m, c.shape[1], m // 2)
        m = max(1, m // 2)


# ----------------------------------------------------------------------------- physics
def _feet(motion: Motion, feet: Sequence[int] | None) -> np.ndarray:
    return foot_indices(motion, feet)


def foot_contacts(motion: Motion, feet: Sequence[int] | None = None, height_tol: float = HEIGHT_TOL,
                  speed_tol: float | None = None, lift_frac: float | None = LIFT_FRAC) -> np.ndarray:
    """Foot contact flags (F, K) bool for the K foot joints (default: body parts' feet).

    The one definition is ``motions_runtime.contacts.foot_contacts`` (also used by the
    runtime's ``--plant-feet``): foot k is in contact at frame f when its world height
    (Y-up, ``motion.positions()``) above that foot's lowest height in the clip is within
    the bottom ``lift_frac`` of its lift (its highest point above that), bounded to
    [0.01, ``height_tol``] character lengths, so a foot swinging low is not a contact;
    with ``speed_tol`` also when its horizontal (XZ) speed (central differences,
    character lengths / s) is <= speed_tol. ``lift_frac=None``: the height bound alone
    (the figure before the lift rule of 2026-12-17, which counted low swinging feet).
    """
    return runtime_foot_contacts(motion, feet, height_tol, speed_tol, lift_frac=lift_frac)


def foot_skating(motion: Motion, feet: Sequence[int] | None = None, height_tol: float = HEIGHT_TOL,
                 speed_tol: float | None = None, per_frame: bool = False,
                 lift_frac: float | None = LIFT_FRAC) -> float | np.ndarray:
    """Foot skating: mean horizontal (XZ) foot speed while in contact, character lengths / s.

    A (frame pair f -> f+1, foot) counts when the foot is in contact (``foot_contacts``) at
    both frames; its speed is ||xz_{f+1} - xz_f|| * fps / character_length. The result is the
    mean over counted entries, 0.0 when there are none (or no feet). Planted feet give ~0.

    per_frame: return (F-1,) instead: per frame pair, the mean over its counted feet (NaN
    where no foot is in contact).
    """
    idx = _feet(motion, feet)
    f = motion.local_rot.shape[0]
    if idx.size == 0 or f < 2:
        return np.full(max(f - 1, 0), np.nan) if per_frame else 0.0
    c = foot_contacts(motion, idx, height_tol, speed_tol, lift_frac)
    pair = c[1:] & c[:-1]  # (F-1, K)
    xz = motion.positions()[:, idx][..., [0, 2]]
    v = np.linalg.norm(np.diff(xz, axis=0), axis=-1) * motion.fps / character_length(motion.skeleton)
    if per_frame:
        n = pair.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, (v * pair).sum(axis=1) / np.maximum(n, 1), np.nan)
    return float(v[pair].mean()) if pair.any() else 0.0


def jitter(motion: Motion, per_frame: bool = False) -> float | np.ndarray:
    """Jitter: mean joint acceleration magnitude ||p_{f+1} - 2 p_f + p_{f-1}|| * fps^2 over
    joints and frames, in character lengths / s^2 (0.0 for fewer than 3 frames).

    per_frame: return (F-2,) means over joints for the inner frames instead.
    """
    pos = motion.positions()
    if len(pos) < 3:
        return np.zeros(0) if per_frame else 0.0
    acc = (pos[2:] - 2.0 * pos[1:-1] + pos[:-2]) * motion.fps ** 2 / character_length(motion.skeleton)
    mag = np.linalg.norm(acc, axis=-1)  # (F-2, J)
    return mag.mean(axis=1) if per_frame else float(mag.mean())


# ----------------------------------------------------------------------------- loops
def loop_seam(motion: Motion, closed: bool = False) -> dict[str, float]:
    """How well a clip loops: the jump at the seam (last frame -> first frame) against the
    clip's own frame-to-frame change.

    Poses are ``runtime.looping.loop_poses``: the world positions of joint 0 and the joints
    below it (other roots, such as the detached IK targets of the 0 A.D. rigs, do not move
    with the character) with joint 0's horizontal position taken out (so a clip with root
    motion can loop), in character lengths; the pose and velocity figures are
    ``looping.seam_ratios``, the ones the runtime cuts loops by. With ``p_f`` the pose of
    frame f and the steps ``u_f = p_{f+1} - p_f`` (``u_{F-1} = p_0 - p_{F-1}`` the seam):

    - ``pose_jump``: mean over joints of ``|u_{F-1}|``; ``mean_step``: the same averaged
      over the F - 1 steps inside the clip; ``pose_ratio`` = pose_jump / mean_step (about 1
      for a clip that loops, large for one that does not);
    - ``velocity_jump``: mean over joints of the two velocity changes at the seam,
      ``|u_{F-1} - u_{F-2}|`` and ``|u_0 - u_{F-1}|``, averaged; ``mean_velocity_change``: the
      mean of ``|u_{f+1} - u_f|`` inside the clip (f = 0 .. F-3); ``velocity_ratio`` their ratio;
    - ``root_velocity_jump``: ``|w_0 - w_{F-2}|`` of the root's horizontal velocity ``w``
      (lengths per frame; the seam's own displacement is unknown, so this spans two
      steps), and ``root_velocity_ratio`` against the mean two-step change
      ``|w_{f+2} - w_f|`` inside the clip.

    Args:
        motion: the clip (>= 4 frames).
        closed: the last frame repeats the first (``runtime.looping.close_loop``, how loops
            are written for engines): it is dropped before measuring.

    Returns:
        the figures above (ratios are inf when the clip does not move at all but jumps).
    """
    if closed:
        motion = motion.slice(0, motion.num_frames - 1)
    f = motion.num_frames
    if f < 4:
        raise MotionsError(f"a loop needs at least 4 frames, got {f}")
    world = motion.positions()
    pos = loop_poses(motion, positions=world)  # (F, J', 3)
    root = world[:, 0, [0, 2]] / character_length(motion.skeleton)  # (F, 2)
    w = np.diff(root, axis=0)  # (F-1, 2)
    dw = np.linalg.norm(w[2:] - w[:-2], axis=-1)
    root_jump, mean_dw = float(np.linalg.norm(w[0] - w[-1])), float(dw.mean()) if dw.size else 0.0
    return {**seam_ratios(pos), "root_velocity_jump": root_jump, "root_velocity_ratio": jump_ratio(root_jump, mean_dw)}
