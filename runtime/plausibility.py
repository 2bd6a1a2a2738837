"""Is this a standing human, which way is up, and in what unit? The sanity check of every
motion used as *human* motion (retargeting to the canonical skeleton, ``--style-motion``).

Readers report what a file says; files say odd things. The Bandai-Namco BVH files rest
every bone along +X (the standing pose exists only in the motion) and are in centimetres,
which a rest-pose height reads as inches; Z-up files, renamed rigs (``mixamorig:``,
``Bip01``) and quadrupeds handed in as human motion are the others. ``read_human_motion``
measures, on the source's joint map (``retarget.auto_joint_map``):

* **Rest pose.** Upright when the hips -> top direction (head, neck or chest; the
  shoulders when no torso joint is mapped) and the hips -> ankles direction are at least
  ``UPRIGHT_DEG`` apart and the hips are side by side (the left -> right hip direction
  more than 45 degrees off the body axis). A rest pose that is a line (its body's bones
  all within a few degrees of one direction), an L, or lies on its side is not.
* **Up.** From an upright rest pose: the world axis nearest its feet -> top direction
  (as ``rest_facing`` always did, so a Z-up rest is Z-up). Otherwise from the motion: the
  frames whose own pose is upright vote for the world axis nearest their feet -> top
  direction; the winner needs ``MIN_UPRIGHT_FRACTION`` of the frames, and the mean
  direction of its frames is snapped to it when within ``SNAP_DEG``. No upright frame
  (a quadruped), or a body that travels along that axis (lying down: crawling, sliding)
  is an ``ImplausibleMotionError``.
* **Re-rest.** A rest pose that is not upright is replaced by the upright frame with
  the greatest standing height (``re_rest``: FK of every frame unchanged).
* **Standing height and unit.** The median over the upright frames (the rest pose when
  none) of the height along up of the highest head/torso joint (end sites included)
  above the lowest foot joint, in world units; the unit is the candidate of
  ``formats.bvh.UNIT_CANDIDATES`` that makes it nearest ``STANDING_HEIGHT_M``
  (``guess_unit``). The Bandai walks: 1.36-1.45 m in centimetres.
* **Bone lengths.** Both legs' hip -> knee -> ankle chains non-degenerate, and the leg
  length ``LEG_FRACTION`` of the standing height (adults 0.5-0.6): else an error.

Corrections (a re-rest, a unit that makes the body implausibly tall or small) are logged
at INFO, naming what was found; what cannot be told is an ``ImplausibleMotionError`` (a ``FormatError`` naming the
file or clip in one line), never a silent guess.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.errors import ImplausibleMotionError, SkeletonError
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

#: Least angle (degrees) between hips -> top and hips -> ankles of an upright pose.
UPRIGHT_DEG = 150.0
#: Fraction of the frames that must stand upright along one axis for the motion to say "up".
MIN_UPRIGHT_FRACTION = 0.2
#: A measured up direction within this angle (degrees) of a world axis becomes that axis.
SNAP_DEG = 20.0
#: Typical height (metres) of a standing adult's highest head joint above the lowest foot joint.
STANDING_HEIGHT_M = 1.6
#: Plausible standing heights (metres) once the unit is known; outside, a warning.
STANDING_RANGE_M = (0.9, 2.5)
#: Plausible leg length (hip -> knee -> ankle) as a fraction of the standing height.
LEG_FRACTION = (0.3, 0.8)

_TOPS = ("head", "neck", "spine3", "spine2", "spine1")
_AXES = np.concatenate([np.eye(3), -np.eye(3)])
_AXIS_NAMES = ("+X", "+Y", "+Z", "-X", "-Y", "-Z")


@dataclass(frozen=True, eq=False)
class HumanReading:
    """What ``read_human_motion`` found (world units: file units times ``base``'s scale).

    Attributes:
        up: (3,) unit world up direction.
        up_name: the world axis it is (``"+Y"``), or ``"tilted"``.
        rest_upright: whether the skeleton's own rest pose is an upright body.
        rest_problem: why it is not (``"the rest pose is a line along +X"``), else ``""``.
        rest_frame: the frame the skeleton is re-rested on, or None.
        standing_height: median height of the top above the lowest foot, world units.
        unit: metres per world unit from that height (``guess_unit``).
        unit_name: its name (``"centimetres"``).
        leg_length: mean hip -> knee -> ankle length, world units.
        upright_fraction: fraction of frames whose pose is upright along ``up``.
    """

    up: np.ndarray
    up_name: str
    rest_upright: bool
    rest_problem: str
    rest_frame: int | None
    standing_height: float
    unit: float
    unit_name: str
    leg_length: float
    upright_fraction: float


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def _axis_name(v: np.ndarray, tol_deg: float = 1e-3) -> str:
    k = int(np.argmax(_AXES @ v))
    return _AXIS_NAMES[k] if float(_AXES[k] @ v) >= math.cos(math.radians(tol_deg)) else "tilted"


def _where(source: str | os.PathLike | None, motion: Motion) -> str:
    return os.fspath(source) if source is not None else f"clip {motion.name!r}"


def _world_scale(sk: Skeleton) -> float:
    """Length scale of ``base`` (world units per file unit)."""
    return float(abs(np.linalg.det(sk.base[:3, :3])) ** (1.0 / 3.0))


class _Body:
    """Joint indices of the body landmarks of a joint map, and their per-pose geometry."""

    def __init__(self, sk: Skeleton, joint_map: dict[str, str]):
        ix = {k: sk.index(v) for k, v in joint_map.items()}
        self.hips = [ix["l_hip"], ix["r_hip"]]
        self.ankles = [ix["l_ankle"], ix["r_ankle"]]
        self.knees = [ix["l_knee"], ix["r_knee"]]
        top = next((n for n in _TOPS if n in ix), None)
        if top is not None:
            self.top = [ix[top]]
            self.what_top = top
        else:  # no torso joint mapped: the shoulders (or collars) stand for the chest
            arms = [ix[f"{s}_{j}"] for j in ("collar", "shoulder") for s in "lr" if f"{s}_{j}" in ix][:2]
            self.top = arms
            self.what_top = "shoulders"
        # the highest head / torso joint and the lowest foot joint: their subtrees (end sites)
        below = lambda roots: sorted({j for j in range(len(sk)) if any(r in _chain(sk, j) for r in roots)})
        self.head = below(self.top) if top in ("head", "neck") else list(self.top)
        self.feet = below(self.ankles)
        # the body's bones: joints below the hips' nearest common ancestor, with their parents
        common = [j for j in _chain(sk, self.hips[0]) if j in _chain(sk, self.hips[1])]
        root = common[0] if common else -1
        body = below([root]) if common else list(range(len(sk)))
        self.bones = np.array([(j, int(sk.parents[j])) for j in body if j != root and sk.parents[j] >= 0],
                              dtype=np.int64).reshape(-1, 2)  # (B, 2) joint, parent

    def axes(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For poses ``pos`` (..., J, 3): the angle (degrees) between hips -> top and
        hips -> ankles, the unit feet -> top body axis (..., 3), and the cosine between
        the left -> right hip direction and that axis."""
        hips = pos[..., self.hips, :].mean(-2)
        ank = pos[..., self.ankles, :].mean(-2)
        top = pos[..., self.top, :].mean(-2)
        a, b = _unit(top - hips), _unit(ank - hips)
        ang = np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1.0, 1.0)))
        axis = _unit(top - ank)
        lat = np.abs(np.sum(_unit(pos[..., self.hips[0], :] - pos[..., self.hips[1], :]) * axis, -1))
        return ang, axis, lat

    def upright(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(...,) whether each pose is an upright body, and its body axis (..., 3)."""
        ang, axis, lat = self.axes(pos)
        return (ang >= UPRIGHT_DEG) & (lat < math.cos(math.radians(45.0))), axis

    def standing(self, pos: np.ndarray, up: np.ndarray) -> np.ndarray:
        """(...,) height along ``up`` of the highest head joint above the lowest foot joint."""
        return (pos[..., self.head, :] @ up).max(-1) - (pos[..., self.feet, :] @ up).min(-1)

    def leg_length(self, pos: np.ndarray) -> float:
        """Mean hip -> knee -> ankle length of one pose (J, 3)."""
        return float(np.mean([np.linalg.norm(pos[h] - pos[k]) + np.linalg.norm(pos[k] - pos[a])
                              for h, k, a in zip(self.hips, self.knees, self.ankles)]))


def _chain(sk: Skeleton, j: int) -> list[int]:
    out = []
    while j >= 0:
        out.append(j)
        j = int(sk.parents[j])
    return out


def _rest_problem(body: _Body, pos0: np.ndarray) -> str:
    """Why the rest pose ``pos0`` (J, 3) is not an upright body, or "" when it is."""
    ok, _ = body.upright(pos0)
    if bool(ok):
        return ""
    if len(body.bones):
        v = pos0[body.bones[:, 0]] - pos0[body.bones[:, 1]]  # (B, 3) bone vectors
        w, e = np.linalg.eigh(v.T @ v)  # length-weighted spread of the bone directions
        if w[-1] > 0 and w[-2] < 0.05 * w[-1]:
            d = e[:, -1] * np.sign(e[np.argmax(np.abs(e[:, -1])), -1])
            return f"the rest pose is a line along {_axis_name(d, 10.0)}"
    ang, _, lat = body.axes(pos0)
    if lat >= math.cos(math.radians(45.0)):
        return "the rest pose's hips lie one above the other"
    return f"the rest pose is not upright (hips -> {body.what_top} and hips -> ankles {float(ang):.0f} deg apart)"


def read_human_motion(motion: Motion, joint_map: dict[str, str] | None = None, *,
                      source: str | os.PathLike | None = None) -> HumanReading:
    """Measure ``motion`` as a human motion (module docstring); ``joint_map`` canonical name
    -> source joint (default ``retarget.auto_joint_map``), ``source`` the file for messages.

    Raises:
        ImplausibleMotionError: no legs, no upright rest pose and no upright frame (a
        quadruped, a body lying down throughout), degenerate or implausible legs.
    """
    from motions_runtime.retarget import auto_joint_map

    where = _where(source, motion)
    sk = motion.skeleton
    try:
        jm = dict(joint_map) if joint_map is not None else auto_joint_map(sk)
        body = _Body(sk, jm)
    except (SkeletonError, KeyError) as e:
        raise ImplausibleMotionError(where, f"not a human skeleton: {e}") from None
    if not body.top:
        raise ImplausibleMotionError(where, "not a human skeleton: no torso, neck, head or arms found above the hips")
    pos0, _ = sk.rest_global()
    pos, _ = motion.fk()  # (F, J, 3) world
    problem = _rest_problem(body, pos0)
    ok_t, axis_t = body.upright(pos)  # (F,), (F, 3)
    frame = None
    if not problem:
        up = _AXES[int(np.argmax(_AXES @ body.axes(pos0)[1]))]
    else:
        up = _vote_up(ok_t, axis_t)
        if up is None:
            raise ImplausibleMotionError(
                where, f"cannot tell which way is up: {problem} and the body stands upright (torso above the "
                       f"legs) in {int(ok_t.sum())} of {len(ok_t)} frames; not a standing human motion "
                       "(a quadruped, or lying down throughout)")
    along = ok_t & (np.sum(axis_t * up, -1) >= math.cos(math.radians(45.0)))
    heights = body.standing(pos, up)  # (F,)
    if problem:
        cand = np.flatnonzero(along & (np.sum(axis_t * up, -1) >= math.cos(math.radians(SNAP_DEG))))
        cand = cand if cand.size else np.flatnonzero(along)
        frame = int(cand[np.argmax(heights[cand])])
        ref = pos[frame]
    else:
        ref = pos0
    if not problem:  # an upright rest is the standing pose (a clip may sit or crouch throughout)
        height = float(body.standing(pos0, up))
    else:
        height = float(np.median(heights[along])) if along.any() else float(body.standing(pos0, up))
    legs = body.leg_length(ref)
    if not (height > 0 and legs > 0.02 * height):
        raise ImplausibleMotionError(where, f"degenerate legs: hip -> knee -> ankle {legs:.3g} units for a standing "
                                            f"height of {height:.3g} units")
    if problem:  # up came from the motion: a human travels across it, not along it
        hips = pos[:, body.hips].mean(1)  # (F, 3)
        d = hips[-1] - hips[0]
        if np.linalg.norm(d) > legs and abs(float(d @ up)) > 0.5 * np.linalg.norm(d):
            raise ImplausibleMotionError(
                where, f"cannot tell which way is up: {problem} and the body's feet -> head axis ({_axis_name(up)}) "
                       f"is the way it travels ({np.linalg.norm(d):.3g} units): lying down (crawling, sliding), "
                       "not standing")
    frac = legs / height
    if not LEG_FRACTION[0] <= frac <= LEG_FRACTION[1]:
        raise ImplausibleMotionError(where, f"not a human body: the legs are {frac:.2f} of the standing height "
                                            f"(humans {LEG_FRACTION[0]}-{LEG_FRACTION[1]})")
    unit, unit_name = standing_unit(height)
    return HumanReading(up=up, up_name=_axis_name(up), rest_upright=not problem, rest_problem=problem,
                        rest_frame=frame, standing_height=height, unit=unit, unit_name=unit_name,
                        leg_length=legs, upright_fraction=float(along.mean()))


def _vote_up(ok: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    """Up from the upright frames (``ok`` (F,), body axes (F, 3)): the world axis most of
    them stand along, refined by their mean axis; None when under ``MIN_UPRIGHT_FRACTION``."""
    if not ok.any():
        return None
    near = np.argmax(axis @ _AXES.T, axis=-1)  # (F,) nearest world axis
    votes = np.bincount(near[ok], minlength=6)
    k = int(np.argmax(votes))
    if votes[k] < MIN_UPRIGHT_FRACTION * len(ok):
        return None
    mean = _unit(axis[ok & (near == k)].mean(0))
    return _AXES[k].copy() if float(mean @ _AXES[k]) >= math.cos(math.radians(SNAP_DEG)) else mean


def standing_unit(height: float) -> tuple[float, str]:
    """The unit (metres per world unit) and its name that make a standing ``height``
    (world units) nearest ``STANDING_HEIGHT_M`` (``formats.bvh.guess_unit``)."""
    from motions_runtime.formats.bvh import UNIT_CANDIDATES, guess_unit

    unit = guess_unit(height, target=STANDING_HEIGHT_M, quiet=True)
    name = next(n for n, u in UNIT_CANDIDATES.items() if u == unit)
    return unit, name


def unit_of_motion(motion: Motion, *, source: str | os.PathLike | None = None) -> tuple[float, str, float] | None:
    """Metres per *file* unit of a human ``motion`` from its standing height: (unit, unit
    name, standing height in metres); None when it is not measurable as a human (the
    caller keeps its own guess). A height outside ``STANDING_RANGE_M`` is logged."""
    try:
        r = read_human_motion(motion, source=source)
    except ImplausibleMotionError as e:
        log.debug("%s: no standing height (%s)", _where(source, motion), e.problem)
        return None
    metres = r.standing_height * r.unit
    if not STANDING_RANGE_M[0] <= metres <= STANDING_RANGE_M[1]:
        log.warning("%s: standing height %.4g units is %.3g m in the most plausible unit (%s); pass the unit "
                    "explicitly if that is wrong", _where(source, motion), r.standing_height, metres, r.unit_name)
    return r.unit * _world_scale(motion.skeleton), r.unit_name, metres


def re_rest(motion: Motion, frame: int, *, unit: float | None = None) -> Motion:
    """``motion`` on a skeleton whose rest pose is its frame ``frame``.

    The new skeleton has the same names and parents, identity rest rotations, unit
    scales, no ``base``, and rest offsets = that frame's world bone vectors (world
    positions of the roots); the new local rotations are the same world motion relative
    to that rest (``G'(t) = G(t) G(frame)^-1``), the root and animated joint translations
    the same world positions. FK of every frame is unchanged (exactly for skeletons
    whose rest scales and ``base`` scale uniformly; the error is logged otherwise).
    ``unit``: metres per world unit of the new skeleton (default: the old unit over
    ``base``'s scale).
    """
    sk = motion.skeleton
    if not 0 <= frame < motion.num_frames:
        raise SkeletonError(f"re_rest: frame {frame} outside the clip's {motion.num_frames} frames")
    pos, q = motion.fk()  # (F, J, 3), (F, J, 4) world
    par = sk.parents
    child = np.flatnonzero(par >= 0)
    offsets = pos[frame].copy()
    offsets[child] = pos[frame, child] - pos[frame, par[child]]
    g = rot.q_mul(q, rot.q_conj(q[frame])[None])  # (F, J, 4) world rotation away from the frame
    local = g.copy()
    local[:, child] = rot.q_mul(rot.q_conj(g[:, par[child]]), g[:, child])
    jp = None
    if motion.translated:
        tr = np.asarray(motion.translated)
        jp = pos[:, tr].copy()
        has_par = par[tr] >= 0
        if has_par.any():
            t, p = tr[has_par], par[tr[has_par]]
            jp[:, has_par] = rot.q_rotate(rot.q_conj(g[:, p]), pos[:, t] - pos[:, p])
    unit = sk.unit / _world_scale(sk) if unit is None else unit
    new = Skeleton(sk.names, sk.parents, offsets, unit=float(unit))
    out = Motion(new, rot.q_continuous(rot.q_normalize(local), axis=0), pos[:, 0], motion.fps, motion.name,
                 motion.translated, jp)
    err = float(np.abs(out.positions() - pos).max())
    size = float(np.ptp(pos[frame], axis=0).max())
    if err > 1e-6 * max(size, 1e-9):
        log.warning("re_rest %s: non-uniform rest scales; joint positions moved by up to %.3g units", motion.name, err)
    return out


def prepare_human_motion(motion: Motion, joint_map: dict[str, str] | None = None, *,
                         source: str | os.PathLike | None = None) -> tuple[Motion, dict[str, str], HumanReading]:
    """The sanity check before a motion is used as human motion: ``read_human_motion``,
    then, when the rest pose is not upright, the motion re-rested on its most upright
    frame (``re_rest``) and the joint map rebuilt on that rest (unless given). Logs every
    correction at INFO. Returns (motion, joint map, reading); raises
    ``ImplausibleMotionError`` (module docstring)."""
    from motions_runtime.retarget import auto_joint_map

    where = _where(source, motion)
    r = read_human_motion(motion, joint_map, source=source)
    metres = r.standing_height * r.unit
    said = motion.skeleton.unit / _world_scale(motion.skeleton)  # metres per world unit, as the reader said
    said_ok = STANDING_RANGE_M[0] <= r.standing_height * said <= STANDING_RANGE_M[1]
    if not said_ok:  # not a correction (the output does not depend on it): debug only
        log.debug("%s: units: %.4g m per unit makes the body %.3g m tall; %s would make it %.0f cm (retargeting "
                 "scales by leg length, so its output is the same)", where, said, r.standing_height * said,
                 r.unit_name, 100 * metres)
    log.debug("%s: up %s, standing height %.0f cm, legs %.2f of it, upright in %.0f %% of frames", where, r.up_name,
              100 * metres, r.leg_length / r.standing_height, 100 * r.upright_fraction)
    if r.rest_frame is None:
        jm = dict(joint_map) if joint_map is not None else auto_joint_map(motion.skeleton)
        return motion, jm, r
    log.info("%s: %s: re-rested on frame %d (up %s from the motion, upright in %.0f %% of frames)", where,
             r.rest_problem, r.rest_frame, r.up_name, 100 * r.upright_fraction)
    out = re_rest(motion, r.rest_frame, unit=said if said_ok else r.unit)
    try:
        jm = dict(joint_map) if joint_map is not None else auto_joint_map(out.skeleton)
    except SkeletonError as e:
        raise ImplausibleMotionError(where, f"not a human skeleton once re-rested on frame {r.rest_frame}: {e}") from None
    return out, jm, r
