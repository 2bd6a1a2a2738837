"""The motion probe: does a generated clip move, vary and show its style?
(DESIGN §11 "Motion"; definitions in docs/evaluation.md "The motion probe").

All figures are on joint-local rotations (``Motion.local_rot``), so they mean the same on
any skeleton, and are given relative to the source clip:

- angular speed: the mean over frames and joints of the rotation angle between a joint's
  local rotations in consecutive frames, times fps (rad/s). ``speed_ratio`` = generated /
  source; a static clip has 0.
- pose spread: the mean over frames and joints of the angle between a joint's local
  rotation and that joint's mean rotation over the clip (the chordal mean of the
  hemisphere-aligned quaternions). ``spread_ratio`` = generated / source.
- distance between two clips: the mean over aligned frames (the shorter length) and joints
  of the angle between their local rotations (:func:`clip_distance`).
- the source's half-clip self-distance: :func:`clip_distance` of the source and the source
  rolled by half its length (a clip against itself half a cycle later): the scale that says
  how different two clips of this character can be while both being "the source".
  ``seed_distance`` = distance between two seeds' clips / that scale; a copy of the source
  is 0, GenMM reaches about 1.
- root travel: the mean horizontal speed of the root (joint 0's world x, z) per second.
  ``travel_ratio`` = generated / source; None when the source stays in place (under
  :data:`IN_PLACE` character lengths per second: the Wuson, the 0 A.D. quadrupeds; the
  spearman's walk drifts at 0.08). The rotation
  figures cannot see a clip whose legs run while its root stands still.
- ``style_separation``: the mean distance between clips of different prompts over the mean
  distance between clips of the same prompt with different seeds (>= 1.5 wanted), with
  :func:`clip_distance` (frame-aligned: a style that changes the
  tempo also shifts the phase, and the seeds' own phase differences count as "within") or
  with :func:`posture_distance` (``distance="posture"``: the angle between the two clips'
  per-joint mean poses, blind to phase; two seeds of one prompt hold the same posture).
- ``target_separation``: the frame-aligned ``style_separation`` of each prompt's *training
  target* itself (no model): seed k of every prompt is the target played on a loop from
  the same phase, k/n of its cycle. It is what a model that reproduced its targets
  exactly, and whose seeds only chose where in the cycle a clip starts, would score
  (2026-12-18: 0.5–1.2 on the probe study's characters, below the 1.5 wanted, because a
  walk half a cycle on differs from itself in every limb joint, while a style turns a few
  joints of the neck, tail and arms). Not an upper bound: a model's seeds are not pure
  phase shifts.

numpy only, no torch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from motions_runtime.contacts import IN_PLACE_SPEED
from motions_runtime.errors import MotionsError
from motions_runtime.features import character_length
from motions_runtime.looping import loop_poses
from motions_runtime.motion import Motion

__all__ = [
    "ProbeFigures",
    "angular_speed",
    "clip_distance",
    "half_clip_self_distance",
    "pose_spread",
    "posture_distance",
    "probe",
    "quat_angle",
    "root_travel",
    "style_separation",
    "target_separation",
]


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between unit quaternions a and b (..., 4) → (...,), in [0, π]."""
    d = np.abs(np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def _rot(m: Motion | np.ndarray) -> np.ndarray:
    q = m.local_rot if isinstance(m, Motion) else np.asarray(m, np.float64)
    if q.ndim != 3 or q.shape[-1] != 4:
        raise MotionsError(f"probe: rotations must be (F, J, 4), got {q.shape}")
    return q


def angular_speed(motion: Motion) -> float:
    """Mean joint angular speed (rad/s) of a clip; 0 for a one-frame clip."""
    q = _rot(motion)
    if q.shape[0] < 2:
        return 0.0
    return float(quat_angle(q[1:], q[:-1]).mean() * motion.fps)


def unevenness(motion: Motion) -> float:
    """How uneven a clip is in time: the coefficient of variation (std / mean over the F - 1
    frame steps) of the pose step, the mean joint displacement from one frame to the next of
    ``runtime.looping.loop_poses`` (joint 0's subtree, horizontal root position taken out,
    character lengths). A clip at one pace scores 0; one that stops and bursts, about 1.
    0.0 for a clip that does not move."""
    if motion.num_frames < 3:
        raise MotionsError(f"probe: unevenness needs at least 3 frames, got {motion.num_frames}")
    step = np.linalg.norm(np.diff(loop_poses(motion), axis=0), axis=-1).mean(axis=1)  # (F-1,)
    mean = float(step.mean())
    return float(step.std() / mean) if mean > 1e-12 else 0.0


def mean_pose(q: np.ndarray) -> np.ndarray:
    """Per-joint chordal mean rotation (J, 4) of (F, J, 4) quaternions: each frame is
    flipped into the hemisphere of the first frame, averaged and renormalised."""
    q = _rot(q)
    sign = np.where(np.sum(q * q[:1], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    m = (q * sign).mean(axis=0)
    return m / np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)


def pose_spread(motion: Motion | np.ndarray) -> float:
    """Mean angle (rad) of the clip's joint rotations around their per-joint mean pose."""
    q = _rot(motion)
    return float(quat_angle(q, mean_pose(q)[None]).mean())


def clip_distance(a: Motion | np.ndarray, b: Motion | np.ndarray) -> float:
    """Mean angle (rad) between two clips' local rotations over their first
    min(F_a, F_b) frames and all joints (the skeletons must have the same joints)."""
    qa, qb = _rot(a), _rot(b)
    if qa.shape[1] != qb.shape[1]:
        raise MotionsError(f"probe: clips have {qa.shape[1]} and {qb.shape[1]} joints")
    n = min(qa.shape[0], qb.shape[0])
    return float(quat_angle(qa[:n], qb[:n]).mean())


def posture_distance(a: Motion | np.ndarray, b: Motion | np.ndarray) -> float:
    """Mean over joints of the angle (rad) between the two clips' per-joint mean poses."""
    qa, qb = _rot(a), _rot(b)
    if qa.shape[1] != qb.shape[1]:
        raise MotionsError(f"probe: clips have {qa.shape[1]} and {qb.shape[1]} joints")
    return float(quat_angle(mean_pose(qa), mean_pose(qb)).mean())


#: a source whose root moves slower than this (character lengths per second) is in place
#: (the runtime's bound, ``contacts.IN_PLACE_SPEED``)
IN_PLACE = IN_PLACE_SPEED


def root_travel(motion: Motion) -> float:
    """Mean horizontal speed of the root, joint 0's world (x, z), in file units per second
    (0 for a single frame)."""
    if motion.num_frames < 2:
        return 0.0
    p = motion.positions()[:, 0]
    return float(np.linalg.norm(np.diff(p[:, [0, 2]], axis=0), axis=-1).mean() * motion.fps)


def half_clip_self_distance(source: Motion | np.ndarray) -> float:
    """:func:`clip_distance` of the source and itself rolled by half its length."""
    q = _rot(source)
    return clip_distance(q, np.roll(q, q.shape[0] // 2, axis=0))


@dataclass(frozen=True)
class ProbeFigures:
    """The probe of one (character, prompt) group: ratios to the source (see module doc)."""

    speed_ratio: float
    spread_ratio: float
    seed_distance: float        # mean pairwise seed distance / half-clip self-distance
    clips: int
    travel_ratio: float | None = None   # root travel / the source's; None for an in-place source

    def to_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def probe(source: Motion, clips: Sequence[Motion]) -> ProbeFigures:
    """Speed, spread and travel ratios (means over ``clips``) and the seed distance (mean
    over all pairs of clips, over the source's half-clip self-distance) of one prompt's clips."""
    if not clips:
        raise MotionsError("probe: no clips")
    s_speed, s_spread = angular_speed(source), pose_spread(source)
    scale = half_clip_self_distance(source)
    if not (s_speed > 0 and s_spread > 0 and scale > 0):
        raise MotionsError("probe: the source clip does not move")
    speed = float(np.mean([angular_speed(c) for c in clips])) / s_speed
    spread = float(np.mean([pose_spread(c) for c in clips])) / s_spread
    pairs = [clip_distance(a, b) for i, a in enumerate(clips) for b in clips[i + 1:]]
    seed = float(np.mean(pairs)) / scale if pairs else float("nan")
    s_travel = root_travel(source)
    travel = (float(np.mean([root_travel(c) for c in clips])) / s_travel
              if s_travel > IN_PLACE * character_length(source.skeleton) else None)
    return ProbeFigures(speed, spread, seed, len(clips), travel)


def style_separation(clips_by_prompt: Mapping[str, Sequence[Motion]], distance: str = "frames") -> float:
    """Mean distance between clips of different prompts (seed i of one against seed i of
    another) over the mean distance between different seeds of one prompt; ``distance``
    "frames" (:func:`clip_distance`) or "posture" (:func:`posture_distance`)."""
    dist = {"frames": clip_distance, "posture": posture_distance}.get(distance)
    if dist is None:
        raise MotionsError(f"style_separation: distance must be 'frames' or 'posture', got {distance!r}")
    clip_distance_ = dist
    names = list(clips_by_prompt)
    if len(names) < 2:
        raise MotionsError("style_separation needs at least two prompts")
    within = [clip_distance_(a, b) for n in names for i, a in enumerate(clips_by_prompt[n])
              for b in clips_by_prompt[n][i + 1:]]
    between = [clip_distance_(a, b) for i, n in enumerate(names) for m in names[i + 1:]
               for a, b in zip(clips_by_prompt[n], clips_by_prompt[m])]
    if not within or not between:
        raise MotionsError("style_separation needs >= 2 clips per prompt")
    return float(np.mean(between) / max(np.mean(within), 1e-12))


def phase_clips(target: Motion | np.ndarray, n: int, frames: int) -> list[np.ndarray]:
    """``n`` clips of ``frames`` frames of ``target`` played on a loop, clip k starting at
    frame ⌊k·F/n⌋ of its F frames (evenly spaced phases of its cycle)."""
    q = _rot(target)
    if n < 2 or frames < 1:
        raise MotionsError(f"phase_clips: need n >= 2 and frames >= 1, got {n}, {frames}")
    f = q.shape[0]
    return [q[(np.arange(frames) + (k * f) // n) % f] for k in range(n)]


def target_separation(targets: Mapping[str, Motion | np.ndarray], frames: int, n: int = 10) -> float:
    """The frame-aligned :func:`style_separation` of clips cut from each prompt's target by
    :func:`phase_clips` (``n`` seeds of ``frames`` frames, seed k at phase k/n in every
    prompt): the figure of a perfect learner of the targets (module doc)."""
    return style_separation({k: phase_clips(t, n, frames) for k, t in targets.items()})
