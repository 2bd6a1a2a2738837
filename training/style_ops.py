"""Parametric style operators on canonical motion (DESIGN §4, the style library).

No style-labelled mocap can be had offline, so the style library makes its own: real
canonical clips are transformed by named operators whose effect is known exactly, each with
several paraphrased text labels. Every operator is a pure function

    op(motion: Motion, intensity: float = 1.0, **params) -> Motion

on a CANONICAL motion (``motions_runtime.canonical``: 24 SMPL joints, identity rest
rotations, metres, Y-up, facing +Z, left = +X). ``intensity`` in [0, 1] scales every effect
linearly (0 returns the input unchanged). Operators are built from a few primitives, all
public and tested:

- ``offset_joints``: small rotation offsets composed onto joints (``q_mul`` with
  ``axis_angle_q``), expressed in the parent's frame (the body's heading frame for the
  pelvis);
- ``scale_deviation``: amplitude scaling of each joint's deviation from the clip's mean
  rotation, in axis-angle around the mean (the pelvis's slow heading is kept);
- ``scale_stride``: the root's horizontal travel scaled about its start;
- ``ground_feet``: a per-frame pelvis height shift so that the lower foot keeps the ground
  height of a reference (usually the unstyled input), smoothed; ``lock_feet`` pins the
  feet that are planted in the reference (leg IK) so that the edits do not make them
  slide; ``settle_feet`` does both;
- ``two_bone_ik`` and ``aim_joint``: arm poses given by wrist targets in the body frame;
- time: ``Motion.time_scaled``, ``time_warp`` (variable playback rate), ``hold_frames``
  (stepped, stop-motion timing).

Sign conventions of the canonical T-pose (rotations pre-multiplied in the parent frame):
a rotation about +X by a *negative* angle swings a hanging limb forward (hip flexion, arm
forward); positive about +X bends the spine forward, flexes the knee and points the toes
down (plantar flexion); about +Z a positive angle lifts the left arm / leg outwards.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from motions_runtime import kinematics
from motions_runtime import rotations as rot
from motions_runtime.canonical import CANONICAL_JOINTS
from motions_runtime.errors import MotionsError
from motions_runtime.motion import Motion

log = logging.getLogger(__name__)

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])
_D = np.deg2rad

#: The joints whose lowest one is "the lower foot" (ankles and balls of the feet).
FOOT_JOINTS: tuple[str, ...] = ("l_ankle", "r_ankle", "l_foot", "r_foot")
LEG_JOINTS: tuple[str, ...] = ("l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle", "l_foot", "r_foot")
ARM_JOINTS: tuple[str, ...] = ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist")
SPINE_JOINTS: tuple[str, ...] = ("spine1", "spine2", "spine3", "neck", "head")
_J = {n: i for i, n in enumerate(CANONICAL_JOINTS)}


class StyleError(MotionsError):
    """A style operator got bad input: not a canonical motion, an intensity outside [0, 1],
    an unknown joint or side, mismatched clips."""


# =========================================================================== checks
def _check(motion: Motion, intensity: float, op: str) -> float:
    if not isinstance(motion, Motion):
        raise StyleError(f"{op}: expected a Motion, got {type(motion).__name__}")
    if tuple(motion.skeleton.names) != CANONICAL_JOINTS:
        raise StyleError(
            f"{op}: style operators work on canonical motions (the 24 SMPL joints of "
            f"canonical_skeleton()); got joints {list(motion.skeleton.names)[:6]}... — retarget first"
        )
    try:
        x = float(intensity)
    except (TypeError, ValueError):
        raise StyleError(f"{op}: intensity must be a number in [0, 1], got {intensity!r}") from None
    if not (np.isfinite(x) and 0.0 <= x <= 1.0):
        raise StyleError(f"{op}: intensity must be in [0, 1], got {intensity!r}")
    return x


def _joint(name: str) -> int:
    try:
        return _J[name]
    except KeyError:
        raise StyleError(f"no canonical joint named {name!r}; joints are {list(CANONICAL_JOINTS)}") from None


def _side(side: str) -> str:
    s = str(side).lower()
    if s in ("l", "left"):
        return "l"
    if s in ("r", "right"):
        return "r"
    raise StyleError(f"side must be 'left' or 'right', got {side!r}")


def _named(motion: Motion, style: str, intensity: float) -> str:
    return f"{motion.name}+{style}@{intensity:g}" if motion.name else f"{style}@{intensity:g}"


# =========================================================================== signals
def smooth(x: np.ndarray, sigma: float, axis: int = 0) -> np.ndarray:
    """Gaussian smoothing along ``axis`` with edge padding; ``sigma`` in samples (0 = copy)."""
    x = np.asarray(x, dtype=np.float64)
    if sigma <= 0 or x.shape[axis] < 2:
        return x.copy()
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    xm = np.moveaxis(x, axis, 0)
    pad = np.concatenate([np.repeat(xm[:1], r, 0), xm, np.repeat(xm[-1:], r, 0)], 0)
    flat = pad.reshape(pad.shape[0], -1)
    out = np.stack([np.convolve(flat[:, c], k, mode="valid") for c in range(flat.shape[1])], -1)
    return np.moveaxis(out.reshape(xm.shape), 0, axis)


def foot_heights(motion: Motion) -> np.ndarray:
    """Heights (F, 4) of ``FOOT_JOINTS`` (l_ankle, r_ankle, l_foot, r_foot), metres."""
    pos = motion.positions()
    return pos[:, [_J[n] for n in FOOT_JOINTS], 1]


def lower_foot_height(motion: Motion) -> np.ndarray:
    """Height (F,) of the lowest foot joint (ankle or ball of either foot) per frame."""
    return foot_heights(motion).min(axis=1)


def stance_side(motion: Motion) -> np.ndarray:
    """(F,) bool, True where the left foot is the lower one (mean of ankle and ball)."""
    h = foot_heights(motion)
    return h[:, [0, 2]].mean(1) <= h[:, [1, 3]].mean(1)


def heading_yaw(motion: Motion, smooth_seconds: float = 0.0) -> np.ndarray:
    """The body's facing angle about +Y per frame (F,), radians; 0 = facing +Z.

    Facing is ``left × up`` with ``left`` the r_hip → l_hip vector (robust to pelvis pitch).
    ``smooth_seconds`` > 0 low-passes the (unwrapped) angle with a Gaussian of that sigma,
    which removes the per-step pelvis yaw and keeps the slow heading."""
    sk = motion.skeleton  # the hips hang off the pelvis: no full FK needed
    hips = sk.offsets[_J["l_hip"]] - sk.offsets[_J["r_hip"]]
    left = rot.q_rotate(motion.local_rot[:, 0], np.broadcast_to(hips, (motion.num_frames, 3)))
    fwd = np.cross(left, Y)
    yaw = np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2]))
    return smooth(yaw, smooth_seconds * motion.fps) if smooth_seconds > 0 else yaw


def heading_q(motion: Motion, smooth_seconds: float = 0.5) -> np.ndarray:
    """Quaternions (F, 4) of the (smoothed) heading rotation about +Y."""
    return rot.axis_angle_q(Y, heading_yaw(motion, smooth_seconds))


def body_frame_positions(motion: Motion, smooth_seconds: float = 0.0) -> np.ndarray:
    """Joint positions (F, J, 3) relative to the pelvis, in the body's heading frame (x =
    the body's left, y = up, z = the body's forward)."""
    pos = motion.positions()
    h = rot.axis_angle_q(Y, heading_yaw(motion, smooth_seconds))
    rel = pos - pos[:, :1]
    return rot.q_rotate(rot.q_conj(h)[:, None], rel)


# =========================================================================== primitives
def mean_rotation(q: np.ndarray) -> np.ndarray:
    """Mean of quaternions (F, ..., 4) over axis 0 (hemisphere-aligned normalised sum)."""
    qc = rot.q_continuous(q, axis=0)
    ref = qc[:1]
    qc = np.where(np.sum(qc * ref, -1, keepdims=True) < 0, -qc, qc)
    return rot.q_normalize(qc.sum(0))


def _scale_about_mean(q: np.ndarray, factor: float) -> np.ndarray:
    """Scale the axis-angle deviation of (F, 4) rotations from their mean by ``factor``."""
    m = mean_rotation(q)
    dev = rot.q_to_a(rot.q_mul(rot.q_conj(m)[None], q))  # (F, 3), in the mean's frame
    return rot.q_mul(m[None], rot.a_to_q(factor * dev))


def scale_deviation(motion: Motion, factors: Mapping[str, float], heading_seconds: float = 0.5) -> Motion:
    """Scale each named joint's rotation deviation from its clip mean by a factor.

    For joint j with clip-mean rotation m_j, every frame's rotation q = m_j · exp(a) becomes
    m_j · exp(factor · a) (axis-angle a around the mean). Factor 1 keeps the joint, 0
    freezes it at its mean pose, > 1 exaggerates. The pelvis is scaled after removing the
    slow heading (``heading_q`` with ``heading_seconds``), so turns are kept.
    """
    q = np.array(motion.local_rot)
    head = None
    for name, f in factors.items():
        j = _joint(name)
        f = float(f)
        if abs(f - 1.0) < 1e-12:
            continue
        if j == 0:
            if head is None:
                head = heading_q(motion, heading_seconds)
            local = rot.q_mul(rot.q_conj(head), q[:, 0])
            q[:, 0] = rot.q_mul(head, _scale_about_mean(local, f))
        else:
            q[:, j] = _scale_about_mean(q[:, j], f)
    return motion.replace(local_rot=q)


def offset_joints(motion: Motion, offsets: Mapping[str, np.ndarray], heading_seconds: float = 0.5) -> Motion:
    """Compose rotation offsets onto joints: ``q' = exp(a) · q`` (the offset acts in the
    parent's frame, which in the canonical rest pose has the body's axes).

    Args:
        offsets: joint name -> axis-angle (3,) or per-frame (F, 3), radians. For the pelvis
            the offset is given in the body's heading frame (x = left, z = forward).
    """
    q = np.array(motion.local_rot)
    f = motion.num_frames
    head = None
    for name, a in offsets.items():
        j = _joint(name)
        a = np.broadcast_to(np.asarray(a, dtype=np.float64), (f, 3))
        dq = rot.a_to_q(a)
        if j == 0:
            if head is None:
                head = heading_q(motion, heading_seconds)
            dq = rot.q_mul(rot.q_mul(head, dq), rot.q_conj(head))
        q[:, j] = rot.q_mul(dq, q[:, j])
    return motion.replace(local_rot=q)


def scale_stride(motion: Motion, factor: float) -> Motion:
    """Scale the root's horizontal (x, z) travel about its first frame by ``factor``."""
    p = np.array(motion.root_pos)
    p[:, [0, 2]] = p[0, [0, 2]] + float(factor) * (p[:, [0, 2]] - p[0, [0, 2]])
    return motion.replace(root_pos=p)


def ground_feet(motion: Motion, reference: Motion | None = None, *, ground: float | None = None,
                sigma_frames: float = 1.0) -> Motion:
    """Shift the pelvis height per frame so that the lower foot touches the ground.

    The lower foot is the lowest of ``FOOT_JOINTS`` (ankles and balls). Its target height
    per frame is that of ``reference`` (same number of frames; typically the unstyled
    input, so jumps and flight phases are kept), else the constant ``ground``, else the
    input's own ground height (the 5th percentile of its lower-foot height). The per-frame
    shift is smoothed by a Gaussian of ``sigma_frames`` (residual error: millimetres).
    """
    h = lower_foot_height(motion)
    if reference is not None:
        if reference.num_frames != motion.num_frames:
            raise StyleError(
                f"ground_feet: reference has {reference.num_frames} frames, motion has {motion.num_frames}"
            )
        target = lower_foot_height(reference)
    elif ground is not None:
        target = np.full_like(h, float(ground))
    else:
        target = np.full_like(h, float(np.percentile(h, 5)))
    shift = smooth(target - h, sigma_frames)
    p = np.array(motion.root_pos)
    p[:, 1] += shift
    return motion.replace(root_pos=p)


def foot_contacts(motion: Motion, height_tol: float = 0.015, speed_tol: float = 0.6) -> np.ndarray:
    """(F, 2) bool: whether the left / right foot is on the ground — its ball or ankle
    within ``height_tol`` of the frame's lower-foot height and its ball moving slower than
    ``speed_tol`` m/s horizontally."""
    pos = motion.positions()
    low = pos[:, [_J[n] for n in FOOT_JOINTS], 1].min(axis=1)
    out = np.zeros((motion.num_frames, 2), bool)
    for k, s in enumerate("lr"):
        ball, ank = pos[:, _J[f"{s}_foot"]], pos[:, _J[f"{s}_ankle"]]
        v = np.linalg.norm(np.gradient(ball[:, [0, 2]], axis=0), axis=-1) * motion.fps if motion.num_frames > 1 \
            else np.zeros(1)
        near = np.minimum(ball[:, 1], ank[:, 1]) < low + height_tol
        out[:, k] = near & (v < speed_tol)
    return out


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True in a (F,) bool array."""
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def lock_feet(motion: Motion, reference: Motion, *, ramp: int = 2) -> Motion:
    """Remove foot sliding: wherever a foot is on the ground in ``reference`` (same frames,
    ``foot_contacts``), pin its ball of the foot horizontally at its mean position over that
    contact, by two-bone IK of hip, knee and ankle (the knee keeps its bend plane, the foot
    keeps its world orientation and height). Pins fade in and out over ``ramp`` frames."""
    if reference.num_frames != motion.num_frames:
        raise StyleError(f"lock_feet: reference has {reference.num_frames} frames, motion has {motion.num_frames}")
    contacts = foot_contacts(reference)
    out = motion
    for k, s in enumerate("lr"):
        runs = [r for r in _runs(contacts[:, k]) if r[1] - r[0] >= 2]
        if not runs:
            continue
        pos, g = out.fk()
        hip, knee, ank, ball = (_J[f"{s}_{n}"] for n in ("hip", "knee", "ankle", "foot"))
        target = np.array(pos[:, ank])
        for a, b in runs:
            want = pos[a:b, ball, :].mean(axis=0)
            n = b - a
            w = np.minimum(1.0, np.minimum(np.arange(1, n + 1), np.arange(n, 0, -1)) / (ramp + 1.0))
            shift = (want - pos[a:b, ball]) * np.array([1.0, 0.0, 1.0])
            target[a:b] += w[:, None] * shift
        foot_g = g[:, ank]
        pole = pos[:, knee] - pos[:, hip]
        out = two_bone_ik(out, (f"{s}_hip", f"{s}_knee", f"{s}_ankle"), target, pole)
        _, g2 = out.fk()
        q = np.array(out.local_rot)
        q[:, ank] = rot.q_mul(rot.q_conj(g2[:, knee]), foot_g)
        out = out.replace(local_rot=q)
        log.debug("lock_feet: %s foot pinned in %d contacts", s, len(runs))
    return out


def settle_feet(motion: Motion, reference: Motion) -> Motion:
    """``ground_feet``, then ``lock_feet``, then ``ground_feet`` again: feet at the
    reference's ground height and not sliding where the reference's feet are planted."""
    return ground_feet(lock_feet(ground_feet(motion, reference), reference), reference)


def hold_frames(motion: Motion, hold: int) -> Motion:
    """Stepped timing: every block of ``hold`` frames repeats its first frame (stop-motion)."""
    hold = int(hold)
    if hold < 1:
        raise StyleError(f"hold_frames: hold must be >= 1, got {hold}")
    idx = (np.arange(motion.num_frames) // hold) * hold
    return motion.replace(local_rot=motion.local_rot[idx], root_pos=motion.root_pos[idx])


def time_warp(motion: Motion, rate: np.ndarray) -> Motion:
    """Variable playback speed: ``rate`` (F,) > 0 is the speed at each input frame (2 =
    twice as fast there). Output frames sample the input at accumulated times, same fps."""
    rate = np.asarray(rate, dtype=np.float64)
    if rate.shape != (motion.num_frames,) or not np.all(np.isfinite(rate)) or np.any(rate <= 0):
        raise StyleError(f"time_warp: rate must be ({motion.num_frames},) positive, got {rate.shape}")
    last = motion.num_frames - 1
    src = [0.0]
    while src[-1] < last:
        src.append(src[-1] + float(np.interp(src[-1], np.arange(motion.num_frames), rate)))
    src = np.minimum(np.array(src), last)
    return motion.sample_at(src / motion.fps)


def two_bone_ik(motion: Motion, chain: tuple[str, str, str], target: np.ndarray, pole: np.ndarray) -> Motion:
    """Analytic two-bone IK: rotate ``chain = (root, mid, end)`` joints (e.g. shoulder,
    elbow, wrist) so that ``end`` reaches ``target`` (F, 3) world positions, with the mid
    joint bent towards the ``pole`` direction (F, 3). Out-of-reach targets are approached
    along the root→target line. Only the root's and mid's local rotations change (the end
    joint keeps its local rotation, so the hand follows the forearm)."""
    a_j, b_j, c_j = (_joint(n) for n in chain)
    parent = int(motion.skeleton.parents[a_j])
    f = motion.num_frames
    target = np.broadcast_to(np.asarray(target, np.float64), (f, 3))
    pole = np.broadcast_to(np.asarray(pole, np.float64), (f, 3))
    pos, g = motion.fk()
    d1, d2 = kinematics.two_bone_ik(pos[:, a_j], pos[:, b_j], pos[:, c_j], target, pole)
    ga = rot.q_mul(d1, g[:, a_j])
    gb = rot.q_mul(d2, rot.q_mul(d1, g[:, b_j]))
    q = np.array(motion.local_rot)
    gp = g[:, parent] if parent >= 0 else rot.q_identity((f,))
    q[:, a_j] = rot.q_mul(rot.q_conj(gp), ga)
    q[:, b_j] = rot.q_mul(rot.q_conj(ga), gb)
    return motion.replace(local_rot=q)


def aim_joint(motion: Motion, joint: str, child: str, direction: np.ndarray, weight: float = 1.0) -> Motion:
    """Rotate ``joint`` (globally, by the shortest rotation, scaled by ``weight`` in [0, 1])
    so that the bone to ``child`` points along ``direction`` (3,) or (F, 3), world frame."""
    j, c = _joint(joint), _joint(child)
    f = motion.num_frames
    pos, g = motion.fk()
    direction = np.broadcast_to(np.asarray(direction, np.float64), (f, 3))
    delta = rot.q_between(pos[:, c] - pos[:, j], direction)
    delta = rot.q_slerp(rot.q_identity((f,)), delta, np.full((f, 1), float(weight)))
    parent = int(motion.skeleton.parents[j])
    q = np.array(motion.local_rot)
    q[:, j] = rot.q_mul(rot.q_conj(g[:, parent]), rot.q_mul(delta, g[:, j]))
    return motion.replace(local_rot=q)


def _body_to_world(motion: Motion, offset_body: np.ndarray, origin: str = "pelvis",
                   heading_seconds: float = 0.5) -> np.ndarray:
    """World positions (F, 3) of an offset (3,) given in the heading frame of ``origin``."""
    pos = motion.positions()
    h = heading_q(motion, heading_seconds)
    return pos[:, _joint(origin)] + rot.q_rotate(h, np.broadcast_to(offset_body, (motion.num_frames, 3)))


def _body_dir(motion: Motion, d_body: np.ndarray, heading_seconds: float = 0.5) -> np.ndarray:
    h = heading_q(motion, heading_seconds)
    return rot.q_rotate(h, np.broadcast_to(np.asarray(d_body, np.float64), (motion.num_frames, 3)))


def _arm_targets(motion: Motion, intensity: float, wrist_body: dict[str, np.ndarray],
                 pole_body: dict[str, np.ndarray], origin: str = "pelvis") -> Motion:
    """Move both wrists towards body-frame targets by two-bone IK, blended by intensity
    (the target and the pole are interpolated from the current pose)."""
    out = motion
    for s in ("l", "r"):
        pos = out.positions()
        sh, el, wr = _J[f"{s}_shoulder"], _J[f"{s}_elbow"], _J[f"{s}_wrist"]
        goal = _body_to_world(out, wrist_body[s], f"{s}_shoulder" if origin == "shoulder" else origin)
        tgt = pos[:, wr] + intensity * (goal - pos[:, wr])
        reach = pos[:, wr] - pos[:, sh]
        reach /= np.maximum(np.linalg.norm(reach, axis=-1, keepdims=True), 1e-9)
        cur = pos[:, el] - pos[:, sh]
        cur = cur - np.sum(cur * reach, -1, keepdims=True) * reach
        cur /= np.maximum(np.linalg.norm(cur, axis=-1, keepdims=True), 1e-9)
        want = _body_dir(out, pole_body[s])
        want /= np.linalg.norm(want, axis=-1, keepdims=True)
        pole = (1 - intensity) * cur + intensity * want
        out = two_bone_ik(out, (f"{s}_shoulder", f"{s}_elbow", f"{s}_wrist"), tgt, pole)
    return out


def _slerp_joint(motion: Motion, name: str, target: np.ndarray, t: float) -> Motion:
    """Blend one joint's local rotation towards a fixed rotation ``target`` (4,) by t."""
    j = _joint(name)
    q = np.array(motion.local_rot)
    q[:, j] = rot.q_slerp(q[:, j], np.broadcast_to(target, q[:, j].shape), np.full((len(q), 1), t))
    return motion.replace(local_rot=q)


def _ankle_separation(motion: Motion) -> np.ndarray:
    """Signed forward distance (F,) of the left ankle ahead of the right one (body frame)."""
    p = body_frame_positions(motion, smooth_seconds=0.5)
    return p[:, _J["l_ankle"], 2] - p[:, _J["r_ankle"], 2]


def _plantarflex_to(motion: Motion, target: np.ndarray, *, left: np.ndarray | None = None,
                    where: np.ndarray | None = None, max_angle: float = 1.0, iters: int = 16) -> Motion:
    """Point a foot's toes down, per frame, until its ball reaches the height ``target``
    (F,) — the foot rises onto its toes instead of leaving the ground. The foot is the left
    one where ``left`` (F,) is True (default: the stance, i.e. lower, foot); only frames
    where ``where`` (F,) is True (default all) change.

    Only the ankle's rotation changes, so the ankle position and the shin's global rotation
    are fixed and the ball height is a closed-form function of the extra angle, solved by
    bisection (it decreases while the foot turns towards pointing straight down)."""
    f = motion.num_frames
    rows = np.arange(f)
    left = stance_side(motion) if left is None else np.asarray(left, bool)
    ank = np.where(left, _J["l_ankle"], _J["r_ankle"])
    ball = np.where(left, _J["l_foot"], _J["r_foot"])
    pos, g = motion.fk()
    knee_g = g[rows, motion.skeleton.parents[ank]]
    ank_local = np.asarray(motion.local_rot)[rows, ank]
    ball_off = motion.skeleton.offsets[ball]  # (F, 3) in the ankle's frame

    def ball_height(phi: np.ndarray) -> np.ndarray:
        q = rot.q_mul(knee_g, rot.q_mul(rot.axis_angle_q(X, phi), ank_local))
        return pos[rows, ank, 1] + rot.q_rotate(q, ball_off)[:, 1]

    need = ball_height(np.zeros(f)) > target + 1e-4
    if where is not None:
        need &= np.asarray(where, bool)
    lo, hi = np.zeros(f), np.where(need, max_angle, 0.0)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        above = ball_height(mid) > target
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    phi = smooth(0.5 * (lo + hi), 1.0)
    q = np.array(motion.local_rot)
    q[rows, ank] = rot.q_mul(rot.axis_angle_q(X, phi), ank_local)
    return motion.replace(local_rot=q)


def _sides(deg_left: float, axis: np.ndarray, joint: str, i: float) -> dict:
    """Offsets for the l_/r_ pair of ``joint``: the left one turns by ``deg_left * i``
    about ``axis``, the right one by the mirror image (x kept, y and z negated)."""
    a = _D(deg_left) * i * axis
    mirrored = a * np.array([1.0, -1.0, -1.0])
    return {f"l_{joint}": a, f"r_{joint}": mirrored}


def _merge(*ds: dict) -> dict:
    out: dict = {}
    for d in ds:
        for k, v in d.items():
            out[k] = out.get(k, 0.0) + np.asarray(v, np.float64)
    return out


def _elbow_flex(deg: float, i: float) -> dict:
    """Elbow flexion (forearm forward) for both arms hanging at the side: about local Y,
    negative for the left arm, positive for the right."""
    return {"l_elbow": -_D(deg) * i * Y, "r_elbow": _D(deg) * i * Y}


# =========================================================================== operators
def neutral(motion: Motion, intensity: float = 1.0) -> Motion:
    """Identity: the motion as it is (labels: "normal walking", "neutral")."""
    _check(motion, intensity, "neutral")
    return motion


def old(motion: Motion, intensity: float = 1.0, *, hunch_deg: float = 28.0, knee_bend_deg: float = 30.0,
        step_reduction: float = 0.45, slowdown: float = 0.5) -> Motion:
    """Old / elderly: hunched spine, bent knees, smaller and slower steps, lower pelvis.

    The spine bends forward by ``hunch_deg`` (split over spine1-3) while the neck extends to
    keep looking ahead; knees bend by ``knee_bend_deg`` (hips flex and ankles compensate to
    keep the feet flat); leg and arm swing amplitudes and the stride shrink by
    ``step_reduction``; the clip plays ``1 + slowdown`` times slower. All scaled by intensity.
    """
    i = _check(motion, intensity, "old")
    if i == 0:
        return motion
    k = knee_bend_deg
    m = scale_deviation(motion, {**{n: 1 - step_reduction * i for n in LEG_JOINTS},
                                 **{n: 1 - 0.5 * i for n in ARM_JOINTS},
                                 **{n: 1 - 0.3 * i for n in SPINE_JOINTS}})
    m = offset_joints(m, _merge(
        {"spine1": _D(0.4 * hunch_deg) * i * X, "spine2": _D(0.3 * hunch_deg) * i * X,
         "spine3": _D(0.3 * hunch_deg) * i * X, "neck": -_D(0.4 * hunch_deg) * i * X,
         "head": -_D(0.1 * hunch_deg) * i * X},
        {"l_hip": -_D(0.6 * k) * i * X, "r_hip": -_D(0.6 * k) * i * X,
         "l_knee": _D(k) * i * X, "r_knee": _D(k) * i * X,
         "l_ankle": -_D(0.4 * k) * i * X, "r_ankle": -_D(0.4 * k) * i * X},
        {"l_shoulder": -_D(10) * i * X, "r_shoulder": -_D(10) * i * X},
        _elbow_flex(20, i),
    ))
    m = scale_stride(m, 1 - step_reduction * i)
    m = settle_feet(m, motion)
    return m.time_scaled(1 + slowdown * i).replace(name=_named(motion, "old", i))


def proud(motion: Motion, intensity: float = 1.0, *, chest_deg: float = 12.0, shoulders_back_deg: float = 12.0,
          arm_swing: float = 0.8) -> Motion:
    """Proud: chest up (upper spine extends by ``chest_deg``), chin up, shoulders back
    (collars rotate back by ``shoulders_back_deg``), arm swing amplitude ``1 + arm_swing``
    times bigger, a slightly longer stride."""
    i = _check(motion, intensity, "proud")
    if i == 0:
        return motion
    m = scale_deviation(motion, {**{n: 1 + arm_swing * i for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow")},
                                 **{n: 1 + 0.1 * i for n in ("l_hip", "r_hip", "l_knee", "r_knee")}})
    m = offset_joints(m, _merge(
        {"spine2": -_D(0.5 * chest_deg) * i * X, "spine3": -_D(0.5 * chest_deg) * i * X,
         "neck": -_D(4) * i * X, "head": -_D(4) * i * X},
        _sides(shoulders_back_deg, Y, "collar", i),
    ))
    m = scale_stride(m, 1 + 0.1 * i)
    m = settle_feet(m, motion)
    return m.replace(name=_named(motion, "proud", i))


def sad(motion: Motion, intensity: float = 1.0, *, head_down_deg: float = 28.0, slump_deg: float = 14.0,
        amplitude_reduction: float = 0.4, slowdown: float = 0.4) -> Motion:
    """Sad / tired: head hangs down (neck + head flex by ``head_down_deg``), upper back
    slumps by ``slump_deg``, shoulders drop and roll forward, every joint's motion amplitude
    and the stride shrink by ``amplitude_reduction``, the clip plays ``1 + slowdown`` slower."""
    i = _check(motion, intensity, "sad")
    if i == 0:
        return motion
    m = scale_deviation(motion, {n: 1 - amplitude_reduction * i for n in CANONICAL_JOINTS})
    m = offset_joints(m, _merge(
        {"spine2": _D(0.5 * slump_deg) * i * X, "spine3": _D(0.5 * slump_deg) * i * X,
         "neck": _D(0.5 * head_down_deg) * i * X, "head": _D(0.5 * head_down_deg) * i * X},
        _sides(-8, Z, "collar", i), _sides(-8, Y, "collar", i),
    ))
    m = scale_stride(m, 1 - 0.35 * i)
    m = settle_feet(m, motion)
    return m.time_scaled(1 + slowdown * i).replace(name=_named(motion, "sad", i))


def bouncy(motion: Motion, intensity: float = 1.0, *, bounce_m: float = 0.05, speedup: float = 0.3,
           arm_swing: float = 0.3) -> Motion:
    """Happy / bouncy: the pelvis rises by up to ``bounce_m`` at every mid-stance (when the
    feet pass each other), the stance foot rising onto its toes so it stays on the ground;
    bigger arm swing; plays ``1 + speedup`` times faster."""
    i = _check(motion, intensity, "bouncy")
    if i == 0:
        return motion
    sep = np.abs(_ankle_separation(motion))
    if sep.max() > 0.1:
        lift = 1.0 - sep / sep.max()
    else:  # not a walk: bounce twice a second
        t = np.arange(motion.num_frames) / motion.fps
        lift = 0.5 - 0.5 * np.cos(2 * np.pi * 2.0 * t)
    m = scale_deviation(motion, {n: 1 + arm_swing * i for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow")})
    p = np.array(m.root_pos)
    p[:, 1] += bounce_m * i * smooth(lift, 1.0)
    m = m.replace(root_pos=p)
    m = _plantarflex_to(m, lower_foot_height(motion))
    m = settle_feet(m, motion)
    return m.time_scaled(1.0 / (1 + speedup * i)).replace(name=_named(motion, "bouncy", i))


def zombie(motion: Motion, intensity: float = 1.0, *, stiffness: float = 0.75, slowdown: float = 0.6) -> Motion:
    """Zombie: both arms stretched forward at shoulder height (wrists ~0.45 m in front of
    the shoulders, hands drooping), stiff legs (knees blended towards nearly straight by
    ``stiffness``), short shuffling steps, head pushed forward, ``1 + slowdown`` slower."""
    i = _check(motion, intensity, "zombie")
    if i == 0:
        return motion
    m = scale_deviation(motion, {"l_hip": 1 - 0.35 * i, "r_hip": 1 - 0.35 * i,
                                 "l_ankle": 1 - 0.5 * i, "r_ankle": 1 - 0.5 * i})
    straight = rot.axis_angle_q(X, _D(5.0))
    for s in ("l", "r"):
        m = _slerp_joint(m, f"{s}_knee", straight, stiffness * i)
    m = offset_joints(m, {"spine1": _D(6) * i * X, "neck": _D(10) * i * X, "head": -_D(4) * i * X})
    m = scale_stride(m, 1 - 0.4 * i)
    m = settle_feet(m, motion)
    m = _arm_targets(m, i, {"l": np.array([-0.04, -0.05, 0.47]), "r": np.array([0.04, -0.05, 0.47])},
                     {"l": np.array([0.0, -1.0, 0.0]), "r": np.array([0.0, -1.0, 0.0])}, origin="shoulder")
    for s in ("l", "r"):
        m = aim_joint(m, f"{s}_wrist", f"{s}_hand", _body_dir(m, np.array([0.0, -0.5, 1.0])), i)
    return m.time_scaled(1 + slowdown * i).replace(name=_named(motion, "zombie", i))


def sneaky(motion: Motion, intensity: float = 1.0, *, crouch_deg: float = 40.0, slowdown: float = 0.7) -> Motion:
    """Sneaky: crouched (knees bend by ``crouch_deg``, hips flex, torso leans forward),
    arms held forward with bent elbows, short careful steps, ``1 + slowdown`` slower."""
    i = _check(motion, intensity, "sneaky")
    if i == 0:
        return motion
    k = crouch_deg
    m = scale_deviation(motion, {**{n: 1 - 0.3 * i for n in LEG_JOINTS}, **{n: 1 - 0.4 * i for n in ARM_JOINTS}})
    m = offset_joints(m, _merge(
        {"l_hip": -_D(0.55 * k) * i * X, "r_hip": -_D(0.55 * k) * i * X,
         "l_knee": _D(k) * i * X, "r_knee": _D(k) * i * X,
         "l_ankle": -_D(0.45 * k) * i * X, "r_ankle": -_D(0.45 * k) * i * X,
         "spine1": _D(8) * i * X, "spine2": _D(6) * i * X, "spine3": _D(4) * i * X,
         "neck": -_D(10) * i * X, "head": -_D(4) * i * X,
         "l_shoulder": -_D(20) * i * X, "r_shoulder": -_D(20) * i * X},
        _elbow_flex(45, i),
    ))
    m = scale_stride(m, 1 - 0.35 * i)
    m = settle_feet(m, motion)
    return m.time_scaled(1 + slowdown * i).replace(name=_named(motion, "sneaky", i))


def robotic(motion: Motion, intensity: float = 1.0, *, max_hold: int = 5, stiffness: float = 0.85) -> Motion:
    """Robotic: stiff spine, neck, head, wrists and pelvis (their motion amplitude shrinks
    by ``stiffness``), stiff arms (shoulder swing halved, elbows frozen at their mean), and
    stepped timing: each pose is held for ``1 + round((max_hold - 1) * intensity)`` frames."""
    i = _check(motion, intensity, "robotic")
    if i == 0:
        return motion
    stiff = ("pelvis", "spine1", "spine2", "spine3", "neck", "head", "l_collar", "r_collar", "l_wrist", "r_wrist",
             "l_hand", "r_hand")
    m = scale_deviation(motion, {**{n: 1 - stiffness * i for n in stiff},
                                 "l_shoulder": 1 - 0.5 * i, "r_shoulder": 1 - 0.5 * i,
                                 "l_elbow": 1 - 0.9 * i, "r_elbow": 1 - 0.9 * i})
    m = settle_feet(m, motion)
    hold = 1 + int(round((max_hold - 1) * i))
    return hold_frames(m, hold).replace(name=_named(motion, "robotic", i))


def drunk(motion: Motion, intensity: float = 1.0, *, sway_m: float = 0.12, sway_hz: float = 0.35,
          phase: float = 0.0) -> Motion:
    """Drunk: a slow lateral sway of the pelvis (``sway_m`` amplitude at ``sway_hz``, plus a
    slower irregular component) that makes the path wobble, the body turning along the
    wobbly path, the torso and pelvis rolling against the sway, the head lolling; a little
    slower."""
    i = _check(motion, intensity, "drunk")
    if i == 0:
        return motion
    f, fps = motion.num_frames, motion.fps
    t = np.arange(f) / fps
    w = 2 * np.pi * sway_hz
    lat = sway_m * i * (np.sin(w * t + phase) + 0.4 * np.sin(0.61 * w * t + 1.3 + phase))
    roll = np.cos(w * t + phase)
    left_dir = rot.q_rotate(heading_q(motion, 0.5), np.broadcast_to(X, (f, 3)))
    p = np.array(motion.root_pos)
    p += lat[:, None] * left_dir
    # Turn the body along the new path: yaw between the old and new horizontal velocity.
    v0 = np.gradient(motion.root_pos[:, [0, 2]], axis=0) if f > 1 else np.zeros((f, 2))
    v1 = np.gradient(p[:, [0, 2]], axis=0) if f > 1 else np.zeros((f, 2))
    cross = v0[:, 1] * v1[:, 0] - v0[:, 0] * v1[:, 1]  # yaw about +Y from v0 to v1 (x = sin, z = cos)
    dot = np.sum(v0 * v1, -1)
    moving = np.linalg.norm(v0, axis=-1) * fps > 0.2
    yaw = smooth(np.where(moving, np.arctan2(cross, dot), 0.0), 2.0)
    m = motion.replace(root_pos=p)
    m = offset_joints(m, {
        "pelvis": np.stack([np.zeros(f), yaw, _D(3) * i * roll], -1),
        "spine1": (_D(-7) * i * roll)[:, None] * Z, "spine2": (_D(-6) * i * roll)[:, None] * Z,
        "spine3": (_D(-4) * i * roll)[:, None] * Z,
        "head": np.stack([_D(5) * i * np.sin(2 * np.pi * 0.55 * t + phase), np.zeros(f),
                          _D(7) * i * np.sin(2 * np.pi * 0.8 * t + phase)], -1),
    })
    m = scale_deviation(m, {n: 1 + 0.2 * i for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow")})
    m = settle_feet(m, motion)
    return m.time_scaled(1 + 0.15 * i).replace(name=_named(motion, "drunk", i))


def arms_behind_back(motion: Motion, intensity: float = 1.0, *, behind_m: float = 0.17) -> Motion:
    """Arms behind the back: both wrists held together behind the pelvis (``behind_m``
    behind it in the body frame, elbows out and back), shoulders slightly pulled back."""
    i = _check(motion, intensity, "arms_behind_back")
    if i == 0:
        return motion
    m = offset_joints(motion, _sides(8, Y, "collar", i))
    m = _arm_targets(m, i, {"l": np.array([0.045, 0.03, -behind_m]), "r": np.array([-0.045, 0.03, -behind_m])},
                     {"l": np.array([1.0, -0.3, -1.0]), "r": np.array([-1.0, -0.3, -1.0])})
    for s, x in (("l", -1.0), ("r", 1.0)):
        m = aim_joint(m, f"{s}_wrist", f"{s}_hand", _body_dir(m, np.array([x, -0.4, -0.2])), i)
    return m.replace(name=_named(motion, "arms_behind_back", i))


def hands_on_hips(motion: Motion, intensity: float = 1.0, *, hip_width_m: float = 0.20) -> Motion:
    """Hands on hips (akimbo): each wrist on the side of the pelvis (``hip_width_m`` out,
    a little above the pelvis joint), elbows out to the sides, fingers pointing forward-down."""
    i = _check(motion, intensity, "hands_on_hips")
    if i == 0:
        return motion
    m = _arm_targets(motion, i, {"l": np.array([hip_width_m, 0.07, -0.02]), "r": np.array([-hip_width_m, 0.07, -0.02])},
                     {"l": np.array([1.0, 0.0, -0.5]), "r": np.array([-1.0, 0.0, -0.5])})
    for s, x in (("l", -0.3), ("r", 0.3)):
        m = aim_joint(m, f"{s}_wrist", f"{s}_hand", _body_dir(m, np.array([x, -0.6, 0.75])), i)
    return m.replace(name=_named(motion, "hands_on_hips", i))


def limping(motion: Motion, intensity: float = 1.0, *, side: str = "right", stiffness: float = 0.8,
            hurry: float = 0.6) -> Motion:
    """Limping: the ``side`` leg is stiff (its knee blended towards straight by
    ``stiffness``; while it swings the hip circumducts outwards and the good leg vaults
    onto its toes to let it pass), its stance is short (playback ``1 + hurry`` times faster
    while it bears the weight, slower on the good leg), and the trunk leans over it."""
    i = _check(motion, intensity, "limping")
    if i == 0:
        return motion
    s = _side(side)
    good = "r" if s == "l" else "l"
    left_down = stance_side(motion)
    bad = smooth((left_down == (s == "l")).astype(np.float64), 1.5)  # 1 while the bad leg bears weight
    swing = 1.0 - bad
    m = scale_deviation(motion, {f"{s}_ankle": 1 - 0.6 * i})
    j = _joint(f"{s}_knee")
    q = np.array(m.local_rot)
    straight = np.broadcast_to(rot.axis_angle_q(X, _D(6.0)), q[:, j].shape)
    q[:, j] = rot.q_slerp(q[:, j], straight, np.full((len(q), 1), stiffness * i))
    m = m.replace(local_rot=q)
    out = 1.0 if s == "l" else -1.0  # +Z rotation lifts the left leg outwards
    lean = -out * _D(8) * i * bad  # lean over the bad leg while it bears weight
    m = offset_joints(m, {f"{s}_hip": (out * _D(7) * i * swing)[:, None] * Z,
                          "spine1": lean[:, None] * Z, "spine2": 0.5 * lean[:, None] * Z})
    m = ground_feet(m, motion)
    # The stiff leg may now be the lower one while it swings: the good stance foot then
    # floats; it rises onto its toes (vaulting) to touch the ground again.
    m = _plantarflex_to(m, lower_foot_height(motion), left=np.full(m.num_frames, good == "l"),
                        where=swing > 0.5)
    m = settle_feet(m, motion)
    rate = 1.0 + i * (hurry * bad - 0.25 * (1.0 - bad))
    return time_warp(m, rate).replace(name=_named(motion, "limping", i))


def energetic(motion: Motion, intensity: float = 1.0, *, speedup: float = 0.35, amplitude: float = 0.3) -> Motion:
    """Energetic / fast: bigger leg swing (``1 + amplitude``) and arm swing, pumping arms
    (elbows bent), a slight forward lean, longer stride, ``1 + speedup`` times faster."""
    i = _check(motion, intensity, "energetic")
    if i == 0:
        return motion
    m = scale_deviation(motion, {**{n: 1 + amplitude * i for n in ("l_hip", "r_hip", "l_knee", "r_knee",
                                                                   "l_ankle", "r_ankle")},
                                 **{n: 1 + 0.5 * i for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow")}})
    m = offset_joints(m, _merge({"spine1": _D(5) * i * X, "neck": -_D(4) * i * X}, _elbow_flex(25, i)))
    m = scale_stride(m, 1 + amplitude * i)
    m = settle_feet(m, motion)
    return m.time_scaled(1.0 / (1 + speedup * i)).replace(name=_named(motion, "energetic", i))


def heavy(motion: Motion, intensity: float = 1.0, *, arms_out_deg: float = 18.0, slowdown: float = 0.35) -> Motion:
    """Heavy / strong: arms held out from the body (``arms_out_deg``), a wide stance,
    slightly bent knees, an exaggerated pelvis waddle, shorter steps, ``1 + slowdown`` slower."""
    i = _check(motion, intensity, "heavy")
    if i == 0:
        return motion
    m = scale_deviation(motion, {"pelvis": 1 + 1.0 * i})
    m = offset_joints(m, _merge(
        _sides(arms_out_deg, Z, "shoulder", i), _sides(4, Z, "hip", i), _sides(-4, Z, "ankle", i),
        {"spine1": _D(6) * i * X, "l_hip": -_D(7) * i * X, "r_hip": -_D(7) * i * X,
         "l_knee": _D(12) * i * X, "r_knee": _D(12) * i * X,
         "l_ankle": -_D(5) * i * X, "r_ankle": -_D(5) * i * X},
        _elbow_flex(15, i),
    ))
    m = scale_stride(m, 1 - 0.15 * i)
    m = settle_feet(m, motion)
    return m.time_scaled(1 + slowdown * i).replace(name=_named(motion, "heavy", i))


def tiptoe(motion: Motion, intensity: float = 1.0, *, toe_deg: float = 28.0, slowdown: float = 0.3) -> Motion:
    """Tiptoe: ankles plantar-flexed by ``toe_deg`` so the body rides on the balls of the
    feet (heels and pelvis higher), knees slightly bent, small steps, arms a little out for
    balance with bent elbows, ``1 + slowdown`` slower."""
    i = _check(motion, intensity, "tiptoe")
    if i == 0:
        return motion
    m = scale_deviation(motion, {n: 1 - 0.3 * i for n in LEG_JOINTS})
    m = offset_joints(m, _merge(
        {"l_ankle": _D(toe_deg) * i * X, "r_ankle": _D(toe_deg) * i * X,
         "l_knee": _D(8) * i * X, "r_knee": _D(8) * i * X, "l_hip": -_D(4) * i * X, "r_hip": -_D(4) * i * X},
        _sides(10, Z, "shoulder", i), _elbow_flex(30, i),
    ))
    m = scale_stride(m, 1 - 0.3 * i)
    m = settle_feet(m, motion)
    return m.time_scaled(1 + slowdown * i).replace(name=_named(motion, "tiptoe", i))


# =========================================================================== registry
@dataclass(frozen=True)
class StyleOp:
    """A named style operator with its text labels.

    Attributes:
        name: the style's name (the class label).
        fn: ``fn(motion, intensity=1.0, **params) -> Motion``.
        labels: 4-6 paraphrases used in training.
        held_out_labels: 2 paraphrases never used in training (unseen-paraphrase retrieval).
        description: what the operator does, in words.
        locomotion: whether it changes the legs / timing (the foot-grounding contract applies).
        sample_params: optional ``rng -> dict`` of random keyword parameters (phases, sides)
            that the library draws per source clip.
    """

    name: str
    fn: Callable[..., Motion]
    labels: tuple[str, ...]
    held_out_labels: tuple[str, ...]
    description: str
    locomotion: bool = True
    sample_params: Callable[[np.random.Generator], dict] | None = field(default=None, compare=False)

    def __call__(self, motion: Motion, intensity: float = 1.0, **params) -> Motion:
        return self.fn(motion, intensity, **params)


def _doc(fn: Callable) -> str:
    return " ".join((fn.__doc__ or "").split("\n\n")[0].split())


def _op(fn, labels, held, locomotion=True, sample_params=None) -> StyleOp:
    return StyleOp(fn.__name__, fn, tuple(labels), tuple(held), _doc(fn), locomotion, sample_params)


STYLES: dict[str, StyleOp] = {op.name: op for op in (
    _op(neutral, ("normal walking", "neutral", "a regular walk", "an ordinary person moving", "plain, natural motion"),
        ("nothing special, just moving", "a typical everyday gait"), locomotion=False),
    _op(old, ("an old man walking", "elderly person", "walks like a grandpa", "a frail old person shuffling",
              "aged, hunched gait"),
        ("a senior citizen taking small careful steps", "like an old granny")),
    _op(proud, ("proud", "walking proudly with the chest out", "a confident, proud stride",
                "chest up and shoulders back", "strutting like a champion"),
        ("a dignified, self-assured walk", "head held high with pride")),
    _op(sad, ("sad", "a sad person walking", "tired and depressed", "head hanging down, exhausted",
              "walking miserably"),
        ("a gloomy, weary walk", "dejected and worn out")),
    _op(bouncy, ("happy", "bouncy walk", "a cheerful person bouncing along", "springy, joyful steps",
                 "walking happily with a bounce"),
        ("light-hearted and full of spring", "an excited, bubbly gait")),
    _op(zombie, ("zombie", "walking like a zombie", "undead shuffle with arms stretched forward",
                 "a stiff-legged zombie", "the walking dead"),
        ("a corpse lurching forward, arms out", "like a mindless ghoul")),
    _op(sneaky, ("sneaky", "sneaking in a crouch", "moving stealthily", "a burglar creeping",
                 "crouched, quiet steps"),
        ("stalking prey silently", "slinking along unseen")),
    _op(robotic, ("robot", "moving like a robot", "robotic, mechanical movement", "stiff and jerky like a machine",
                  "an android walking"),
        ("a clunky automaton", "stop-motion, mechanical steps"),
        sample_params=lambda rng: {"max_hold": int(rng.integers(4, 7))}),
    _op(drunk, ("drunk", "a drunk man staggering", "swaying and stumbling", "tipsy, wobbly walk", "intoxicated"),
        ("someone who had too many beers", "lurching from side to side"),
        sample_params=lambda rng: {"phase": float(rng.uniform(0, 2 * np.pi)),
                                   "sway_hz": float(rng.uniform(0.25, 0.45))}),
    _op(arms_behind_back, ("arms behind back", "walking with hands behind the back", "hands clasped behind",
                           "a professor strolling, hands behind his back", "arms folded behind the body"),
        ("hands held together at the lower back", "like an inspecting general"), locomotion=False),
    _op(hands_on_hips, ("hands on hips", "akimbo", "arms akimbo", "with both hands on the hips",
                        "fists resting on the waist"),
        ("hands placed on the waist, elbows out", "posing like a superhero"), locomotion=False),
    _op(limping, ("limping", "a limp", "walking with an injured leg", "hobbling", "favouring one leg"),
        ("a wounded person dragging a stiff leg", "lame, uneven steps"),
        sample_params=lambda rng: {"side": "left" if rng.random() < 0.5 else "right"}),
    _op(energetic, ("energetic", "fast and energetic", "walking briskly", "in a hurry", "full of energy, quick steps"),
        ("rushing, power walk", "a vigorous, lively stride")),
    _op(heavy, ("heavy", "a heavy, strong man", "walking like a big bodybuilder", "lumbering",
                "a heavyweight stomping"),
        ("a massive brute plodding along", "bulky and powerful")),
    _op(tiptoe, ("tiptoe", "walking on tiptoes", "on the balls of the feet", "tiptoeing quietly", "on toes"),
        ("creeping on tippy-toes", "heels raised off the ground")),
)}


def get_style(name: str) -> StyleOp:
    """The registered ``StyleOp`` called ``name``; raises ``StyleError`` listing the names."""
    try:
        return STYLES[name]
    except KeyError:
        raise StyleError(f"unknown style {name!r}; styles are {sorted(STYLES)}") from None


def apply_style(motion: Motion, name: str, intensity: float = 1.0, **params) -> Motion:
    """Apply the registered style ``name`` at ``intensity`` (see ``STYLES``)."""
    return get_style(name)(motion, intensity, **params)
