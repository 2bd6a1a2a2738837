"""Forward kinematics (numpy)."""

from __future__ import annotations

import functools

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.errors import SkeletonError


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

    The tree is walked one depth level at a time (``depth_levels``): every joint of a level
    is placed by one batched product over frames and joints, so the Python loop runs the
    skeleton's depth (about 10), not its joint count.
    """
    pos, qg, _ = fk_state(skeleton, local_rot, root_pos, world=world, local_pos=local_pos)
    return pos, rot.q_normalize(qg)


@functools.lru_cache(maxsize=256)
def _levels(parents: tuple[int, ...]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    depth = np.zeros(len(parents), np.int64)
    for i, p in enumerate(parents):
        depth[i] = 0 if p < 0 else depth[p] + 1
    par = np.asarray(parents, np.int64)
    return tuple((np.flatnonzero(depth == d), par[depth == d]) for d in range(int(depth.max(initial=-1)) + 1))


def depth_levels(skeleton) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The joints by depth in the tree: per level, ``(joints, their parents)`` (int arrays;
    level 0 holds the roots, whose parents are -1). Cached per hierarchy."""
    return _levels(tuple(int(p) for p in skeleton.parents))


def _base(skeleton, world: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The transform above the roots: linear part (3, 3), translation (3,), rotation (4,)."""
    base_lin = np.asarray(skeleton.base, np.float64)[:3, :3] if world else np.eye(3)
    base_t = np.asarray(skeleton.base, np.float64)[:3, 3] if world else np.zeros(3)
    return base_lin, base_t, rot.r_to_q(_orthonormal(base_lin))


def _translations(skeleton, root_pos: np.ndarray, lead: tuple[int, ...], local_pos: np.ndarray | None) -> np.ndarray:
    """(..., J, 3) local translation of every joint: ``root_pos`` for joint 0, ``local_pos``
    or the rest offsets for the others."""
    j = skeleton.num_joints
    if local_pos is not None:
        local_pos = np.asarray(local_pos, dtype=np.float64)
        if local_pos.shape[-2:] != (j, 3):
            raise SkeletonError(f"local_pos must be (..., {j}, 3), got {local_pos.shape}")
        t = np.array(np.broadcast_to(local_pos, lead + (j, 3)))
    else:
        t = np.array(np.broadcast_to(np.asarray(skeleton.offsets, np.float64), lead + (j, 3)))
    t[..., 0, :] = root_pos
    return t


def fk_state(skeleton, local_rot: np.ndarray, root_pos: np.ndarray, world: bool = True,
             local_pos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fk`` with everything it accumulates, for solvers that re-place part of the tree
    (``chain_fk``).

    Args: as ``fk``. Returns:
        positions (..., J, 3), rotations (..., J, 4) (not renormalised: ``fk`` normalises
        them) and the linear maps (..., J, 3, 3) (rotation times scale) of every joint.
    """
    local_rot = np.asarray(local_rot, dtype=np.float64)
    root_pos = np.asarray(root_pos, dtype=np.float64)
    lead = local_rot.shape[:-2]
    j = skeleton.num_joints
    pos = np.zeros(lead + (j, 3))
    qg = np.zeros(lead + (j, 4))
    lin = np.zeros(lead + (j, 3, 3))  # accumulated rotation * scale, for scaled hierarchies
    base_lin, base_t, base_q = _base(skeleton, world)
    t = _translations(skeleton, root_pos, lead, local_pos)  # (..., J, 3)
    m_local = rot.q_to_r(local_rot) * np.asarray(skeleton.rest_scale, np.float64)[:, None, :]  # (..., J, 3, 3)
    for idx, par in depth_levels(skeleton):
        if par[0] < 0:  # the roots
            pos[..., idx, :] = t[..., idx, :] @ base_lin.T + base_t
            lin[..., idx, :, :] = base_lin @ m_local[..., idx, :, :]
            qg[..., idx, :] = rot.q_mul(base_q, local_rot[..., idx, :])
        else:
            lp = lin[..., par, :, :]  # (..., n, 3, 3)
            pos[..., idx, :] = pos[..., par, :] + (lp @ t[..., idx, :, None])[..., 0]
            lin[..., idx, :, :] = lp @ m_local[..., idx, :, :]
            qg[..., idx, :] = rot.q_mul(qg[..., par, :], local_rot[..., idx, :])
    return pos, qg, lin


def chain_fk(skeleton, state: tuple[np.ndarray, np.ndarray, np.ndarray], local_rot: np.ndarray,
             chain, root_pos: np.ndarray | None = None, world: bool = True,
             local_pos: np.ndarray | None = None) -> None:
    """Re-place the joints of ``chain`` (top first, each the parent of the next) in an
    ``fk_state`` after their local rotations changed, in place: the joint above the chain
    keeps its state, so one step costs the chain's length, not the skeleton's. Joints below
    the chain are NOT updated (a solver that reads only the chain does not need them).

    Args:
        state: ``(pos, qg, lin)`` of ``fk_state``, (F, J, ...) each; updated in place.
        local_rot: (F, J, 4) the new local rotations (only the chain's are read).
        root_pos, world, local_pos: as ``fk`` (root_pos is read only if joint 0 is in the
            chain).
    """
    pos, qg, lin = state
    lead = local_rot.shape[:-2]
    for i in chain:
        p = int(skeleton.parents[i])
        if i == 0:
            t = np.asarray(root_pos, np.float64)
        elif local_pos is not None:
            t = np.asarray(local_pos, np.float64)[..., i, :]
        else:
            t = np.broadcast_to(np.asarray(skeleton.offsets, np.float64)[i], lead + (3,))
        m_local = rot.q_to_r(local_rot[..., i, :]) * np.asarray(skeleton.rest_scale, np.float64)[i][None, :]
        if p < 0:
            base_lin, base_t, base_q = _base(skeleton, world)
            pos[..., i, :] = t @ base_lin.T + base_t
            lin[..., i, :, :] = base_lin @ m_local
            qg[..., i, :] = rot.q_mul(base_q, local_rot[..., i, :])
        else:
            pos[..., i, :] = pos[..., p, :] + (lin[..., p, :, :] @ t[..., :, None])[..., 0]
            lin[..., i, :, :] = lin[..., p, :, :] @ m_local
            qg[..., i, :] = rot.q_mul(qg[..., p, :], local_rot[..., i, :])


def _orthonormal(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def fk_matrices(skeleton, local_rot: np.ndarray, root_pos: np.ndarray, world: bool = True,
                local_pos: np.ndarray | None = None) -> np.ndarray:
    """Global 4x4 joint matrices (``T @ R @ S`` chained down the tree), e.g. for skinning.

    Args: as ``fk``. Returns:
        (..., J, 4, 4) matrices mapping a joint's local space to world (``world=True``,
        ``skeleton.base`` applied) or skeleton root space; the translation column equals
        ``fk(...)[0]`` and, unlike ``fk``'s rotations, the linear part keeps the scales.
    """
    local_rot = np.asarray(local_rot, dtype=np.float64)
    root_pos = np.asarray(root_pos, dtype=np.float64)
    lead = local_rot.shape[:-2]
    j = skeleton.num_joints
    m = np.zeros(lead + (j, 4, 4))
    m[..., :3, :3] = rot.q_to_r(local_rot) * skeleton.rest_scale[:, None, :]  # (..., J, 3, 3)
    m[..., :3, 3] = skeleton.offsets if local_pos is None else np.asarray(local_pos, np.float64)
    m[..., 0, :3, 3] = root_pos
    m[..., 3, 3] = 1.0
    base = skeleton.base if world else np.eye(4)
    g = np.zeros_like(m)
    for i, p in enumerate(skeleton.parents):
        g[..., i, :, :] = (base if p < 0 else g[..., p, :, :]) @ m[..., i, :, :]
    return g


def two_bone_ik(pa: np.ndarray, pb: np.ndarray, pc: np.ndarray, target: np.ndarray,
                pole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-bone IK, batched over leading dims: the world rotations that bring the
    end ``c`` of a chain a -> b -> c onto ``target``.

    Args:
        pa, pb, pc: (..., 3) world positions of the chain's joints (a and b need not be
            parent and child: what lies between moves rigidly).
        target: (..., 3) where c should go; out-of-reach targets are approached along the
            a -> target line.
        pole: (..., 3) the direction the middle joint b bends towards (e.g. ``pb - pa`` keeps
            the current bend plane); a pole parallel to the reach keeps the current plane.

    Returns:
        ``(d1, d2)`` (..., 4) world rotations: d1 turns the chain about a (a's new global
        rotation is ``q_mul(d1, g_a)``), then d2 turns the part below b about b (b's is
        ``q_mul(d2, q_mul(d1, g_b))``); bone lengths are kept.
    """
    a, b, c = (np.asarray(x, np.float64) for x in (pa, pb, pc))
    target = np.asarray(target, np.float64)
    pole = np.broadcast_to(np.asarray(pole, np.float64), a.shape)
    l1 = np.linalg.norm(b - a, axis=-1)
    l2 = np.linalg.norm(c - b, axis=-1)
    d = target - a
    dist = np.linalg.norm(d, axis=-1)
    u = d / np.maximum(dist, 1e-9)[..., None]
    dist = np.clip(dist, np.abs(l1 - l2) + 1e-4, (l1 + l2) * 0.9999)
    v = pole - np.sum(pole * u, -1, keepdims=True) * u
    vn = np.linalg.norm(v, axis=-1)
    cur = (b - a) - np.sum((b - a) * u, -1, keepdims=True) * u  # degenerate pole: the current bend plane
    v = np.where((vn > 1e-6)[..., None], v, cur)
    v = v / np.maximum(np.linalg.norm(v, axis=-1), 1e-9)[..., None]
    cos_a = np.clip((l1 ** 2 + dist ** 2 - l2 ** 2) / (2 * l1 * dist), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a ** 2)
    b_new = a + l1[..., None] * (cos_a[..., None] * u + sin_a[..., None] * v)
    d1 = rot.q_between(b - a, b_new - a)
    c_rot = b_new + rot.q_rotate(d1, c - b)
    d2 = rot.q_between(c_rot - b_new, a + dist[..., None] * u - b_new)
    return d1, d2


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
    f = len(q)
    # the whole tree once; each step re-places the chain only (the joints above it do not move)
    state = fk_state(skeleton, q, root_pos, local_pos=local_pos)
    pos, qg, _ = state
    g_end = rot.q_normalize(qg[:, end])
    length = float(np.mean(np.sum(np.linalg.norm(np.diff(pos[:, chain], axis=1), axis=-1), axis=1)))
    lam2 = (damping * max(length, 1e-9)) ** 2
    _, _, base_q = _base(skeleton, True)
    parents = [int(skeleton.parents[i]) for i in movers]
    for _ in range(iters):
        r = target - pos[:, end]  # (F, 3)
        if np.max(np.linalg.norm(r, axis=-1), initial=0.0) <= tol * length:
            break
        arm = pos[:, end, None] - pos[:, movers]  # (F, n, 3)
        jac = -_skew(arm)  # (F, n, 3, 3): w_i x arm_i = -[arm_i]x w_i
        jf = jac.transpose(0, 2, 1, 3).reshape(f, 3, -1)  # (F, 3, 3n)
        a = jf @ jf.transpose(0, 2, 1) + lam2 * np.eye(3)
        w = (jf.transpose(0, 2, 1) @ np.linalg.solve(a, r[..., None]))[..., 0].reshape(f, len(movers), 3)
        # the movers' parents' world rotations before the step (the top's parent, then the
        # chain's own joints), as the whole-tree FK gives them
        gp = np.stack([rot.q_normalize(qg[:, p]) if p >= 0 else np.broadcast_to(base_q, (f, 4)) for p in parents],
                      axis=1)  # (F, n, 4)
        # turn each mover by w in world axes: local' = gp^-1 exp(w) gp local
        q[:, movers] = rot.q_mul(rot.q_conj(gp), rot.q_mul(rot.a_to_q(w), rot.q_mul(gp, q[:, movers])))
        chain_fk(skeleton, state, q, chain, root_pos, local_pos=local_pos)
    q[:, end] = rot.q_mul(rot.q_conj(rot.q_normalize(qg[:, skeleton.parents[end]])), g_end)
    q[:, chain] = rot.q_normalize(q[:, chain])
    return q


def chains_ik(skeleton, local_rot: np.ndarray, root_pos: np.ndarray, chains, targets: np.ndarray,
              active: np.ndarray, *, local_pos: np.ndarray | None = None, iters: int = 16, damping: float = 0.1,
              tol: float = 1e-6) -> np.ndarray:
    """``chain_ik`` on several limbs at once, each on its own frames: the same steps, batched
    over the limbs (padded to the longest) and the frames.

    Limb c is solved on the frames ``active[c]`` only, with its own damping length and its
    own stopping test, so the result is ``chain_ik`` applied limb after limb on those frames
    (to rounding); frames a limb is not active on keep its joints' rotations exactly.
    Limbs must be independent: no joint of one is in another or above another's top (feet
    of different legs); otherwise they are solved one after the other by ``chain_ik``.

    Args:
        skeleton: a ``Skeleton``.
        local_rot: (F, J, 4) local rotations; root_pos: (F, 3); local_pos: (F, J, 3) or None.
        chains: C joint chains, each as ``chain_ik``'s ``chain``.
        targets: (C, F, 3) world positions for each chain's end (read on active frames).
        active: (C, F) bool, the frames each chain is moved on.
        iters, damping, tol: as ``chain_ik``.

    Returns:
        (F, J, 4) local rotations.
    """
    chains = [tuple(int(i) for i in ch) for ch in chains]
    for ch in chains:
        if len(ch) < 2 or any(skeleton.parents[c] != p for p, c in zip(ch[:-1], ch[1:])):
            raise SkeletonError(f"chain_ik needs a parent-to-child chain of at least two joints, got {list(ch)}")
    active = np.asarray(active, bool)
    targets = np.asarray(targets, np.float64)
    q0 = np.asarray(local_rot, dtype=np.float64)
    q = np.array(q0)
    if not chains or not active.any():
        return q
    if not _independent(skeleton, chains) or any(ch[0] == 0 or skeleton.parents[ch[0]] < 0 for ch in chains):
        for c, ch in enumerate(chains):
            on = active[c]
            if on.any():
                q[on] = chain_ik(skeleton, q[on], np.asarray(root_pos)[on], ch, targets[c, on],
                                 local_pos=None if local_pos is None else np.asarray(local_pos)[on],
                                 iters=iters, damping=damping, tol=tol)
        return q
    nc, n = len(chains), max(len(ch) for ch in chains)
    ji = np.full((nc, n), -1, np.int64)  # (C, n) chains right-aligned: the ends share the last slot
    for c, ch in enumerate(chains):
        ji[c, n - len(ch):] = ch
    real = ji >= 0
    jj = np.where(real, ji, 0)
    f = len(q)
    pos_all, qg_all, lin_all = fk_state(skeleton, q, root_pos, local_pos=local_pos)
    top_parent = np.asarray(skeleton.parents, np.int64)[[ch[0] for ch in chains]]  # (C,)
    # the chains in compact (F, C, n, ...) arrays; a padding slot passes its parent's state
    # through unchanged (identity rotation, no translation, unit scale)
    p0, q0g, l0 = pos_all[:, top_parent], qg_all[:, top_parent], lin_all[:, top_parent]  # (F, C, ...)
    cq = np.where(real[None, :, :, None], q[:, jj], rot.q_identity())  # (F, C, n, 4)
    if local_pos is not None:
        ct = np.asarray(local_pos, np.float64)[:, jj]
    else:
        ct = np.broadcast_to(np.asarray(skeleton.offsets, np.float64)[jj], (f, nc, n, 3))
    ct = np.where(real[None, :, :, None], ct, 0.0)
    cs = np.where(real[:, :, None], np.asarray(skeleton.rest_scale, np.float64)[jj], 1.0)  # (C, n, 3)

    def place(cq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (F, C, n, 3) and rotations (F, C, n, 4) of the slots."""
        m = rot.q_to_r(cq) * cs[:, :, None, :]  # (F, C, n, 3, 3)
        cp, cg = np.empty((f, nc, n, 3)), np.empty((f, nc, n, 4))
        pp, lp, gq = p0, l0, q0g
        for k in range(n):
            cp[:, :, k] = pp + (lp @ ct[:, :, k, :, None])[..., 0]
            lp = lp @ m[:, :, k]
            cg[:, :, k] = gq = rot.q_mul(gq, cq[:, :, k])
            pp = cp[:, :, k]
        return cp, cg

    cp, cg = place(cq)
    g_end = rot.q_normalize(cg[:, :, -1])  # (F, C, 4)
    lengths = np.array([np.mean(np.sum(np.linalg.norm(np.diff(pos_all[active[c]][:, list(ch)], axis=1), axis=-1),
                                       axis=1)) if active[c].any() else 0.0 for c, ch in enumerate(chains)])  # (C,)
    lam2 = (damping * np.maximum(lengths, 1e-9)) ** 2
    eye = np.eye(3)
    tgt = targets.transpose(1, 0, 2)  # (F, C, 3)
    on = active.T[..., None]  # (F, C, 1)
    todo = active.any(axis=1)  # (C,) limbs still being solved
    for _ in range(iters):
        r = np.where(on, tgt - cp[:, :, -1], 0.0)  # (F, C, 3)
        todo &= np.max(np.linalg.norm(r, axis=-1), axis=0) > tol * lengths
        if not todo.any():
            break
        arm = np.where(real[None, :, :-1, None], cp[:, :, -1:] - cp[:, :, :-1], 0.0)  # (F, C, n-1, 3)
        jf = (-_skew(arm)).transpose(0, 1, 3, 2, 4).reshape(f, nc, 3, -1)  # (F, C, 3, 3(n-1))
        a = jf @ jf.transpose(0, 1, 3, 2) + lam2[:, None, None] * eye
        w = (jf.transpose(0, 1, 3, 2) @ np.linalg.solve(a, r[..., None]))[..., 0].reshape(f, nc, n - 1, 3)
        gp = rot.q_normalize(np.concatenate([q0g[:, :, None], cg[:, :, :-2]], axis=2))  # (F, C, n-1, 4) parents
        new = rot.q_mul(rot.q_conj(gp), rot.q_mul(rot.a_to_q(w), rot.q_mul(gp, cq[:, :, :-1])))
        upd = (real[:, :-1] & todo[:, None])[None, :, :, None]  # (1, C, n-1, 1)
        cq[:, :, :-1] = np.where(upd, new, cq[:, :, :-1])
        cp, cg = place(cq)
    cq[:, :, -1] = rot.q_mul(rot.q_conj(rot.q_normalize(cg[:, :, -2])), g_end)  # the end keeps its world rotation
    cq = rot.q_normalize(cq)
    for c, ch in enumerate(chains):
        idx = list(ch)
        q[:, idx] = np.where(active[c][:, None, None], cq[:, c, n - len(ch):], q0[:, idx])
    return q


def _independent(skeleton, chains) -> bool:
    """No joint of one chain is in another chain or above another chain's top."""
    owner: dict[int, int] = {}
    for c, ch in enumerate(chains):
        for i in ch:
            if i in owner:
                return False
            owner[i] = c
    for c, ch in enumerate(chains):
        p = int(skeleton.parents[ch[0]])
        while p >= 0:
            if p in owner:
                return False
            p = int(skeleton.parents[p])
    return True


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices: ``_skew(a) @ b == a x b``."""
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out
