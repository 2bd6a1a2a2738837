"""Planted feet: lock the feet in contact with IK over the whole leg, numpy only.

``plant_feet(motion)``:

1. contacts by height (``contacts.foot_contacts``) on the ground joints
   (``contacts.ground_joints``: feet, and a quadruped's forefeet);
2. travel (``contacts.contact_travel``): the root motion the contact feet imply. The
   clip is cleaned in that travelling frame: for a clip animated in place (all bundled
   walks are) the planted feet slide back at the walking speed, and they are locked after
   the travel has been added, not to the spot;
3. contacts again in the travelling frame, by the one rule (``contacts.foot_contacts``:
   in the bottom quarter of the foot's lift, so a low swing is not a contact), cleaned of
   flicker by ``clean_contacts``: every run is a step. There is no speed test: a foot that
   is on the ground and moves is what skating is, and the evaluation's figure counts it
   (an explicit ``speed_tol`` still leaves fast contacts free);
4. per step, the foot's horizontal position is locked at the mean x, z of its frames
   for the whole run (a foot near the ground never slides; its height stays the clip's),
   but a foot is moved at most ``MAX_SHIFT`` of its leg's length off its own path (a foot
   that shuffles along the ground through a long contact has its sliding reduced, not its
   leg yanked);
   within ``blend_frames`` before and after a run, while the foot is in the air, the
   target eases (smoothstep) between the clip's own foot path and the lock, so lifting and
   landing do not pop;
5. damped least-squares IK over the whole limb (``kinematics.chain_ik``, every leg in one
   batch by ``kinematics.chains_ik``: every joint of the
   foot's body part from the top of the limb down, ``_chains``) moves the foot onto its
   target; the foot keeps its world orientation (a flat hoof stays flat), every other joint
   and the root are untouched, so the style of the clip is kept. (The two-bone solution of
   before moved only the top joint and the knee of the Wuson's four- and five-joint legs,
   which stand at 0.98-1.0 of that reach, and turned the knee about twice as far.)
   Steps 3-5 run twice (``passes``): contacts the first round's IK created are locked too.
6. root motion (``RootMotion``): ``bake`` keeps the travel found in 2 (feet planted in the
   world), ``keep`` gives the root back its own path (for an in-place clip the feet then
   slide back uniformly at the travel speed, as an engine that moves the character
   expects), ``in-place`` removes all horizontal root motion.

Skeletons without ground joints (a bird, a fish), or whose leg chain is shorter than
three joints, are returned unchanged (``PlantResult.planted`` is False).
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.contacts import (HEIGHT_TOL, clean_contacts, contact_travel, foot_contacts, ground_joints,
                                      skeleton_cached)
from motions_runtime.errors import MotionsError
from motions_runtime.kinematics import chains_ik, fk_state
from motions_runtime.looping import loop_poses, smoothest_start
from motions_runtime.motion import Motion

log = logging.getLogger(__name__)

#: The most the clean-up moves a foot off its sampled path, as a fraction of the leg's
#: length (its chain's bones in the rest pose). docs/game-ready.md has the trade-off.
MAX_SHIFT = 0.3

__all__ = ["RootMotion", "PlantResult", "plant_feet", "with_root_motion", "add_travel",
           "source_ground", "finish_clip"]


class RootMotion(enum.Enum):
    """What the root's horizontal motion of a written clip is."""

    KEEP = "keep"  # as sampled
    IN_PLACE = "in-place"  # none: the character stays on the spot
    BAKE = "bake"  # the travel the feet in contact imply (contacts.contact_travel)


@dataclass(frozen=True, eq=False)
class PlantResult:
    """What ``plant_feet`` did.

    Attributes:
        motion: the cleaned clip.
        feet: the ground joints (K,).
        contacts: (F, K) contact flags that were locked.
        travel: (F, 2) world x, z root displacement per frame found from the contacts.
        planted: False when the skeleton has no feet to plant (``motion`` is the input).
    """

    motion: Motion
    feet: tuple[int, ...]
    contacts: np.ndarray
    travel: np.ndarray
    planted: bool


def add_travel(motion: Motion, travel: np.ndarray) -> Motion:
    """The clip with ``cumsum(travel)`` (F, 2) world x, z added to its root path (mapped
    through ``skeleton.base`` into ``root_pos``)."""
    d = np.zeros((motion.num_frames, 3))
    d[:, [0, 2]] = np.cumsum(travel, axis=0)
    lin = motion.skeleton.base[:3, :3]
    return motion.replace(root_pos=motion.root_pos + np.linalg.solve(lin, d.T).T)


def with_root_motion(motion: Motion, mode: RootMotion | str, travel: np.ndarray | None = None) -> Motion:
    """Apply a root-motion mode: ``keep`` returns ``motion``; ``in-place`` fixes the world
    x, z of the root at frame 0's; ``bake`` adds ``travel`` (default: found from the feet,
    ``contacts.contact_travel``) to the root path."""
    mode = RootMotion(mode)
    if mode is RootMotion.KEEP:
        return motion
    pos = motion.positions()
    if mode is RootMotion.IN_PLACE:
        travel = np.zeros((motion.num_frames, 2))
        travel[1:] = -np.diff(pos[:, 0][:, [0, 2]], axis=0)
        return add_travel(motion, travel)
    if travel is None:
        feet = ground_joints(motion.skeleton)
        if not feet:
            return motion
        c = foot_contacts(motion, feet, HEIGHT_TOL, positions=pos)
        travel = contact_travel(motion, feet, c, positions=pos)
    return add_travel(motion, travel)


def _chains(motion: Motion, feet: tuple[int, ...]) -> tuple[tuple[int, ...], ...]:
    """Per foot, its limb from the top (the first joint of the foot's body part below the
    torso) down to the foot: joint indices, each the parent of the next (found once per
    skeleton)."""
    return _skeleton_chains(motion.skeleton, tuple(int(c) for c in feet))


@skeleton_cached
def _skeleton_chains(sk, feet: tuple[int, ...]) -> tuple[tuple[int, ...], ...]:
    from motions_runtime.bodyparts import body_parts

    labels = body_parts(sk).labels()
    out = []
    for c in feet:
        path = [c]
        while sk.parents[path[-1]] >= 0 and labels[sk.parents[path[-1]]] == labels[c]:
            path.append(int(sk.parents[path[-1]]))
        if len(path) < 3:
            log.info("foot %r: limb chain shorter than three joints; not planted", sk.names[c])
            continue
        out.append(tuple(reversed(path)))
    return tuple(out)


@skeleton_cached
def _leg_lengths(sk, chains: tuple[tuple[int, ...], ...]) -> tuple[float, ...]:
    """Each chain's length in the rest pose (the sum of its bones), file units."""
    rest, _ = sk.rest_global()
    return tuple(float(np.linalg.norm(np.diff(rest[list(ch)], axis=0), axis=-1).sum()) for ch in chains)


def _runs(col: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in a (F,) bool column: (start, stop)."""
    d = np.diff(np.concatenate([[False], np.asarray(col, bool), [False]]).astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _targets(pos: np.ndarray, steps: np.ndarray, blend: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One foot's lock (module docstring, step 4).

    Args:
        pos: (F, 3) the foot's path; steps: (F,) the cleaned contacts; blend: frames of
            easing before and after a step.

    Returns:
        targets (F, 3) (x, z locked, y the clip's own), weights (F,) in [0, 1], and the
        locked frames (F,) bool. A frame near two steps takes the nearer one (the earlier
        on a tie).
    """
    f = len(pos)
    target = pos.copy()
    weight = np.zeros(f)
    dist = np.full(f, np.inf)
    locked = np.zeros(f, bool)
    for s, e in _runs(steps):
        lock = pos[s:e, [0, 2]].mean(axis=0)
        locked[s:e] = True
        i = np.arange(max(0, s - blend), min(f, e + blend))
        d = np.where(i < s, s - i, np.where(i >= e, i - e + 1, 0))  # frames off the step
        nearer = d < dist[i]
        i, d = i[nearer], d[nearer]
        dist[i] = d
        x = 1.0 - d / (blend + 1)
        weight[i] = x * x * (3 - 2 * x)  # smoothstep
        target[i[:, None], [0, 2]] = lock
    return target, weight, locked


def plant_feet(motion: Motion, *, root_motion: RootMotion | str = RootMotion.KEEP, height_tol: float = HEIGHT_TOL,
               speed_tol: float | None = None, ground: dict[int, float] | None = None, blend_frames: int = 4,
               min_frames: int = 2, max_shift: float = MAX_SHIFT, passes: int = 2) -> PlantResult:
    """Lock the feet in contact (module docstring).

    Args:
        motion: the clip.
        root_motion: ``keep``, ``in-place`` or ``bake`` (``RootMotion``).
        height_tol, speed_tol: contact rule (``contacts.foot_contacts``), character
            lengths and lengths per second; ``speed_tol`` None (default): no speed test,
            every contact is locked.
        ground: ground height per ground joint, ``{joint index: world Y}`` (e.g. the
            source clip's lowest foot heights, ``source_ground``); a foot that goes lower
            in the clip, and joints it lacks, use their lowest height in the clip. The
            default (None), every foot's own lowest height, is the evaluation's rule: with
            the source's floor a clip that crouches (the Wuson's "old" lowers its forefeet
            below the source's) had feet "in contact" through their swing.
        blend_frames: frames over which a foot eases into and out of its lock.
        min_frames: shortest contact that is locked. 2, the shortest the skating figure
            counts (one frame pair): the tiger's sampled clips dip a sliding foot to the
            floor for two frames at up to 4.7 lengths/s, which a 3-frame minimum left free.
        max_shift: the most a foot is moved from its own path, as a fraction of its leg's
            length: a foot that shuffles along the ground through a long contact is held
            back by at most this (its sliding is reduced, not removed) instead of yanking
            the leg.
        passes: rounds of steps 3-5. A round moves feet, and the contact rule can then
            find a frame pair it did not see before (a foot that the IK brought into the
            bottom quarter of its lift, next to a locked run); the second round locks it.
            On the spearman's sampled loops one round left up to 0.19 lengths/s of skating
            where two leave at most 0.043 (docs/game-ready.md, "the cheaper layout, two planting rounds, 6000 steps").

    Returns:
        a ``PlantResult``.
    """
    mode = RootMotion(root_motion)
    sk = motion.skeleton
    feet = ground_joints(sk)
    chains = _chains(motion, feet) if feet else []
    f = motion.num_frames
    if not chains or f < 2:
        return PlantResult(with_root_motion(motion, mode), tuple(feet), np.zeros((f, len(feet)), bool),
                           np.zeros((f, 2)), False)
    if not np.allclose(sk.rest_scale[[i for ch in chains for i in ch]], 1.0, atol=1e-4):
        raise MotionsError("plant_feet needs unscaled leg joints (glTF node scale 1)")
    feet = tuple(ch[-1] for ch in chains)
    legs = _leg_lengths(sk, chains)
    lp0 = motion.local_translations() if motion.translated else None
    pos0, *turns = fk_state(sk, motion.local_rot, motion.root_pos, local_pos=lp0)
    if ground is not None:
        low = pos0[:, list(feet), 1].min(axis=0)
        ground = np.minimum([ground.get(c, low[k]) for k, c in enumerate(feet)], low)
    c0 = foot_contacts(motion, feet, height_tol, ground=ground, positions=pos0)
    travel = contact_travel(motion, feet, c0, positions=pos0, ground=ground)
    planted = add_travel(motion, travel)
    contact = np.zeros((f, len(feet)), bool)
    for i in range(passes):
        moving = planted
        lp = moving.local_translations() if moving.translated else None
        # the IK starts from this state too; the first round's clip is the input moved by
        # the travel, whose joints turn as the input's do
        state = fk_state(sk, moving.local_rot, moving.root_pos, local_pos=lp, rotations=turns if i == 0 else None)
        pos = state[0]
        steps = clean_contacts(foot_contacts(moving, feet, height_tol, speed_tol, ground=ground, positions=pos),
                               min_frames=min_frames)  # (F, K)
        targets = np.zeros((len(chains), f, 3))
        active = np.zeros((len(chains), f), bool)
        for k, chain in enumerate(chains):
            c = chain[-1]
            target, w, now = _targets(pos[:, c], steps[:, k], blend_frames)
            contact[:, k] |= now
            on = w > 0
            shift = w[on, None] * (target[on] - pos[on, c])  # (n, 3)
            n = np.linalg.norm(shift, axis=1, keepdims=True)
            targets[k, on] = pos[on, c] + shift * np.minimum(1.0, max_shift * legs[k] / np.maximum(n, 1e-12))
            active[k] = on
        # every leg at once, each on its own frames (legs share no joints)
        local = chains_ik(sk, moving.local_rot, moving.root_pos, chains, targets, active, local_pos=lp, state=state)
        planted = moving.replace(local_rot=local)
    if mode is RootMotion.KEEP:
        planted = add_travel(planted, -travel)
    elif mode is RootMotion.IN_PLACE:
        planted = with_root_motion(planted, RootMotion.IN_PLACE)
    return PlantResult(planted, feet, contact, travel, True)


def source_ground(source: Motion) -> dict[int, float]:
    """``{ground joint: its lowest world height in the source clip}``, for ``plant_feet``."""
    feet = ground_joints(source.skeleton)
    if not feet:
        return {}
    low = source.positions()[:, list(feet), 1].min(axis=0)
    return {int(j): float(h) for j, h in zip(feet, low)}


def _tile_loop(motion: Motion, copies: int) -> Motion:
    """A closed loop (last frame = first, moved on by one loop's root travel) played
    ``copies`` times in a row, closed again: (copies * (F - 1) + 1) frames."""
    n = motion.num_frames - 1
    d = motion.root_pos[n] - motion.root_pos[0]
    q = np.concatenate([motion.local_rot[:n]] * copies + [motion.local_rot[:1]])
    p = np.concatenate([motion.root_pos[:n] + k * d for k in range(copies)] + [motion.root_pos[:1] + copies * d])
    jp = None if motion.joint_pos is None else np.concatenate([motion.joint_pos[:n]] * copies + [motion.joint_pos[:1]])
    return motion.replace(local_rot=q, root_pos=p, joint_pos=jp)


def finish_clip(motion: Motion, *, plant: bool = True, root_motion: RootMotion | str = RootMotion.KEEP,
                ground: dict[int, float] | None = None, loop: bool = False) -> Motion:
    """A sampled clip made game-ready: feet planted (``plant_feet``, where the character
    has feet) and the root motion mode applied (``with_root_motion``).

    ``loop``: ``motion`` is a closed loop (``looping.close_loop``: its last frame is its
    first). It is cleaned played three times in a row, so a step across the seam is locked
    as one step, and a loop of the same length is cut out of the middle copy where its seam
    is smoothest (``looping.smoothest_start``; the clip then starts at another phase of the
    cycle, moved back to the original start in x, z), closed exactly again."""
    if loop and motion.num_frames >= 3:
        n = motion.num_frames - 1
        done = finish_clip(_tile_loop(motion, 3), plant=plant, root_motion=root_motion, ground=ground)
        c = smoothest_start(loop_poses(done.slice(n, 3 * n)), n) if n >= 4 else 0
        mid = done.slice(n + c, 2 * n + c + 1)
        q = np.array(mid.local_rot)
        q[-1] = q[0]  # exactly closed
        p = np.array(mid.root_pos)
        p[:, [0, 2]] -= p[0, [0, 2]] - motion.root_pos[0, [0, 2]]
        jp = None if mid.joint_pos is None else np.concatenate([mid.joint_pos[:-1], mid.joint_pos[:1]])
        return mid.replace(local_rot=q, root_pos=p, joint_pos=jp)
    if plant:
        r = plant_feet(motion, root_motion=root_motion, ground=ground)
        if r.planted:
            log.info("%s: planted %d feet on %.0f%% of the frames", motion.name, len(r.feet), 100 * r.contacts.mean())
        return r.motion
    return with_root_motion(motion, root_motion)
