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
             local_pos: np.ndarray | None = None,
             rotations: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fk`` with everything it accumulates, for solvers that start from part of the tree
    (``chains_ik``).

    Args: as ``fk``; ``rotations``: ``(rotations, linear maps)`` of an ``fk_state`` of the
    same ``local_rot`` and ``world`` (they do not depend on the translations): only the
    positions are placed, as the full call places them (e.g. a clip whose root was moved).

    Returns:
        positions (..., J, 3), rotations (..., J, 4) (not renormalised: ``fk`` normalises
        them) and the linear maps (..., J, 3, 3) (rotation times scale) of every joint.
    """
    local_rot = np.asarray(local_rot, dtype=np.float64)
    root_pos = np.asarray(root_pos, dtype=np.float64)
    lead = local_rot.shape[:-2]
    j = skeleton.num_joints
    pos = np.zeros(lead + (j, 3))
    base_lin, base_t, base_q = _base(skeleton, world)
    t = _translations(skeleton, root_pos, lead, local_pos)  # (..., J, 3)
    placed = rotations is not None
    if placed:
        qg, lin = rotations
    else:
        qg = np.zeros(lead + (j, 4))
        lin = np.zeros(lead + (j, 3, 3))  # accumulated rotation * scale, for scaled hierarchies
        m_local = rot.q_to_r(local_rot) * np.asarray(skeleton.rest_scale, np.float64)[:, None, :]  # (..., J, 3, 3)
    for idx, par in depth_levels(skeleton):
        if par[0] < 0:  # the roots
            pos[..., idx, :] = t[..., idx, :] @ base_lin.T + base_t
            if not placed:
                lin[..., idx, :, :] = base_lin @ m_local[..., idx, :, :]
                qg[..., idx, :] = rot.q_mul(base_q, local_rot[..., idx, :])
        else:
            lp = lin[..., par, :, :]  # (..., n, 3, 3)
            pos[..., idx, :] = pos[..., par, :] + (lp @ t[..., idx, :, None])[..., 0]
            if not placed:
                lin[..., idx, :, :] = lp @ m_local[..., idx, :, :]
                qg[..., idx, :] = rot.q_mul(qg[..., par, :], local_rot[..., idx, :])
    return pos, qg, lin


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
        (F, J, 4) local rotations (``chains_ik`` with this one chain on every frame).
    """
    q = np.asarray(local_rot, dtype=np.float64)
    return chains_ik(skeleton, q, root_pos, [chain], np.asarray(target, np.float64)[None],
                     np.ones((1, len(q)), bool), local_pos=local_pos, iters=iters, damping=damping, tol=tol)


def _check_chain(skeleton, chain) -> tuple[int, ...]:
    ch = tuple(int(i) for i in chain)
    if len(ch) < 2 or any(skeleton.parents[c] != p for p, c in zip(ch[:-1], ch[1:])):
        raise SkeletonError(f"chain_ik needs a parent-to-child chain of at least two joints, got {list(ch)}")
    return ch


def chains_ik(skeleton, local_rot: np.ndarray, root_pos: np.ndarray, chains, targets: np.ndarray,
              active: np.ndarray, *, local_pos: np.ndarray | None = None, iters: int = 16, damping: float = 0.1,
              tol: float = 1e-6, state: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """``chain_ik`` on several limbs at once, each on its own frames: the same steps, batched
    over the (frame, limb) pairs that are active.

    Limb c is solved on the frames ``active[c]`` only, with its own damping length and its
    own stopping test (every one of its frames within ``tol`` of its length), so the result
    is ``chain_ik`` applied limb after limb on those frames (to rounding); frames a limb is
    not active on keep its joints' rotations exactly. Limbs must be independent: no joint
    of one is in another or above another's top (feet of different legs); otherwise they
    are solved one after the other.

    A step works on the M active pairs as flat (M, n, ...) arrays (n the longest chain's
    joints, shorter chains padded at the top with slots that pass their parent's transform
    through): the Jacobian product is formed in closed form (``sum_i |a_i|^2 I - a_i a_i^T``
    over the lever arms ``a_i``, and ``w_i = a_i x y`` for ``y`` the damped solve), and each
    world rotation vector is turned into its joint's parent frame before it is applied
    (``exp(R_p^T w) q``, the same rotation as ``gp^-1 exp(w) gp q``).

    Args:
        skeleton: a ``Skeleton``.
        local_rot: (F, J, 4) local rotations; root_pos: (F, 3); local_pos: (F, J, 3) or None.
        chains: C joint chains, each as ``chain_ik``'s ``chain``.
        targets: (C, F, 3) world positions for each chain's end (read on active frames).
        active: (C, F) bool, the frames each chain is moved on.
        iters, damping, tol: as ``chain_ik``.
        state: ``fk_state(skeleton, local_rot, root_pos, local_pos=local_pos)`` when the
            caller has it (it is not modified).

    Returns:
        (F, J, 4) local rotations.
    """
    chains = [_check_chain(skeleton, ch) for ch in chains]
    active = np.asarray(active, bool)
    targets = np.asarray(targets, np.float64)
    q0 = np.asarray(local_rot, dtype=np.float64)
    q = np.array(q0)
    if not chains or not active.any():
        return q
    if not _independent(skeleton, chains):
        for c, ch in enumerate(chains):
            if active[c].any():
                q = chains_ik(skeleton, q, root_pos, [ch], targets[c:c + 1], active[c:c + 1], local_pos=local_pos,
                              iters=iters, damping=damping, tol=tol)
        return q
    root_pos = np.asarray(root_pos, np.float64)
    nc, n = len(chains), max(len(ch) for ch in chains)
    ji = np.full((nc, n), -1, np.int64)  # (C, n) chains right-aligned: the ends share the last slot
    for c, ch in enumerate(chains):
        ji[c, n - len(ch):] = ch
    real = ji >= 0
    jj = np.where(real, ji, 0)
    pos_all, qg_all, lin_all = fk_state(skeleton, q, root_pos, local_pos=local_pos) if state is None else state
    fi, ci = np.nonzero(active.T)  # (M,) the active (frame, chain) pairs, frame-major
    m_pairs = len(fi)
    # the transform above each chain's top: its parent's, or the base for a chain from a root
    top = np.array([ch[0] for ch in chains])
    top_parent = np.asarray(skeleton.parents, np.int64)[top]  # (C,)
    base_lin, base_t, base_q = _base(skeleton, True)
    from_root = (top_parent < 0)[ci]  # (M,)
    tp = np.maximum(top_parent, 0)[ci]
    p0 = np.where(from_root[:, None], base_t, pos_all[fi, tp])  # (M, 3)
    l0 = np.where(from_root[:, None, None], base_lin, lin_all[fi, tp])  # (M, 3, 3)
    g0 = np.where(from_root[:, None], base_q, qg_all[fi, tp])  # (M, 4), not renormalised
    r0 = rot.q_to_r(g0)  # (M, 3, 3) the parent's rotation
    sel = real[ci]  # (M, n)
    cq = np.where(sel[..., None], q[fi[:, None], jj[ci]], rot.q_identity())  # (M, n, 4)
    if local_pos is not None:
        ct = np.asarray(local_pos, np.float64)[fi[:, None], jj[ci]]
    else:
        ct = np.asarray(skeleton.offsets, np.float64)[jj[ci]]
    ct = np.where(sel[..., None], ct, 0.0)  # (M, n, 3)
    is_root = ji[ci] == 0  # (M, n); joint 0 takes root_pos
    if is_root.any():
        ct[is_root] = root_pos[fi[is_root.any(axis=1)]]
    cs = np.where(real[:, :, None], np.asarray(skeleton.rest_scale, np.float64)[jj], 1.0)[ci]  # (M, n, 3)
    unscaled = bool(np.all(cs[:, :-1] == 1.0)) and np.allclose(l0, r0, rtol=0.0, atol=1e-12)

    def place(cq, p0, l0, r0, ct, cs) -> tuple[np.ndarray, np.ndarray]:
        """World positions (m, n, 3) of the slots of m pairs and the world rotations
        (m, n-1, 3, 3) of the slots' parents."""
        mr = rot.q_to_r(cq[:, :-1])  # (m, n-1, 3, 3); the end's own rotation moves nothing here
        ms = mr if unscaled else mr * cs[:, :-1, None, :]
        cp = np.empty((len(cq), n, 3))
        gp = np.empty((len(cq), n - 1, 3, 3))
        pp, lp, gr = p0, l0, r0
        for k in range(n):
            cp[:, k] = pp = pp + np.einsum("mij,mj->mi", lp, ct[:, k])
            if k == n - 1:
                break
            gp[:, k] = gr
            lp = lp @ ms[:, k]
            gr = lp if unscaled else gr @ mr[:, k]
        return cp, gp

    g_end = rot.q_normalize(qg_all[fi, ji[ci, -1]])  # (M, 4) the end keeps this world rotation
    lengths = np.array([np.mean(np.sum(np.linalg.norm(np.diff(pos_all[active[c]][:, list(ch)], axis=1), axis=-1),
                                       axis=1)) if active[c].any() else 0.0 for c, ch in enumerate(chains)])  # (C,)
    lam2 = ((damping * np.maximum(lengths, 1e-9)) ** 2)[ci]  # (M,)
    tgt = targets[ci, fi]  # (M, 3)
    mover = sel[:, :-1, None].astype(np.float64)  # (M, n-1, 1) 1 for the real joints that turn
    todo = active.any(axis=1)  # (C,) limbs still being solved
    # the pairs of the limbs still being solved, compacted when a limb stops (rows ``live``)
    live, cq_all = np.arange(m_pairs), cq
    batch = [cq, p0, l0, r0, ct, cs, tgt, lam2, mover, ci]
    cp, gp = place(*batch[:6])
    for _ in range(iters):
        r = batch[6] - cp[:, -1]  # (m, 3)
        worst = np.zeros(nc)
        np.maximum.at(worst, batch[9], np.linalg.norm(r, axis=-1))
        todo &= worst > tol * lengths  # a limb stops when every one of its frames is close
        keep = todo[batch[9]]
        if not keep.all():
            cq_all[live] = batch[0]
            live, r, cp, gp = live[keep], r[keep], cp[keep], gp[keep]
            batch = [x[keep] for x in batch]
        if not len(live):
            break
        cq, lam2_m, mover_m = batch[0], batch[7], batch[8]
        arm = (cp[:, -1:] - cp[:, :-1]) * mover_m  # (m, n-1, 3) lever arms, 0 on padding
        a = -(arm.transpose(0, 2, 1) @ arm)  # J J^T + lam2 I, J = [-[a_1]x ... -[a_n-1]x]
        a[:, [0, 1, 2], [0, 1, 2]] += (np.einsum("mki,mki->m", arm, arm) + lam2_m)[:, None]
        y = np.linalg.solve(a, r[..., None])[..., 0]  # (m, 3)
        w = np.cross(arm, y[:, None])  # (m, n-1, 3) = J^T y, world rotation vectors (0 on padding)
        w_par = np.einsum("mkji,mkj->mki", gp, w)  # (m, n-1, 3) in each joint's parent frame (gp^T w)
        cq[:, :-1] = rot.q_mul(rot.a_to_q(w_par), cq[:, :-1])
        cp, gp = place(*batch[:6])
    cq_all[live] = batch[0]
    cq = cq_all
    g = g0
    for k in range(n - 1):  # the end's parent's world rotation, as fk_state multiplies it
        g = rot.q_mul(g, cq[:, k])
    cq[:, -1] = rot.q_mul(rot.q_conj(rot.q_normalize(g)), g_end)
    cq = rot.q_normalize(cq)
    rows, cols = np.broadcast_to(fi[:, None], (m_pairs, n))[sel], ji[ci][sel]
    q[rows, cols] = cq[sel]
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
