"""Foot contacts on any skeleton: the one definition, numpy only.

The evaluation's foot-skating figure (``motions_training.metrics``) and the runtime's
clean-up (``motions_runtime.footplant``) use these functions, so "in contact" means one
thing everywhere.

- Which joints touch the ground (``ground_joints``): the ends of the leg chains
  (``BodyParts.feet``), plus the ends of the arm chains whose rest height is as low as the
  feet (within ``QUADRUPED_HAND_HEIGHT`` of the leg length): a quadruped's forelegs
  (``bodyparts`` files them as arms) stand on the ground, a human's hands do not.
- When a foot is in contact (``foot_contacts``): its world height (Y-up) above the ground
  is within the bottom ``lift_frac`` (a quarter) of the foot's own lift in the clip (its
  highest point above the ground), bounded to [``MIN_HEIGHT_TOL``, ``height_tol``]
  character lengths (``features.character_length``), and, when ``speed_tol`` is given, its
  horizontal speed (central differences) is at most ``speed_tol`` character lengths per
  second. The relative bound is what tells a low swing from a stance: a Wuson's or a
  horse's feet never rise much above 5 % of its length, so with the 5 % bound alone
  (``lift_frac=None``) nearly every swinging frame was "in contact" and the skating figure
  measured swing speed (a walk whose stance feet stand perfectly still scored 0.29
  lengths/s, 0.04 with the quarter of the lift). A foot that never lifts (a slide, a
  shuffle) is in contact at every frame within ``MIN_HEIGHT_TOL``. The ground of each foot
  is its lowest height in the clip unless the caller passes one (e.g. measured on the source
  clip, so that a generated clip that floats or sinks is judged against the source's floor).
- Travel (``contact_travel``): the horizontal root velocity that would make the feet in
  contact stand still, i.e. minus the mean velocity of the contact feet, smoothed and
  carried over frames without contact (in a clip animated in place, the lowest foot within
  the height bound stands in there: a character whose feet hover under it stands). It is
  zero for a clip whose feet are already planted and the walking speed for a clip animated
  in place (the 0 A.D. and Wuson walks are).
"""

from __future__ import annotations

import functools
import logging
import weakref
from typing import Callable, Sequence

import numpy as np

from motions_runtime.bodyparts import body_parts
from motions_runtime.errors import MotionsError
from motions_runtime.features import character_length
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["skeleton_cached", "HEIGHT_TOL", "MIN_HEIGHT_TOL", "LIFT_FRAC", "SPEED_TOL", "IN_PLACE_SPEED", "ground_joints", "foot_indices", "foot_contacts", "clean_contacts",
           "contact_travel", "skating_speeds"]

#: Highest contact height above the ground, in character lengths.
HEIGHT_TOL = 0.05
#: Contact height bound below which a foot is always in contact, character lengths.
MIN_HEIGHT_TOL = 0.01
#: In contact: in the bottom LIFT_FRAC of the foot's lift (highest point above the ground).
LIFT_FRAC = 0.25
#: Slowest contact-speed threshold for labels that use speed, character lengths / s.
SPEED_TOL = 0.1
#: A clip whose root moves slower than this (mean horizontal speed, character lengths / s)
#: is animated in place (``contact_travel``; the probe's travel figure uses the same bound).
IN_PLACE_SPEED = 0.05
#: A hand stands on the ground when its rest height is within this fraction of the leg
#: length of the feet's rest height.
QUADRUPED_HAND_HEIGHT = 0.3


#: Per skeleton, what ``skeleton_cached`` functions computed on it (dropped with the skeleton).
_PER_SKELETON: "weakref.WeakKeyDictionary[Skeleton, dict]" = weakref.WeakKeyDictionary()


def skeleton_cached(fn: Callable) -> Callable:
    """``fn(skeleton, *args)`` computed once per skeleton and hashable ``args``: a
    ``Skeleton`` is frozen (its arrays read-only, its identity its hash), so what depends
    on it alone (its feet, leg chains, character length) need not be found again for
    every clip. The cached value is shared: return tuples, numbers or read-only arrays."""

    @functools.wraps(fn)
    def cached(skeleton: Skeleton, *args):
        per = _PER_SKELETON.setdefault(skeleton, {})
        key = (fn.__qualname__,) + args
        if key not in per:
            per[key] = fn(skeleton, *args)
        return per[key]

    return cached


@skeleton_cached
def _length(skeleton: Skeleton) -> float:
    return character_length(skeleton)


@skeleton_cached
def ground_joints(skeleton: Skeleton) -> tuple[int, ...]:
    """The joints that stand on the ground: leg ends, then low arm ends (module docstring);
    () when the body parts cannot be found."""
    try:
        bp = body_parts(skeleton)
    except MotionsError as e:
        log.debug("no body parts, no feet: %s", e)
        return ()
    feet = tuple(int(i) for i in bp.feet)
    if not feet:
        return ()
    pos, _ = skeleton.rest_global()
    up = pos[..., 1]
    foot_h = float(up[list(feet)].min())
    legs = [i for k in ("left_leg", "right_leg") for i in bp.groups[k]]
    leg_len = float(up[legs].max() - foot_h) if legs else 0.0
    if leg_len <= 0:
        return feet
    hands = tuple(int(h) for h in bp.hands if up[h] - foot_h <= QUADRUPED_HAND_HEIGHT * leg_len)
    return feet + hands


def foot_indices(motion: Motion, feet: Sequence[int] | None) -> np.ndarray:
    """``feet`` as an index array (default: the body parts' feet, ``BodyParts.feet``, as
    the evaluation measures), checked against the skeleton."""
    if feet is None:
        feet = body_parts(motion.skeleton).feet
    idx = np.asarray(list(feet), dtype=np.int64)
    j = motion.skeleton.num_joints
    if idx.size and (idx.min() < 0 or idx.max() >= j):
        raise MotionsError(f"foot joint indices {idx.tolist()} out of range for {j} joints")
    return idx


def foot_contacts(motion: Motion, feet: Sequence[int] | None = None, height_tol: float = HEIGHT_TOL,
                  speed_tol: float | None = None, ground: np.ndarray | None = None,
                  positions: np.ndarray | None = None, lift_frac: float | None = LIFT_FRAC) -> np.ndarray:
    """Contact flags (F, K) bool for the K joints ``feet`` (default ``BodyParts.feet``).

    Foot k is in contact at frame f when ``h[f, k] <= tol[k]`` with ``h`` the height above
    the ground and ``tol[k] = clip(lift_frac * max_f h[f, k], MIN_HEIGHT_TOL * L,
    height_tol * L)`` (L the character length; module docstring).

    Args:
        motion: the clip.
        feet: joint indices.
        height_tol: highest contact height above the ground, character lengths.
        speed_tol: if given, also require a horizontal speed <= this (lengths / s).
        lift_frac: the contact height as a fraction of each foot's lift; None: ``height_tol``
            alone (the rule before, which counts low swinging feet).
        ground: (K,) ground height per foot (file units, world Y); default each foot's
            lowest height in the clip.
        positions: (F, J, 3) world joint positions of ``motion`` if already computed.
    """
    idx = foot_indices(motion, feet)
    pos = (motion.positions() if positions is None else positions)[:, idx]  # (F, K, 3)
    unit = _length(motion.skeleton)
    h = pos[..., 1]
    floor = h.min(axis=0, keepdims=True) if ground is None else np.asarray(ground, np.float64).reshape(1, -1)
    if floor.shape[1] != len(idx):
        raise MotionsError(f"ground must hold one height per foot ({len(idx)}), got {np.shape(ground)}")
    above = h - floor  # (F, K)
    tol = np.full(len(idx), height_tol * unit)
    if lift_frac is not None and len(above):
        tol = np.clip(lift_frac * above.max(axis=0), min(MIN_HEIGHT_TOL, height_tol) * unit, tol)
    contact = above <= tol
    if speed_tol is not None and len(pos) > 1:
        v = np.linalg.norm(np.gradient(pos[..., [0, 2]], axis=0), axis=-1) * motion.fps / unit
        contact &= v <= speed_tol
    return contact


def skating_speeds(motion: Motion, feet: Sequence[int] | None = None,
                   positions: np.ndarray | None = None) -> np.ndarray:
    """Horizontal foot speed per frame pair (F-1, K), character lengths per second."""
    idx = foot_indices(motion, feet)
    xz = (motion.positions() if positions is None else positions)[:, idx][..., [0, 2]]
    return np.linalg.norm(np.diff(xz, axis=0), axis=-1) * motion.fps / _length(motion.skeleton)


def clean_contacts(contact: np.ndarray, min_frames: int = 3, max_gap: int = 2) -> np.ndarray:
    """Contact flags (F, K) without flicker: gaps of <= ``max_gap`` frames inside a contact
    are filled, then contacts shorter than ``min_frames`` are dropped."""
    c = np.asarray(contact, bool).copy()
    for k in range(c.shape[1]):
        col = c[:, k]
        for val, lim in ((False, max_gap), (True, min_frames - 1)):
            runs = _runs(col)
            for s, e, v in runs:
                inner = 0 < s and e < len(col)  # gaps only between contacts; short contacts anywhere
                if v == val and e - s <= lim and (inner or val):
                    col[s:e] = not val
        c[:, k] = col
    return c


def _runs(col: np.ndarray) -> list[tuple[int, int, bool]]:
    """Runs of equal values: (start, stop, value)."""
    col = np.asarray(col)
    if not len(col):
        return []
    edges = np.concatenate([[0], np.flatnonzero(col[1:] != col[:-1]) + 1, [len(col)]])
    return [(int(s), int(e), bool(col[s])) for s, e in zip(edges[:-1], edges[1:])]


def contact_travel(motion: Motion, feet: Sequence[int], contact: np.ndarray, *,
                   smooth_s: float = 0.05, positions: np.ndarray | None = None,
                   ground: np.ndarray | None = None, height_tol: float = HEIGHT_TOL) -> np.ndarray:
    """Horizontal root displacement per frame (F, 2) (world x, z, file units per frame) that
    would keep the planted foot still.

    The planted foot of a frame pair (f-1 -> f) is the lowest of the feet in ``contact`` at
    both frames, by height above its ground (``ground`` (K,), default its lowest height in
    the clip): in a walk animated in place the stance foot slides back while the swinging
    one moves forward, and the stance foot is the lower one. In a clip animated in place
    (its root slower than :data:`IN_PLACE_SPEED`), a frame pair with no foot in contact
    takes the lowest foot instead when it is within ``height_tol`` character lengths of its
    ground: a foot that hovers just above the contact bound still carries the body, and a
    character whose feet hover while they stay under it is standing, not gliding (session
    13: a sampled chicken's feet hovered for 23 of 46 frames, and carrying the last contact's
    pace across them slid the baked root back at 1.1 lengths/s). The displacement is minus
    that foot's, Gaussian-smoothed (``smooth_s`` seconds: enough to take out a frame's
    jitter, little enough that the root follows an uneven stride; 0.15 s left the stance
    foot sliding by the stride's unevenness), linearly interpolated across the frame pairs
    that have no such foot (a flight; in a travelling clip every pair without a contact);
    0 on frame 0, and everywhere when there is none at all."""
    idx = np.asarray(list(feet), np.int64)
    f = motion.num_frames
    out = np.zeros((f, 2))
    if f < 2 or idx.size == 0:
        return out
    allpos = motion.positions() if positions is None else positions
    pos = allpos[:, idx]  # (F, K, 3)
    h = pos[..., 1] - (pos[..., 1].min(axis=0) if ground is None else np.asarray(ground, np.float64))
    d = np.diff(pos[..., [0, 2]], axis=0)  # (F-1, K, 2)
    both = contact[1:] & contact[:-1]
    have = both.any(axis=1)
    mid = 0.5 * (h[1:] + h[:-1])  # (F-1, K)
    low = np.argmin(np.where(both, mid, np.inf), axis=1)
    unit = _length(motion.skeleton)
    root_speed = np.linalg.norm(np.diff(allpos[:, 0][:, [0, 2]], axis=0), axis=-1).mean() * motion.fps / unit
    if root_speed < IN_PLACE_SPEED:
        near = ~have & (mid.min(axis=1) <= height_tol * unit)
        low = np.where(near, np.argmin(mid, axis=1), low)
        have = have | near
    if not have.any():
        return out
    step = -d[np.arange(f - 1), low]  # (F-1, 2)
    t = np.arange(f - 1)
    fill = np.stack([np.interp(t, t[have], step[have, c]) for c in range(2)], axis=1)
    sigma = smooth_s * motion.fps
    if sigma > 0.5:
        r = int(np.ceil(3 * sigma))
        k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
        k /= k.sum()
        pad = np.pad(fill, ((r, r), (0, 0)), mode="edge")
        fill = np.stack([np.convolve(pad[:, c], k, mode="valid") for c in range(2)], axis=1)
    out[1:] = fill
    return out
