"""The post-processing of 2026-12-20 (commit 4abcb52), kept as the test oracle of the
vectorised forms: forward kinematics with one Python step per joint, damped least-squares
IK that re-runs the whole-skeleton FK every step, and foot planting on top of them.

Copied from ``runtime/kinematics.py``, ``runtime/contacts.py`` and ``runtime/footplant.py``
as they were at that commit; ``Motion.positions()`` is replaced by :func:`ref_positions`
(this module's FK), so nothing here runs the code it checks. Functions that did not change
(``foot_contacts``, ``contact_travel``, ``ground_joints``, the root-motion helpers) are
imported, and given positions computed here.
"""

from __future__ import annotations

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.contacts import HEIGHT_TOL, contact_travel, foot_contacts, ground_joints
from motions_runtime.errors import MotionsError, SkeletonError
from motions_runtime.footplant import MAX_SHIFT, PlantResult, RootMotion, _chains, _tile_loop, add_travel
from motions_runtime.looping import loop_poses, smoothest_start
from motions_runtime.motion import Motion


def ref_positions(motion: Motion) -> np.ndarray:
    """(F, J, 3) world positions of ``motion`` by :func:`fk`."""
    lp = motion.local_translations() if motion.translated else None
    return fk(motion.skeleton, motion.local_rot, motion.root_pos, local_pos=lp)[0]


def fk(skeleton, local_rot: np.ndarray, root_pos: np.ndarray, world: bool = True,
       local_pos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions and rotations from local rotations.

    Args:
        skeleton: a ``Skeleton`` (offsets, rest scale and base are used).
        local_rot: (..., J, 4) local rotations, xyzw.
        root_pos: (..., 3) local translation of joint 0 (the first root).
        world: apply ``skeleton.base`` (the transform above the roots).
        local_pos: (..., J, 3) local translation of every joint (``Motion.local_translations``,
            animated joint translations); ``None``: joints other than 0 keep their rest
            offset. Joint 0 always takes ``root_pos``.

    Returns:
        positions (..., J, 3) and rotations (..., J, 4) in world (or skeleton root) space.
        Scale (glTF rest scales, ``base``) is applied to positions; the returned rotations
        are the rotation parts only.
    """
    local_rot = np.asarray(local_rot, dtype=np.float64)
    root_pos = np.asarray(root_pos, dtype=np.float64)
    lead = local_rot.shape[:-2]
    j = skeleton.num_joints
    pos = np.zeros(lead + (j, 3))
    qg = np.zeros(lead + (j, 4))
    # Accumulated linear map (rotation * scale) per joint for correct scaled hierarchies.
    lin = np.zeros(lead + (j, 3, 3))
    base_lin = skeleton.base[:3, :3] if world else np.eye(3)
    base_t = skeleton.base[:3, 3] if world else np.zeros(3)
    base_q = rot.r_to_q(_orthonormal(base_lin))
    r_local = rot.q_to_r(local_rot)  # (..., J, 3, 3)
    scale = skeleton.rest_scale
    if local_pos is not None:
        local_pos = np.asarray(local_pos, dtype=np.float64)
        if local_pos.shape[-2:] != (j, 3):
            raise SkeletonError(f"local_pos must be (..., {j}, 3), got {local_pos.shape}")
    for i in range(j):
        p = skeleton.parents[i]
        if i == 0:
            t = root_pos
        elif local_pos is not None:
            t = local_pos[..., i, :]
        else:
            t = np.broadcast_to(skeleton.offsets[i], lead + (3,))
        m_local = r_local[..., i, :, :] * scale[i][None, :]
        if p < 0:
            pos[..., i, :] = t @ base_lin.T + base_t
            lin[..., i, :, :] = base_lin @ m_local
            qg[..., i, :] = rot.q_mul(base_q, local_rot[..., i, :])
        else:
            pos[..., i, :] = pos[..., p, :] + np.einsum("...ab,...b->...a", lin[..., p, :, :], t)
            lin[..., i, :, :] = lin[..., p, :, :] @ m_local
            qg[..., i, :] = rot.q_mul(qg[..., p, :], local_rot[..., i, :])
    return pos, rot.q_normalize(qg)


def _orthonormal(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def chain_ik(skeleton, local_rot: np.ndarray, root_pos: np.ndarray, chain, target: np.ndarray, *,
             local_pos: np.ndarray | None = None, iters: int = 16, damping: float = 0.1,
             tol: float = 1e-6) -> np.ndarray:
    """Damped least-squares IK over a limb: local rotations with the end of ``chain`` moved
    onto ``target``, batched over frames.

    Every joint of the chain but the end turns (three degrees of freedom each); a step
    solves ``min |J w - r|^2 + (damping * L)^2 |w|^2`` for the joints' world rotation vectors
    ``w`` (J the (3, 3n) Jacobian of the end's position, r its offset from the target, L
    the chain's length) and repeats from the new pose. Unlike ``two_bone_ik`` it needs no
    knee and uses every joint of a long limb: a move is spread over the joints (on the
    Wuson's four-joint legs, each turns about half as far as the two-bone knee does), the
    damping bounds the step where the limb is straight, and no twist is added (the
    least-norm step has no part along the end's lever arm). Out-of-reach targets are
    approached as near as the limb goes. The end joint keeps its world rotation (a flat
    foot stays flat); joints off the chain keep their locals.

    Args:
        skeleton: a ``Skeleton``.
        local_rot: (F, J, 4) local rotations; root_pos: (F, 3); local_pos: (F, J, 3) or None
            (as ``fk``).
        chain: joint indices from the top of the limb to its end, each the parent of the next.
        target: (F, 3) world positions for the end.
        iters: most steps; stops earlier when every frame is within ``tol * L``.
        damping: the step's damping, as a fraction of the chain's length.

    Returns:
        (F, J, 4) local rotations.
    """
    chain = [int(i) for i in chain]
    if len(chain) < 2 or any(skeleton.parents[c] != p for p, c in zip(chain[:-1], chain[1:])):
        raise SkeletonError(f"chain_ik needs a parent-to-child chain of at least two joints, got {chain}")
    q = np.array(local_rot, dtype=np.float64)
    target = np.asarray(target, np.float64)
    movers, end = chain[:-1], chain[-1]
    pos, qg = fk(skeleton, q, root_pos, local_pos=local_pos)
    g_end = qg[:, end].copy()
    length = float(np.mean(np.sum(np.linalg.norm(np.diff(pos[:, chain], axis=1), axis=-1), axis=1)))
    lam2 = (damping * max(length, 1e-9)) ** 2
    base_q = rot.r_to_q(_orthonormal(np.asarray(skeleton.base, np.float64)[:3, :3]))
    for _ in range(iters):
        r = target - pos[:, end]  # (F, 3)
        if np.max(np.linalg.norm(r, axis=-1), initial=0.0) <= tol * length:
            break
        arm = pos[:, end, None] - pos[:, movers]  # (F, n, 3)
        jac = -_skew(arm)  # (F, n, 3, 3): w_i x arm_i = -[arm_i]x w_i
        jf = jac.transpose(0, 2, 1, 3).reshape(len(q), 3, -1)  # (F, 3, 3n)
        a = jf @ jf.transpose(0, 2, 1) + lam2 * np.eye(3)
        w = (jf.transpose(0, 2, 1) @ np.linalg.solve(a, r[..., None]))[..., 0].reshape(len(q), len(movers), 3)
        for k, i in enumerate(movers):
            p = skeleton.parents[i]
            gp = qg[:, p] if p >= 0 else np.broadcast_to(base_q, (len(q), 4))
            # turn i by w in world axes: local' = gp^-1 exp(w) gp local
            q[:, i] = rot.q_mul(rot.q_conj(gp), rot.q_mul(rot.a_to_q(w[:, k]), rot.q_mul(gp, q[:, i])))
        pos, qg = fk(skeleton, q, root_pos, local_pos=local_pos)
    q[:, end] = rot.q_mul(rot.q_conj(qg[:, skeleton.parents[end]]), g_end)
    q[:, chain] = rot.q_normalize(q[:, chain])
    return q


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices: ``_skew(a) @ b == a x b``."""
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def clean_contacts(contact: np.ndarray, min_frames: int = 3, max_gap: int = 2) -> np.ndarray:
    """Contact flags (F, K) without flicker: gaps of <= ``max_gap`` frames inside a contact
    are filled, then contacts shorter than ``min_frames`` are dropped."""
    c = np.asarray(contact, bool).copy()
    for k in range(c.shape[1]):
        col = c[:, k]
        for val, lim in ((False, max_gap), (True, min_frames - 1)):
            runs = _value_runs(col)
            for s, e, v in runs:
                inner = 0 < s and e < len(col)  # gaps only between contacts; short contacts anywhere
                if v == val and e - s <= lim and (inner or val):
                    col[s:e] = not val
        c[:, k] = col
    return c


def _value_runs(col: np.ndarray) -> list[tuple[int, int, bool]]:
    """Runs of equal values: (start, stop, value)."""
    out, s = [], 0
    for i in range(1, len(col) + 1):
        if i == len(col) or col[i] != col[s]:
            out.append((s, i, bool(col[s])))
            s = i
    return out


def _runs(col: np.ndarray) -> list[tuple[int, int]]:
    out, s = [], None
    for i in range(len(col) + 1):
        on = i < len(col) and col[i]
        if on and s is None:
            s = i
        elif not on and s is not None:
            out.append((s, i))
            s = None
    return out


def _targets(pos: np.ndarray, steps: np.ndarray, blend: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One foot's lock (module docstring, step 4).

    Args:
        pos: (F, 3) the foot's path; steps: (F,) the cleaned contacts; blend: frames of
            easing before and after a step.

    Returns:
        targets (F, 3) (x, z locked, y the clip's own), weights (F,) in [0, 1], and the
        locked frames (F,) bool.
    """
    f = len(pos)
    target = pos.copy()
    weight = np.zeros(f)
    dist = np.full(f, np.inf)
    locked = np.zeros(f, bool)
    for s, e in _runs(steps):
        lock = pos[s:e, [0, 2]].mean(axis=0)
        locked[s:e] = True
        for i in range(max(0, s - blend), min(f, e + blend)):
            d = 0 if s <= i < e else (s - i if i < s else i - e + 1)
            if d < dist[i]:
                dist[i] = d
                x = 1.0 - d / (blend + 1)
                weight[i] = x * x * (3 - 2 * x)  # smoothstep
                target[i, [0, 2]] = lock
    return target, weight, locked


def with_root_motion(motion: Motion, mode: RootMotion | str, travel: np.ndarray | None = None) -> Motion:
    """Apply a root-motion mode: ``keep`` returns ``motion``; ``in-place`` fixes the world
    x, z of the root at frame 0's; ``bake`` adds ``travel`` (default: found from the feet,
    ``contacts.contact_travel``) to the root path."""
    mode = RootMotion(mode)
    if mode is RootMotion.KEEP:
        return motion
    pos = ref_positions(motion)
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
    pos0 = ref_positions(motion)
    if ground is not None:
        low = pos0[:, list(feet), 1].min(axis=0)
        ground = np.minimum([ground.get(c, low[k]) for k, c in enumerate(feet)], low)
    c0 = foot_contacts(motion, feet, height_tol, ground=ground, positions=pos0)
    travel = contact_travel(motion, feet, c0, positions=pos0, ground=ground)
    planted = add_travel(motion, travel)
    rest, _ = sk.rest_global()
    contact = np.zeros((f, len(feet)), bool)
    for _ in range(passes):
        moving = planted
        pos = ref_positions(moving)
        steps = clean_contacts(foot_contacts(moving, feet, height_tol, speed_tol, ground=ground, positions=pos),
                               min_frames=min_frames)  # (F, K)
        local = moving.local_rot.copy()
        lp = moving.local_translations() if moving.translated else None
        for k, chain in enumerate(chains):
            c = chain[-1]
            target, w, now = _targets(pos[:, c], steps[:, k], blend_frames)
            contact[:, k] |= now
            on = w > 0
            if not on.any():
                continue
            shift = w[on, None] * (target[on] - pos[on, c])  # (n, 3)
            n = np.linalg.norm(shift, axis=1, keepdims=True)
            leg = float(np.linalg.norm(np.diff(rest[list(chain)], axis=0), axis=-1).sum())
            tgt = pos[on, c] + shift * np.minimum(1.0, max_shift * leg / np.maximum(n, 1e-12))
            local[on] = chain_ik(sk, local[on], moving.root_pos[on], chain, tgt,
                                 local_pos=None if lp is None else lp[on])  # legs share no joints
        planted = moving.replace(local_rot=local)
    if mode is RootMotion.KEEP:
        planted = add_travel(planted, -travel)
    elif mode is RootMotion.IN_PLACE:
        planted = with_root_motion(planted, RootMotion.IN_PLACE)
    return PlantResult(planted, feet, contact, travel, True)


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
        mid3 = done.slice(n, 3 * n)
        c = smoothest_start(loop_poses(mid3, positions=ref_positions(mid3)), n) if n >= 4 else 0
        mid = done.slice(n + c, 2 * n + c + 1)
        q = np.array(mid.local_rot)
        q[-1] = q[0]  # exactly closed
        p = np.array(mid.root_pos)
        p[:, [0, 2]] -= p[0, [0, 2]] - motion.root_pos[0, [0, 2]]
        jp = None if mid.joint_pos is None else np.concatenate([mid.joint_pos[:-1], mid.joint_pos[:1]])
        return mid.replace(local_rot=q, root_pos=p, joint_pos=jp)
    if plant:
        r = plant_feet(motion, root_motion=root_motion, ground=ground)
        return r.motion
    return with_root_motion(motion, root_motion)
