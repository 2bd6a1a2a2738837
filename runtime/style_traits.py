"""Real-style traits: how a clip moves, in numbers a person would name (numpy only).

A style prompt given as motion, a stylised output and a real style-labelled take are all
measured the same way, on world joint positions (forward kinematics of the clip, so the rest
pose may be anything: a T-pose, or Bandai-Namco's line along +X), on ANY biped skeleton
(its landmarks come from ``bodyparts.body_parts``):

- pelvis: the parent of the leg chains' first joints (their lowest common ancestor);
- head: the torso joint highest on average over the clip;
- shoulder centre: the midpoint of the first joints of the two arm chains (the head when the
  skeleton has no arms);
- hands / feet: ``BodyParts.hands`` / ``BodyParts.feet`` (the ends of the arm / leg chains);
- up: +Y of the world (after ``Skeleton.base``, as the readers give it);
- forward: the pelvis's mean horizontal travel direction (start to end of the clip) when it
  travels faster than ``IN_PLACE_SPEED`` heights per second, else the body's facing
  ``left x up`` with left the mean horizontal vector from the right to the left leg (and arm)
  roots;
- H, the standing height: the length of the chain from a foot up to the pelvis and on to the
  head (bone lengths summed, mean of the two feet, median over frames): the height of the
  body stood straight, whatever its posture in the clip. Every length below is in H.

The traits (``TRAIT_NAMES``, in this order in ``Traits.vector``; docs/evaluation.md,
"Real-style traits", defines each):

==================  ======  ==================================================================
torso_pitch         deg     mean angle of pelvis -> shoulder centre from up, + towards forward
head_forward        H       mean (head - shoulder centre) . forward
hand_height         H       mean (hand - pelvis) . up, both hands
arm_swing           H       std over frames of (hand - pelvis) . forward, mean of both hands
cadence             1/s     steps per second: twice the peak frequency of the spectrum of the feet's
                            fore-aft separation (strides of 0.25-2.5 Hz)
hip_bounce          H       std of the pelvis height after removing its linear trend
limb_speed          rad/s   mean angular speed of the limb bones (arm and leg segments)
travel_speed        H/s     mean horizontal pelvis displacement over one-second windows
==================  ======  ==================================================================
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, fields

import numpy as np

from motions_runtime.bodyparts import BodyParts, body_parts
from motions_runtime.errors import MotionsError
from motions_runtime.motion import Motion

__all__ = ["TRAIT_NAMES", "TRAIT_UNITS", "IN_PLACE_SPEED", "STEP_BAND", "Landmarks", "Traits", "landmarks",
           "traits", "standing_height"]

#: A clip whose pelvis travels slower than this (standing heights per second, start to end)
#: is in place: its forward is the body's facing, not its travel.
IN_PLACE_SPEED = 0.1
#: Hysteresis of the step count: the feet's fore-aft separation must pass +-STEP_BAND
#: standing heights to count as a new step (swaying feet in a gesture take none).
STEP_BAND = 0.03


@dataclass(frozen=True)
class Traits:
    """The real-style traits of one clip (module docstring; units in ``TRAIT_UNITS``)."""

    torso_pitch: float   # degrees, + = leaning forward
    head_forward: float  # standing heights, + = head ahead of the shoulders
    hand_height: float   # standing heights above the pelvis (negative: below it)
    arm_swing: float     # standing heights (std of the hands' fore-aft motion)
    cadence: float       # steps per second
    hip_bounce: float    # standing heights (std of the pelvis height)
    limb_speed: float    # radians per second
    travel_speed: float  # standing heights per second

    def vector(self) -> np.ndarray:
        """The traits as a (len(TRAIT_NAMES),) float64 array, in ``TRAIT_NAMES`` order."""
        return np.asarray(astuple(self), dtype=np.float64)

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "Traits":
        """Inverse of ``vector``; ``MotionsError`` for a vector of the wrong length."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if v.shape != (len(TRAIT_NAMES),):
            raise MotionsError(f"a traits vector has {len(TRAIT_NAMES)} values ({', '.join(TRAIT_NAMES)}), "
                               f"got {v.shape[0]}")
        return cls(*(float(x) for x in v))


TRAIT_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Traits))
TRAIT_UNITS: dict[str, str] = {"torso_pitch": "deg", "head_forward": "H", "hand_height": "H", "arm_swing": "H",
                               "cadence": "steps/s", "hip_bounce": "H", "limb_speed": "rad/s",
                               "travel_speed": "H/s"}


@dataclass(frozen=True)
class Landmarks:
    """The joints the traits are measured on (indices into the skeleton)."""

    pelvis: int
    head: int
    shoulders: tuple[int, ...]           # first joint of each arm chain (left first); () without arms
    hands: tuple[int, ...]
    feet: tuple[int, int]                # left, right
    leg_roots: tuple[int, int]           # first joint of each leg chain (left, right)
    foot_paths: tuple[tuple[int, ...], tuple[int, ...]]  # foot -> ... -> pelvis, per foot
    spine_path: tuple[int, ...]          # pelvis -> ... -> head
    limb_bones: tuple[tuple[int, int], ...]  # (parent, child) segments inside the arm and leg chains


def _first(parts: BodyParts, group: str, parents: np.ndarray) -> int | None:
    g = set(parts.groups[group])
    roots = [j for j in sorted(g) if int(parents[j]) not in g]
    return roots[0] if roots else None


def _path_up(parents: np.ndarray, j: int, stop: int) -> list[int]:
    """Joints from ``j`` up to ``stop`` (both included); [] when ``stop`` is no ancestor."""
    out = [j]
    while j != stop:
        j = int(parents[j])
        if j < 0:
            return []
        out.append(j)
    return out


def _ancestors(parents: np.ndarray, j: int) -> list[int]:
    out = []
    while (j := int(parents[j])) >= 0:
        out.append(j)
    return out


def landmarks(motion: Motion, positions: np.ndarray | None = None) -> Landmarks:
    """The pelvis, head, shoulders, hands, feet and limb bones of ``motion``'s skeleton
    (module docstring). ``positions``: (F, J, 3) world positions if already computed.

    Raises:
        MotionsError: naming the clip, when the skeleton has no two legs or no torso.
    """
    sk = motion.skeleton
    parents = np.asarray(sk.parents)
    try:
        parts = body_parts(sk)
    except MotionsError as e:
        raise MotionsError(f"{motion.name or 'clip'}: no body parts for the style traits: {e}") from None
    legs = [_first(parts, g, parents) for g in ("left_leg", "right_leg")]
    if None in legs or len(parts.feet) < 2:
        raise MotionsError(f"{motion.name or 'clip'}: the style traits need two legs; the skeleton "
                           f"({sk.num_joints} joints) has {sum(x is not None for x in legs)}")
    anc = [set(_ancestors(parents, j)) for j in legs]
    common = sorted(anc[0] & anc[1])
    pelvis = max(common) if common else int(parents[legs[0]])
    torso = [j for j in parts.groups["torso"] if j != pelvis and _path_up(parents, j, pelvis)]
    if not torso:
        raise MotionsError(f"{motion.name or 'clip'}: the style traits need a torso above the pelvis "
                           f"({sk.names[pelvis]!r})")
    pos = motion.positions() if positions is None else positions
    head = max(torso, key=lambda j: float(pos[:, j, 1].mean()))
    shoulders = tuple(j for g in ("left_arm", "right_arm") if (j := _first(parts, g, parents)) is not None)
    limbs = {j for g in ("left_arm", "right_arm", "left_leg", "right_leg") for j in parts.groups[g]}
    bones = tuple((int(parents[j]), j) for j in sorted(limbs) if int(parents[j]) in limbs)
    feet = (int(parts.feet[0]), int(parts.feet[1]))
    return Landmarks(pelvis=pelvis, head=head, shoulders=shoulders if len(shoulders) == 2 else (),
                     hands=tuple(int(h) for h in parts.hands), feet=feet, leg_roots=(legs[0], legs[1]),
                     foot_paths=tuple(tuple(_path_up(parents, f, pelvis)) for f in feet),  # type: ignore[arg-type]
                     spine_path=tuple(reversed(_path_up(parents, head, pelvis))), limb_bones=bones)


def _chain_length(pos: np.ndarray, path: tuple[int, ...]) -> np.ndarray:
    """(F,) summed segment lengths along ``path`` of positions (F, J, 3)."""
    if len(path) < 2:
        return np.zeros(pos.shape[0])
    p = pos[:, list(path)]
    return np.linalg.norm(np.diff(p, axis=1), axis=-1).sum(axis=1)


def standing_height(pos: np.ndarray, lm: Landmarks) -> float:
    """H: foot -> pelvis -> head chain length (mean of both feet, median over frames), in
    the units of ``pos`` (F, J, 3)."""
    legs = 0.5 * (_chain_length(pos, lm.foot_paths[0]) + _chain_length(pos, lm.foot_paths[1]))
    return float(np.median(legs + _chain_length(pos, lm.spine_path)))


def _horizontal(v: np.ndarray) -> np.ndarray:
    out = np.array(v, dtype=np.float64)
    out[..., 1] = 0.0
    return out


def _forward(pos: np.ndarray, lm: Landmarks, fps: float, height: float) -> np.ndarray:
    """(3,) unit horizontal forward of the clip (module docstring)."""
    pel = _horizontal(pos[:, lm.pelvis])
    travel = pel[-1] - pel[0]
    dur = (pos.shape[0] - 1) / fps
    if dur > 0 and np.linalg.norm(travel) / dur > IN_PLACE_SPEED * height:
        return travel / np.linalg.norm(travel)
    left = pos[:, lm.leg_roots[0]] - pos[:, lm.leg_roots[1]]
    if lm.shoulders:
        left = left + pos[:, lm.shoulders[0]] - pos[:, lm.shoulders[1]]
    left = _horizontal(left.mean(axis=0))
    f = np.cross(left, np.array([0.0, 1.0, 0.0]))
    n = float(np.linalg.norm(f))
    return f / n if n > 1e-9 * height else np.array([0.0, 0.0, 1.0])


#: Stride frequencies (Hz) the cadence's spectral peak is looked for in (a step is half a stride).
STRIDE_HZ = (0.25, 2.5)


def _cadence(sep: np.ndarray, fps: float) -> float:
    """Steps per second from the feet's fore-aft separation ``sep`` (F,): twice the stride
    frequency at the peak of its Hann-windowed, zero-padded spectrum in :data:`STRIDE_HZ`.

    Counting sign changes gave 0 or 2-3x the real rate on generated clips whose feet
    hesitate or jitter around the crossing; the spectrum's peak reads the clip's main
    rhythm, and on the real takes it agrees with the step count (docs/evaluation.md).
    0 when the feet do not alternate (their separation swings less than ``STEP_BAND``)."""
    x = sep - sep.mean()
    if len(x) < 4 or np.ptp(x) < STEP_BAND:
        return 0.0
    n = max(4096, 1 << int(np.ceil(np.log2(len(x) * 8))))
    power = np.abs(np.fft.rfft(x * np.hanning(len(x)), n=n)) ** 2
    freq = np.fft.rfftfreq(n, 1.0 / fps)
    band = (freq >= STRIDE_HZ[0]) & (freq <= STRIDE_HZ[1])
    if not band.any() or power[band].max() <= 0:
        return 0.0
    return float(2.0 * freq[band][np.argmax(power[band])])


def traits(motion: Motion, positions: np.ndarray | None = None) -> Traits:
    """The real-style traits of ``motion`` (module docstring; docs/evaluation.md).

    Args:
        motion: a clip of at least 2 frames on a biped skeleton, in any unit and rest pose.
        positions: (F, J, 3) world joint positions of ``motion`` if already computed.

    Returns:
        ``Traits``: angles in degrees, lengths in standing heights, rates per second.

    Raises:
        MotionsError: naming the clip, for a single frame or a skeleton without legs/torso.
    """
    if motion.num_frames < 2:
        raise MotionsError(f"{motion.name or 'clip'}: a clip of {motion.num_frames} frame has no style traits")
    pos = motion.positions() if positions is None else np.asarray(positions, dtype=np.float64)
    lm = landmarks(motion, pos)
    h = standing_height(pos, lm)
    if not h > 0:
        raise MotionsError(f"{motion.name or 'clip'}: zero standing height (every joint at one place)")
    fps = motion.fps
    up = np.array([0.0, 1.0, 0.0])
    fwd = _forward(pos, lm, fps, h)
    pel = pos[:, lm.pelvis]                                            # (F, 3)
    top = pos[:, list(lm.shoulders)].mean(axis=1) if lm.shoulders else pos[:, lm.head]
    trunk = top - pel
    pitch = np.degrees(np.arctan2(trunk @ fwd, trunk @ up))
    head_fwd = (pos[:, lm.head] - top) @ fwd / h
    if lm.hands:
        rel = pos[:, list(lm.hands)] - pel[:, None]                    # (F, K, 3)
        hand_h = float((rel @ up).mean()) / h
        swing = float((rel @ fwd).std(axis=0).mean()) / h
    else:
        hand_h = swing = 0.0
    sep = (pos[:, lm.feet[0]] - pos[:, lm.feet[1]]) @ fwd / h
    cadence = _cadence(sep, fps)
    t = np.arange(len(pel)) / fps
    y = pel[:, 1]
    trend = np.polyval(np.polyfit(t, y, 1), t)
    bounce = float((y - trend).std()) / h
    if lm.limb_bones:
        b = np.stack([pos[:, c] - pos[:, p] for p, c in lm.limb_bones], axis=1)   # (F, B, 3)
        length = np.linalg.norm(b, axis=-1)
        keep = np.median(length, axis=0) > 1e-6 * h
        u = b[:, keep] / np.maximum(length[:, keep, None], 1e-12)
        cos = np.clip(np.sum(u[1:] * u[:-1], axis=-1), -1.0, 1.0)
        limb = float(np.arccos(cos).mean()) * fps if keep.any() else 0.0
    else:
        limb = 0.0
    hor = _horizontal(pel)
    w = int(round(fps))
    if len(hor) > w >= 1:
        travel = float(np.linalg.norm(hor[w:] - hor[:-w], axis=-1).mean()) * fps / w / h
    else:
        travel = float(np.linalg.norm(hor[-1] - hor[0])) / max(t[-1], 1e-12) / h
    return Traits(torso_pitch=float(pitch.mean()), head_forward=float(head_fwd.mean()), hand_height=hand_h,
                  arm_swing=swing, cadence=float(cadence), hip_bounce=bounce, limb_speed=limb,
                  travel_speed=travel)
