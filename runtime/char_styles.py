"""Style targets in the character's own body parts.

The style operators of ``style_ops`` act on canonical human motion only. A quadruped, a
bird or a six-bone toy has no "spine2" or "l_knee", but it has the five body parts of
``motions_runtime.bodyparts`` (torso, arms, legs; a quadruped's forelegs are its arms, a
bird's wings are arms), a tempo, a root that travels and bobs. A :class:`StyleProfile`
says what each style does in those terms, with the parameters of the canonical operator
it mirrors (``style_ops.old`` hunches the spine by 28°, shrinks the leg swing by 45 % and
plays 1.5× slower; ``old``'s profile does the same to any skeleton, milder in tempo and
amplitude — 1.15× slower, legs at 0.9 — and stronger in posture, so that a style shows
mostly in how the character holds itself and a stylised clip still moves: on every sample
character every profile keeps the clip's angular speed and pose spread within 0.7–1.4× the
source's (``benchmarks/style_targets.py``; a model that learns a target at the edge of the
wanted 0.6–1.5 would fall out of it by its own small undershoot):

- ``tempo``: playback ×tempo slower (``Motion.time_scaled``);
- ``amplitude``: per part, the joints' rotation deviations from their clip mean are scaled
  (axis-angle about the mean), so a sad character moves less, a proud one swings its arms;
- ``torso_pitch`` / ``head_pitch`` (degrees): the joints on the path from the root to the
  head bend about the character's left axis (up × forward), positive = the head end goes
  forward/down (hunched); the last two joints of that path carry ``head_pitch``. On a
  quadruped (its arms stand on the ground) only the path beyond the forelegs' attachment
  bends, the neck: bending the back between the hips and the shoulders would push the
  forefeet into the ground. ``head_tilt`` (degrees) bends those joints sideways, a cocked
  head;
- ``arm_raise`` (degrees): each arm's first joint turns about the left axis, positive =
  the arm's end goes forward/up (zombie); ``arm_out``: outwards about the forward axis;
  an arm that stands on the ground (a quadruped's foreleg) takes ``STANDING_ARM_POSTURE``
  of both, so that it still carries the body;
- ``stride``: the root's horizontal travel is scaled; ``bounce`` / ``sway``: a vertical
  bob at twice the gait frequency, in step with the clip's own bob (:func:`_bob`) / a slow
  lateral sway of the root, in character lengths, with a torso roll (``roll``, degrees) in
  phase;
- ``hold``: stepped timing (every pose held ``hold`` frames), ``limp``: the right leg's
  swing shrinks by that fraction;
- ``ear_pitch`` / ``ear_droop`` (degrees): each ear (``CharacterFrame.ears``) turns about
  the left axis, positive = its tip goes back (pinned flat: zombie), negative = forward
  (pricked: proud), and about the forward axis, positive = its tip falls outwards (drooping:
  old, sad); a skeleton without ears (every biped here) is unchanged;
- ``tail_pitch`` (degrees): each tail chain (torso joints behind the hips, off the spine
  path) curls about the left axis, positive = the tail's end goes down (tucked: old, sad),
  negative = up (proud, bouncy); a skeleton without a tail is unchanged;
- ``standing``: fields that replace the profile's own on a character whose arms stand on
  the ground. A quadruped cannot raise its forelegs like a zombie's arms
  (``STANDING_ARM_POSTURE``), so its zombie lurches with a low, cocked head and stiff
  forelegs instead, a posture neither old (a low neck) nor sad (a hanging head) has; and
  a quadruped's old carries its neck lower and its tail more tucked than a biped's hunch
  (45° each): on four legs the neck and the tail are all the posture a style has, and at
  a biped's 32° / 35° two seeds of one prompt differed in posture almost as much as old
  and zombie did (docs/training.md, "Quadruped postures, stronger").

Signs are decided on the rest pose by forward kinematics, not by joint names, so the same
profile hunches a biped's vertical spine and lowers a quadruped's neck. The head is the
torso joint farthest up and forward, moved to its parent while it is off the midline (an
ear) or a leaf beside siblings (a jaw). A quadruped whose head hangs off the root (0 A.D.'s
tiger: an IK-style rig, its neck a separate chain under the chest) bends the neck chain
that ends nearest the head and carries the head, and a jaw at its place, rigidly with the
neck's end (``CharacterFrame.carried``: their local rotations and animated translations
change, no other channel), instead of nodding the head in place. Axes come from
``retarget.limb_facing`` (left, up, forward) or, where no limbs can be mapped, glTF's
convention (+X left, +Y up, +Z forward).

These are the *training targets* of the stylised branch (``motions_training.train_character``:
the network learns to generate them from noise) and, for a character with no trained bundle,
the style that the runtime's matching engine (``motions_runtime.matching``) applies to the
clip it generates from. numpy only.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from dataclasses import dataclass, field

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.bodyparts import BODY_PARTS, BodyParts, body_parts
from motions_runtime.contacts import ground_joints
from motions_runtime.errors import MotionsError
from motions_runtime.features import character_length, helper_joints
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["PROFILES", "CharacterFrame", "StyleProfile", "character_frame", "gait_period", "stylize_character"]


@dataclass(frozen=True)
class StyleProfile:
    """What one style does to any skeleton (module docstring). Neutral = all defaults."""

    tempo: float = 1.0
    amplitude: dict[str, float] = field(default_factory=dict)   # part name or "arms"/"legs"/"all" -> factor
    torso_pitch: float = 0.0
    head_pitch: float = 0.0
    arm_raise: float = 0.0
    arm_out: float = 0.0
    stride: float = 1.0
    bounce: float = 0.0
    sway: float = 0.0
    roll: float = 0.0
    hold: int = 1
    limp: float = 0.0
    head_tilt: float = 0.0
    tail_pitch: float = 0.0
    ear_pitch: float = 0.0
    ear_droop: float = 0.0
    standing: dict[str, object] = field(default_factory=dict)   # field -> value on a quadruped

    def part_amplitude(self, part: str) -> float:
        a = self.amplitude
        side = "arms" if part.endswith("arm") else "legs" if part.endswith("leg") else part
        return float(a.get(part, a.get(side, a.get("all", 1.0))))


#: One profile per style of ``style_ops.STYLES``, with the canonical operators' parameters.
PROFILES: dict[str, StyleProfile] = {
    "neutral": StyleProfile(),
    "old": StyleProfile(tempo=1.15, amplitude={"legs": 0.9, "arms": 0.8, "torso": 0.9}, torso_pitch=32,
                        head_pitch=-10, stride=0.65, tail_pitch=35, ear_droop=30,
                        standing=dict(torso_pitch=45, tail_pitch=45)),
    "proud": StyleProfile(amplitude={"arms": 1.45, "legs": 1.1}, torso_pitch=-14, head_pitch=-10, stride=1.1,
                          tail_pitch=-35, ear_pitch=-20),
    "sad": StyleProfile(tempo=1.12, amplitude={"all": 0.85}, torso_pitch=16, head_pitch=32, stride=0.7,
                        tail_pitch=40, ear_droop=40),
    "bouncy": StyleProfile(tempo=1 / 1.15, amplitude={"arms": 1.25}, bounce=0.03, tail_pitch=-20),
    "zombie": StyleProfile(tempo=1.15, amplitude={"arms": 0.7, "legs": 0.9}, torso_pitch=6, head_pitch=10,
                           arm_raise=75, stride=0.7, tail_pitch=-25, ear_pitch=40,
                           standing=dict(amplitude={"arms": 0.75, "legs": 0.9}, torso_pitch=12, head_pitch=25,
                                         head_tilt=45, roll=7)),
    "sneaky": StyleProfile(tempo=1.2, amplitude={"legs": 0.9, "arms": 0.85}, torso_pitch=20, head_pitch=-10,
                           arm_raise=20, stride=0.7, tail_pitch=25),
    "robotic": StyleProfile(amplitude={"torso": 0.6, "arms": 0.7}, hold=3),
    "drunk": StyleProfile(tempo=1.1, amplitude={"arms": 1.2}, sway=0.06, roll=6),
    "arms_behind_back": StyleProfile(amplitude={"arms": 0.5}, arm_raise=-35),
    "hands_on_hips": StyleProfile(amplitude={"arms": 0.5}, arm_out=35),
    "limping": StyleProfile(tempo=1.1, limp=0.6, roll=8),
    "energetic": StyleProfile(tempo=1 / 1.15, amplitude={"legs": 1.15, "arms": 1.25}, torso_pitch=5, stride=1.3,
                               tail_pitch=-20),
    "heavy": StyleProfile(tempo=1.2, amplitude={"legs": 0.9}, arm_out=18, roll=5, stride=0.8),
    "tiptoe": StyleProfile(tempo=1.1, amplitude={"legs": 0.85, "arms": 0.8}, bounce=0.01, stride=0.8),
}


#: Share of ``arm_raise`` / ``arm_out`` that an arm standing on the ground takes (a
#: quadruped's foreleg, ``contacts.ground_joints``): zombie's 75° lifted a horse's forefeet
#: 0.41 character lengths off the ground for the whole clip, a walk on the hind legs; at
#: this share its forelegs reach forward by 11° and stay on the ground.
STANDING_ARM_POSTURE = 0.15


@dataclass(frozen=True)
class CharacterFrame:
    """The character's rest-pose directions and the joint sets a profile acts on."""

    left: np.ndarray             # (3,) world
    up: np.ndarray
    forward: np.ndarray
    parts: BodyParts
    spine: tuple[int, ...]       # root -> head path (joint 0 excluded), torso joints only
    bend: tuple[int, ...]        # the part of ``spine`` that pitch bends (a quadruped's neck)
    arm_roots: tuple[int, ...]   # first joint of each arm chain
    standing_arms: tuple[int, ...]  # the arm roots whose arm stands on the ground (forelegs)
    leg_roots: tuple[int, ...]
    length: float                # character length (file units)
    tail: tuple[int, ...] = ()   # torso joints behind the hips, off the spine path
    # a head that hangs off the root (0 A.D.'s IK-style cats): the neck chain's last joint,
    # and the joints (the head, a jaw at its place) carried rigidly with it (``_carry``)
    neck_end: int | None = None
    carried: tuple[int, ...] = ()
    ears: tuple[int, ...] = ()   # the head's children that are ears (``_ears``)


def _children(parents: np.ndarray) -> list[list[int]]:
    ch: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            ch[p].append(j)
    return ch


def character_frame(skeleton: Skeleton) -> CharacterFrame:
    """Directions and joint sets of ``skeleton`` (see :class:`CharacterFrame`)."""
    from motions_runtime.retarget import limb_facing

    try:
        facing = limb_facing(skeleton)
        left, up, fwd = (np.asarray(facing[i], np.float64) for i in range(3))
    except MotionsError as e:
        log.info("%s: no limb facing (%s); using +X left, +Y up, +Z forward", skeleton.names[0], e)
        left, up, fwd = np.eye(3)
    parts = body_parts(skeleton)
    pos, _ = skeleton.rest_global()
    parents = np.asarray(skeleton.parents)
    left, up, fwd = (v / np.linalg.norm(v) for v in (left, up, fwd))
    length = character_length(skeleton)
    torso = list(parts.groups["torso"])
    roots = {}
    for name in BODY_PARTS:
        g = set(parts.groups[name])
        roots[name] = tuple(j for j in sorted(g) if parents[j] not in g)
    arm_roots = roots["left_arm"][:1] + roots["right_arm"][:1]
    leg_roots = roots["left_leg"][:1] + roots["right_leg"][:1]
    ground = set(ground_joints(skeleton))
    standing = tuple(j for name in ("left_arm", "right_arm") for j in roots[name][:1]
                     if ground & set(parts.groups[name]))
    spine: tuple[int, ...] = ()
    bend: tuple[int, ...] = ()
    if torso:
        head = _head_joint(skeleton, torso, pos, left, up, fwd, length)
        path = []
        j = head
        while j > 0:
            path.append(j)
            j = int(parents[j])
        spine = bend = tuple(reversed(path))
        attach = {int(parents[j]) for j in standing}
        if standing and len(attach) == 1 and attach <= set(spine[:-1]):
            bend = spine[spine.index(attach.pop()) + 1:]    # the neck, beyond the forelegs
        elif standing and len(attach) == 1:
            neck = _neck_beside(skeleton, attach.pop(), head, set(torso) - set(spine), pos, length)
            if neck:                                        # the head hangs off the root
                carried = tuple(j for j in torso if parents[j] == parents[head]
                                and np.linalg.norm(pos[j] - pos[head]) < 1e-3 * length)
                return CharacterFrame(left, up, fwd, parts, spine, neck + (head,), arm_roots, standing, leg_roots,
                                      length, _tail(skeleton, set(torso) - set(spine) - set(neck), pos, fwd,
                                                    leg_roots, length), neck[-1], carried,
                                      _ears(skeleton, head, set(torso), pos, left, up, length))
    return CharacterFrame(left, up, fwd, parts, spine, bend, arm_roots, standing, leg_roots, length,
                          _tail(skeleton, set(torso) - set(spine), pos, fwd, leg_roots, length),
                          ears=_ears(skeleton, spine[-1], set(torso), pos, left, up, length) if spine else ())


_EAR_NAME = re.compile(r"(?<![a-z])ear(?![a-z])")


def _ears(skeleton: Skeleton, head: int, torso: set[int], pos: np.ndarray, left: np.ndarray, up: np.ndarray,
          length: float) -> tuple[int, ...]:
    """The head's torso children that are ears: by name (an ``ear`` token: ``r_ear``,
    ``Ear_L``, ``Fox_ear_L``; not ``forearm``), or else a mirrored pair off the midline and
    above the head by more than 2 % of the character's length each. A human's helmet, a
    camel's jaw halves or a face rig's eyebrows are none."""
    kids = [j for j in range(len(skeleton.names)) if skeleton.parents[j] == head and j in torso]
    named = tuple(j for j in kids if _EAR_NAME.search(skeleton.names[j].lower()))
    if named:
        return named
    side = {j: float((pos[j] - pos[0]) @ left) for j in kids}
    above = [j for j in kids if float((pos[j] - pos[head]) @ up) > 0.02 * length and abs(side[j]) > 0.02 * length]
    pair = [(a, b) for a in above for b in above if side[a] > 0 > side[b]
            and abs(side[a] + side[b]) < 0.02 * length and abs(float((pos[a] - pos[b]) @ up)) < 0.02 * length]
    return tuple(sorted(pair[0])) if len(pair) == 1 else ()


def _neck_beside(skeleton: Skeleton, attach: int, head: int, candidates: set[int], pos: np.ndarray,
                 length: float) -> tuple[int, ...]:
    """A neck that does not lead to the head: the chain below the forelegs' attachment
    (``candidates``: torso joints off the root-head path) whose end lies nearest the head,
    within a quarter of the character's length, as the path from ``attach`` (exclusive) to
    that end; () when there is none (the head then nods alone). 0 A.D.'s tiger has its head
    under the root and its neck (``neck_1``, ``neck_2``) under the chest."""
    parents = np.asarray(skeleton.parents)

    def path(j: int) -> list[int] | None:
        out = []
        while j >= 0 and j != attach:
            if j not in candidates:
                return None
            out.append(j)
            j = int(parents[j])
        return out[::-1] if j == attach else None

    chains = [(float(np.linalg.norm(pos[j] - pos[head])), c) for j in candidates if (c := path(j))]
    if not chains:
        return ()
    d, chain = min(chains, key=lambda x: (x[0], len(x[1])))
    return tuple(chain) if d < 0.25 * length else ()


def _tail(skeleton: Skeleton, candidates: set[int], pos: np.ndarray, fwd: np.ndarray,
          leg_roots: tuple[int, ...], length: float) -> tuple[int, ...]:
    """The torso joints (``candidates``: off the spine path) that lie behind every leg's
    root by more than 5 % of the character's length. A helper bone left at the world origin
    (``features.helper_joints``) is not one."""
    if not leg_roots:
        return ()
    hips = min(float(pos[j] @ fwd) for j in leg_roots)
    helpers = helper_joints(skeleton)
    return tuple(j for j in sorted(candidates - helpers) if float(pos[j] @ fwd) < hips - 0.05 * length)


def _head_joint(skeleton: Skeleton, torso: list[int], pos: np.ndarray, left: np.ndarray, up: np.ndarray,
                fwd: np.ndarray, length: float) -> int:
    """The torso joint farthest up and forward, moved to its parent while it is off the
    midline (an ear) or a leaf that has siblings (a jaw, an ear tip)."""
    parents = np.asarray(skeleton.parents)
    ch = _children(parents)
    head = max(torso, key=lambda j: float((pos[j] - pos[0]) @ (fwd + up)))
    same = [j for j in torso if np.linalg.norm(pos[j] - pos[head]) < 1e-3 * length]
    head = min(same, key=lambda j: (len(ch[j]), j))   # of joints at one place, the leaf
    while head > 0:
        off_midline = abs(float((pos[head] - pos[0]) @ left)) > 0.02 * length
        appendage = not ch[head] and len(ch[int(parents[head])]) > 1
        if not (off_midline or appendage) or int(parents[head]) <= 0:
            break
        head = int(parents[head])
    return head


def gait_period(motion: Motion) -> float:
    """The clip's main cycle in frames: the first autocorrelation peak of its joint-rotation
    signal (lags 8 .. F/1.2), or the clip length when none stands out."""
    q = rot.q_continuous(motion.local_rot, axis=0)
    x = q.reshape(q.shape[0], -1)
    x = x - x.mean(0)
    f = x.shape[0]
    lags = np.arange(8, max(9, int(f / 1.2)))
    if f < 20 or not np.any(x):
        return float(f)
    ac = np.array([np.sum(x[:-k] * x[k:]) / (f - k) for k in lags]) / max(np.mean(np.sum(x * x, 1)), 1e-12)
    peaks = [i for i in range(1, len(ac) - 1) if ac[i] >= ac[i - 1] and ac[i] >= ac[i + 1] and ac[i] > 0.3]
    return float(lags[peaks[0]]) if peaks else float(f)


#: A root whose height swings less than this (character lengths, peak to peak) at the step
#: rate has no bob of its own to fall in step with (the Wuson's and the horse's walks).
OWN_BOB_MIN = 0.005


def _bob(motion: Motion, ph: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The added bob (F,) in [0, 1], two per cycle of phase ``ph``, in step with the clip's
    own: its peaks where the root's world height, at the step rate (the cycle's second
    harmonic), peaks; a root that does not bob gets ``0.5 - 0.5 cos 2ph``. Out of step, a
    bounce would cancel the walk's own bob instead of adding to it."""
    h = motion.positions()[:, 0] @ up / character_length(motion.skeleton)
    c = np.sum((h - h.mean()) * np.exp(-2j * ph))
    amp = 4.0 * abs(c) / max(len(h), 1)                                 # peak to peak of that harmonic
    shift = -float(np.angle(c)) if amp >= OWN_BOB_MIN else np.pi     # h ~ cos(2ph - shift)
    return 0.5 + 0.5 * np.cos(2 * ph - shift)


def _scale_about_mean(q: np.ndarray, factor: float) -> np.ndarray:
    """(F, 4) rotations with their axis-angle deviation from the chordal mean scaled."""
    sign = np.where(np.sum(q * q[:1], -1, keepdims=True) < 0, -1.0, 1.0)
    m = (q * sign).mean(0)
    m = m / max(float(np.linalg.norm(m)), 1e-12)
    dev = rot.q_mul(rot.q_conj(m)[None], q)
    return rot.q_mul(m[None], rot.a_to_q(rot.q_to_a(dev) * factor))


def _end_of(j: int, ch: list[list[int]], pos: np.ndarray, allowed: set[int] | None) -> int:
    """The descendant of j (within ``allowed``) farthest from it in the rest pose."""
    best, stack = j, [j]
    while stack:
        k = stack.pop()
        if np.linalg.norm(pos[k] - pos[j]) > np.linalg.norm(pos[best] - pos[j]):
            best = k
        stack.extend(c for c in ch[k] if allowed is None or c in allowed)
    return best


def _offset(skeleton: Skeleton, q: np.ndarray, joint: int, axis_world: np.ndarray, angle: float,
            want: np.ndarray, allowed: set[int] | None = None, leaf: bool = False) -> np.ndarray:
    """Turn ``joint`` by ``angle`` (rad) about a world axis (expressed in the joint's rest
    frame), the sign chosen so that the end of its subtree moves along ``want``. A joint
    with nothing below it is left alone, or with ``leaf`` reaches on along the bone from its
    parent (a one-bone ear: its mesh continues that way)."""
    if abs(angle) < 1e-9:
        return q
    pos = skeleton.rest_global()[0]
    end = _end_of(joint, _children(np.asarray(skeleton.parents)), pos, allowed)
    if end == joint and not leaf:                         # nothing below it to move
        return q
    reach = pos[end] - pos[joint] if end != joint else pos[joint] - pos[skeleton.parents[joint]]
    move = np.cross(axis_world, reach)                    # where +angle moves the end (small angles)
    return _turn(skeleton, q, joint, axis_world, -angle if float(move @ want) < 0 else angle)


def _carry(motion: Motion, q_before: np.ndarray, q_after: np.ndarray, fr: CharacterFrame
           ) -> tuple[np.ndarray, np.ndarray | None]:
    """Move ``fr.carried`` (a head under the root) rigidly with the end of the neck, from
    its pose in ``q_before`` to its pose in ``q_after`` (F, J, 4): each carried joint's
    world transform after the posture turns, G, is composed with the neck end's change,
    ``G' = G1[n] G0[n]⁻¹ G`` (its parent, not on the neck, does not move), and written back as its local rotation and,
    for an animated translation (``motion.translated``), its local translation. A carried
    joint whose translation is not animated only turns. Returns (local rotations, the
    motion's ``joint_pos`` with the carried joints' translations replaced)."""
    from motions_runtime.kinematics import fk_matrices

    sk = motion.skeleton
    lp = motion.local_translations()
    g0 = fk_matrices(sk, q_before, motion.root_pos, world=False, local_pos=lp)       # (F, J, 4, 4)
    g1 = fk_matrices(sk, q_after, motion.root_pos, world=False, local_pos=lp)
    n = fr.neck_end
    d = g1[:, n] @ np.linalg.inv(g0[:, n])                                         # (F, 4, 4)
    q = np.array(q_after)
    jp = None if motion.joint_pos is None else np.array(motion.joint_pos)
    tr = {j: k for k, j in enumerate(motion.translated)}
    for j in fr.carried:
        local = np.linalg.inv(g0[:, sk.parents[j]]) @ d @ g1[:, j]                   # (F, 4, 4)
        r = local[:, :3, :3] / sk.rest_scale[j][None, None, :]
        q[:, j] = rot.q_normalize(rot.r_to_q(r))
        if j in tr:
            jp[:, tr[j]] = local[:, :3, 3]
    return q, jp


def _turn(skeleton: Skeleton, q: np.ndarray, joint: int, axis_world: np.ndarray, angle: float) -> np.ndarray:
    """Turn ``joint`` by ``angle`` (rad, right-handed) about a world axis expressed in the
    joint's rest frame."""
    if abs(angle) < 1e-9:
        return q
    grot = skeleton.rest_global()[1]
    off = rot.axis_angle_q(rot.q_rotate(rot.q_conj(grot[joint]), axis_world), angle)
    out = np.array(q)
    out[:, joint] = rot.q_mul(q[:, joint], off[None])
    return out


def stylize_character(motion: Motion, style: str, intensity: float = 1.0, frame: CharacterFrame | None = None,
                      profile: StyleProfile | None = None) -> Motion:
    """``motion`` in ``style`` (a key of :data:`PROFILES`) at ``intensity`` in [0, 1]:
    a new Motion on the same skeleton (possibly of another length: ``tempo``).
    ``profile`` replaces ``PROFILES[style]`` (a study of stronger or weaker profiles,
    ``benchmarks/target_separation.py``; a style fitted to real mocap,
    ``real_styles.real_profiles``), and then ``style`` is only its name."""
    if profile is None and style not in PROFILES:
        raise MotionsError(f"no character style profile {style!r}; profiles are {sorted(PROFILES)}")
    if not 0.0 <= intensity <= 1.0:
        raise MotionsError(f"intensity must be in [0, 1], got {intensity}")
    p = PROFILES[style] if profile is None else profile
    if style == "neutral" or intensity == 0.0:
        return motion
    fr = frame or character_frame(motion.skeleton)
    if fr.standing_arms and p.standing:
        p = dataclasses.replace(p, **p.standing)
    sk = motion.skeleton
    i = float(intensity)
    lerp = lambda v, one=1.0: one + (v - one) * i  # noqa: E731
    q = np.array(motion.local_rot)
    # amplitude per part (joint 0 keeps its heading)
    for name in BODY_PARTS:
        a = lerp(p.part_amplitude(name))
        if name.startswith("right_leg") and p.limp:
            a *= 1.0 - p.limp * i
        if abs(a - 1.0) > 1e-6:
            for j in fr.parts.groups[name]:
                if j > 0:
                    q[:, j] = _scale_about_mean(q[:, j], a)
    # posture: spine pitch, head pitch and tilt, arms
    jp = motion.joint_pos
    pos = sk.rest_global()[0]
    q_unbent = q.copy() if fr.carried else None       # the pose a carried head moves from
    if fr.bend:
        body, head = (fr.bend[:-2], fr.bend[-2:]) if len(fr.bend) > 2 else (fr.bend, ())
        pitch = np.cross(fr.up, fr.forward)           # +angle turns up towards forward
        for j in body:
            q = _turn(sk, q, j, pitch, np.deg2rad(p.torso_pitch * i) / max(len(body), 1))
        tip = head or body[-1:]                        # a short path: its last joint nods
        for j in tip:
            q = _turn(sk, q, j, pitch, np.deg2rad(p.head_pitch * i) / len(tip))
        if p.head_tilt:
            # a sideways bend of the neck: each joint turns about the axis across its way
            # to the head and the left axis (forward on an upright neck, up on a level one)
            for j in fr.bend:
                to_head = pos[fr.spine[-1]] - pos[j] if j != fr.spine[-1] else pos[j] - pos[sk.parents[j]]
                axis = np.cross(to_head, fr.left)
                if np.linalg.norm(axis) > 1e-9:
                    q = _turn(sk, q, j, axis / np.linalg.norm(axis), np.deg2rad(p.head_tilt * i) / len(fr.bend))
        if fr.carried:
            q, jp = _carry(motion, q_unbent, q, fr)
    bones = set(range(sk.num_joints)) - helper_joints(sk) if fr.ears else None
    for j in fr.ears:                                  # after the head's bend: an ear rides on it
        out_dir = fr.left * np.sign(float((pos[j] - pos[0]) @ fr.left) or 1.0)
        q = _offset(sk, q, j, fr.left, np.deg2rad(p.ear_pitch * i), -fr.forward, bones, leaf=True)
        # falling outwards: sideways for an upright ear, down for one that points out
        q = _offset(sk, q, j, fr.forward, np.deg2rad(p.ear_droop * i), out_dir - fr.up, bones, leaf=True)
    if p.tail_pitch and fr.tail:
        tail = set(fr.tail)
        for j in fr.tail:
            q = _offset(sk, q, j, fr.left, np.deg2rad(p.tail_pitch * i) / len(fr.tail), -fr.up, tail)
    for j in fr.arm_roots:
        arm = set(fr.parts.groups["left_arm"]) | set(fr.parts.groups["right_arm"])
        k = STANDING_ARM_POSTURE if j in fr.standing_arms else 1.0  # a foreleg carries the body
        q = _offset(sk, q, j, fr.left, np.deg2rad(p.arm_raise * i * k), fr.forward + fr.up, arm)
        out_dir = fr.left * np.sign(float((pos[j] - pos[0]) @ fr.left) or 1.0)
        q = _offset(sk, q, j, fr.forward, np.deg2rad(p.arm_out * i * k), out_dir, arm)
    # root: stride, bounce, sway (+ roll of joint 0 about forward)
    r = np.array(motion.root_pos)
    f = r.shape[0]
    period = gait_period(motion)
    ph = 2 * np.pi * np.arange(f) / max(period, 1.0)
    if p.stride != 1.0:
        hor = r - r[:1]
        hor -= np.outer(hor @ fr.up, fr.up)
        r = r + hor * (lerp(p.stride) - 1.0)
    unit = fr.length
    # the root's local translation lives in the parent (base) frame: use world directions
    # through the base's rotation when there is one
    base = np.eye(3) if sk.base is None else np.linalg.inv(np.asarray(sk.base, np.float64)[:3, :3])
    if p.bounce:
        r = r + np.outer(p.bounce * i * unit * _bob(motion, ph, fr.up), base @ fr.up)
    if p.sway:
        t = np.arange(f) / motion.fps
        lat = p.sway * i * unit * (np.sin(2 * np.pi * 0.35 * t) + 0.4 * np.sin(2 * np.pi * 0.21 * t + 1.3))
        r = r + np.outer(lat, base @ fr.left)
    if p.roll:
        axis0 = rot.q_rotate(rot.q_conj(sk.rest_global()[1][0]), fr.forward)
        roll = rot.axis_angle_q(np.broadcast_to(axis0, (f, 3)), np.deg2rad(p.roll * i) * np.sin(ph))
        q[:, 0] = rot.q_mul(q[:, 0], roll)
    m = motion.replace(local_rot=q, root_pos=r, joint_pos=jp, name=f"{motion.name}+{style}@{i:g}")
    if p.hold > 1:
        h = 1 + int(round((p.hold - 1) * i))
        idx = (np.arange(m.num_frames) // h) * h
        jp = m.joint_pos[idx] if m.translated else None
        m = m.replace(local_rot=m.local_rot[idx], root_pos=m.root_pos[idx], joint_pos=jp)
    if abs(lerp(p.tempo) - 1.0) > 1e-6:
        m = m.time_scaled(lerp(p.tempo))
    return m
