"""Retargeting human motion onto the canonical skeleton (DESIGN §3).

A source skeleton (CMU / Boxing BVH, DeepMimic, the 0 A.D. biped, BCN, Mixamo-like rigs)
is matched to the 24 canonical joints by a joint map — ``auto_joint_map`` builds one from
the body parts and the joint names, ``load_joint_map`` reads a JSON override — and its
motion is copied joint by joint, aware of both rest poses:

* **Plausibility first.** ``plausibility.prepare_human_motion`` measures up, the standing
  height and the unit in the motion, re-rests a skeleton whose rest pose is not an
  upright body (the Bandai-Namco files rest along +X) on the motion's most upright frame,
  and refuses what is not a standing human (``ImplausibleMotionError``).
* **Facing.** From the source's (upright) rest pose: up is the measured up, the world axis
  nearest to the feet -> head direction (so a Z-up ``base`` or file is handled), left is the right -> left
  hip + shoulder direction made horizontal; ``rest_facing`` returns the rotation ``C``
  (rows left, up, forward) that takes source world vectors to canonical axes (left +X,
  up +Y, forward +Z).
* **Rotations (bone-direction matching).** For each mapped canonical joint ``c`` its
  *targets* are the nearest mapped joints below it (one per child branch, skipping source
  joints that sit on top of ``c``'s source joint). Its global rotation ``G_c(t)`` is chosen
  so that its rest bones point where the source's bones point in frame ``t``:

  - two or more non-parallel targets (pelvis: hips + spine; chest: neck + collars):
    ``G_c(t)`` is the least-squares rotation (Kabsch) taking the canonical rest bone
    directions to the source's animated ones (``C``-rotated);
  - one target (limb bones, neck): ``G_c(t) = swing(B v -> w(t)) B`` with
    ``B = D_s(t) S_c``, where ``D_s(t) = C Q_s(t) Q_s(rest)^-1 C^-1`` is the source joint's
    rotation away from its rest pose and ``S_c`` the constant rotation taking the canonical
    rest bone ``v`` onto the source's rest bone. The bone then points exactly along the
    source bone ``w(t)``, and its twist is the source's twist, so a source whose rest pose
    is not a T-pose (DeepMimic's arms down, 0 A.D.'s A-pose) is handled;
  - no target (head, hands, feet tips): ``G_c(t) = D_s(t) S_p`` with the ``S`` of its
    nearest mapped ancestor (the source's relative rotation, carried over).

  Canonical joints the map lacks keep their rest local rotation (identity). Local
  rotations are ``G_parent^-1 G_c``.
* **Root.** Scaled by ``k = canonical leg length / source leg length`` (hip -> knee ->
  ankle in the rest pose, both in world units): the canonical hips' centre follows ``k C``
  times the source hips' centre; then one vertical shift puts the canonical feet on the
  ground (y = 0) the way the source's are: the 5th percentile over the clip of the lowest
  canonical foot joint is set to its rest height.

The output keeps the source's frame rate (callers resample) and name.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.bodyparts import BodyParts, body_parts, child_lists, longest_path, name_tokens
from motions_runtime.canonical import CANONICAL_JOINTS, canonical_skeleton, leg_length
from motions_runtime.errors import FormatError, SkeletonError, read_json_file
from motions_runtime.kinematics import _orthonormal, fk
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

#: Canonical joints that carry the ground contact (the lowest one is put on the floor).
FOOT_JOINTS: tuple[str, ...] = ("l_ankle", "r_ankle", "l_foot", "r_foot")
#: Joints a joint map needs at least (pelvis and both legs down to the ankle).
REQUIRED: tuple[str, ...] = ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")

# Canonical fractions of the pelvis -> spine3 path at spine1 and spine2 (for spine mapping).
_SPINE_FRACTIONS = (0.37, 0.81)


# --------------------------------------------------------------------------- joint maps
def _coincident(pos: np.ndarray, a: int, b: int, scale: float) -> bool:
    return float(np.linalg.norm(pos[a] - pos[b])) < 1e-3 * scale


def _is_knee(name: str) -> bool:
    t = name_tokens(name)
    if any(w in t for w in ("up", "upper", "thigh", "upleg", "upperleg", "hip", "femur")):
        return False
    return any(w in tok for tok in t for w in ("knee", "shin", "calf", "lowerleg", "tibia")) or "leg" in t


def _is_elbow(name: str) -> bool:
    t = name_tokens(name)
    if any(w in tok for tok in t for w in ("elbow", "forearm", "lowerarm", "ulna", "radius")):
        return True
    return "arm" in t and ("fore" in t or "lower" in t)


def _next_apart(path: list[int], k: int, pos: np.ndarray, scale: float) -> int | None:
    """The first joint after ``path[k]`` that does not sit on top of it."""
    for j in path[k + 1:]:
        if not _coincident(pos, path[k], j, scale):
            return j
    return None


def _limb_path(sk: Skeleton, parts: BodyParts, group: str, pos: np.ndarray) -> list[int]:
    idx = parts.groups[group]
    if not idx:
        return []
    mask = np.zeros(len(sk), dtype=bool)
    mask[list(idx)] = True
    tops = [i for i in idx if sk.parents[i] < 0 or not mask[sk.parents[i]]]
    ch = child_lists(sk.parents, mask)
    paths = [longest_path(ch, pos, t) for t in tops]
    return max(paths, key=len)


def _ancestors(sk: Skeleton, i: int) -> list[int]:
    out = []
    while i >= 0:
        out.append(i)
        i = int(sk.parents[i])
    return out  # i, parent, ..., root


def _lca(sk: Skeleton, joints: list[int]) -> int | None:
    common = None
    for j in joints:
        a = _ancestors(sk, j)
        common = a if common is None else [x for x in common if x in set(a)]
    return common[0] if common else None


def auto_joint_map(skeleton: Skeleton, parts: BodyParts | None = None) -> dict[str, str]:
    """Canonical joint name -> source joint name, from the body parts and joint names.

    Legs: the knee is the leg joint named knee/shin/calf/"Leg" (not "UpLeg"/thigh); the
    hip is the joint above it, the ankle the one below, the foot (toe) the next one apart
    from the ankle. Arms: the elbow is the joint named elbow/forearm/"ForeArm"; above it
    the shoulder (upper arm) and, when the arm has one, the collar (clavicle); below it the
    wrist and the hand. Without those words the chain is mapped by position. Torso: the
    pelvis is the lowest common ancestor of the limbs, spine3 the joint the arms hang from,
    spine1/spine2 the joints between them closest to the canonical proportions of that
    path; neck and head follow the torso chain above spine3 (the head is a joint named
    "head" or the first one that branches into face joints). Works for CMU, Boxing,
    DeepMimic, BCN, the 0 A.D. biped and Mixamo-like names; raises ``SkeletonError`` when
    the legs cannot be found.
    """
    sk = skeleton
    parts = parts or body_parts(sk)
    pos, _ = sk.rest_global()
    scale = max(float(np.ptp(pos[:, 1])), float(np.ptp(pos, axis=0).max()), 1e-9)
    m = _map_limbs(sk, parts, pos, scale)
    if not all(f"{s}_{j}" in m for s in "lr" for j in ("hip", "knee", "ankle")):
        raise SkeletonError(
            f"auto_joint_map: cannot find both legs (hip, knee, ankle) in {list(sk.names)}; "
            "pass a joint map (load_joint_map)")

    limb_tops = [m[k] for k in ("l_hip", "r_hip", "l_shoulder", "r_shoulder") if k in m]
    tops = [m.get(f"{s}_collar", m.get(f"{s}_shoulder")) for s in "lr"]
    pelvis = _lca(sk, [sk.parents[m["l_hip"]], sk.parents[m["r_hip"]]] + [sk.parents[t] for t in tops if t is not None])
    if pelvis is None or pelvis < 0:
        pelvis = _lca(sk, limb_tops) or 0
    m["pelvis"] = pelvis
    if all(t is not None for t in tops):
        chest = _lca(sk, [int(sk.parents[t]) for t in tops])
        if chest is not None and chest != pelvis and pelvis in _ancestors(sk, chest):
            _map_torso(sk, parts, pos, scale, m, chest)
    return {k: sk.names[v] for k, v in sorted(m.items(), key=lambda kv: CANONICAL_JOINTS.index(kv[0]))}


def _map_limbs(sk: Skeleton, parts: BodyParts, pos: np.ndarray, scale: float) -> dict[str, int]:
    """The legs' and arms' canonical joints (``auto_joint_map``): canonical name -> joint
    index; ``pos`` (J, 3) rest positions, ``scale`` the rest pose's size."""
    m: dict[str, int] = {}
    for side, s in (("left", "l"), ("right", "r")):
        leg = _limb_path(sk, parts, f"{side}_leg", pos)
        if leg:
            k = next((i for i, j in enumerate(leg) if _is_knee(sk.names[j]) and i > 0), None)
            if k is None:
                apart = [j for i, j in enumerate(leg) if sk.parents[j] < 0 or not _coincident(pos, j, sk.parents[j], scale)]
                k = leg.index(apart[1]) if len(apart) >= 2 else None
            if k is not None and k + 1 < len(leg):
                m[f"{s}_hip"], m[f"{s}_knee"], m[f"{s}_ankle"] = leg[k - 1], leg[k], leg[k + 1]
                toe = _next_apart(leg, k + 1, pos, scale)
                if toe is not None:
                    m[f"{s}_foot"] = toe
        arm = _limb_path(sk, parts, f"{side}_arm", pos)
        if arm:
            k = next((i for i, j in enumerate(arm) if _is_elbow(sk.names[j]) and i > 0), None)
            if k is None and len(arm) >= 3:
                k = 2 if len(arm) >= 4 else 1
            if k is not None:
                m[f"{s}_shoulder"], m[f"{s}_elbow"] = arm[k - 1], arm[k]
                if k >= 2:
                    m[f"{s}_collar"] = arm[k - 2]
                if k + 1 < len(arm):
                    m[f"{s}_wrist"] = arm[k + 1]
                    hand = _next_apart(arm, k + 1, pos, scale)
                    if hand is not None:
                        m[f"{s}_hand"] = hand
    return m


def _map_torso(sk: Skeleton, parts: BodyParts, pos: np.ndarray, scale: float, m: dict[str, int], chest: int) -> None:
    """Add spine1..3, neck and head to ``m`` (``auto_joint_map``), ``chest`` being the joint
    the arms hang from and ``m["pelvis"]`` one of its ancestors."""
    pelvis = m["pelvis"]
    m["spine3"] = chest
    chain = _ancestors(sk, chest)[::-1]
    chain = chain[chain.index(pelvis):]  # pelvis ... chest
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos[chain], axis=0), axis=1))])
    total = max(cum[-1], 1e-9)
    inter = [(j, cum[i] / total) for i, j in enumerate(chain[1:-1], start=1)
             if not _coincident(pos, j, chain[i - 1], scale)]
    if len(inter) == 1:
        j, f = inter[0]
        key = "spine1" if abs(f - _SPINE_FRACTIONS[0]) <= abs(f - _SPINE_FRACTIONS[1]) else "spine2"
        m[key] = j
    elif len(inter) >= 2:
        best = None
        for a in range(len(inter)):
            for b in range(a + 1, len(inter)):
                cost = abs(inter[a][1] - _SPINE_FRACTIONS[0]) + abs(inter[b][1] - _SPINE_FRACTIONS[1])
                if best is None or cost < best[0]:
                    best = (cost, a, b)
        m["spine1"], m["spine2"] = inter[best[1]][0], inter[best[2]][0]
    # neck and head: the torso chain above the chest.
    torso = np.zeros(len(sk), dtype=bool)
    torso[list(parts.groups["torso"])] = True
    ch = child_lists(sk.parents, torso)
    above = ch[chest]
    if above:
        # the chain reaching highest along the body's up direction
        up_axis = _unit(pos[chest] - 0.5 * (pos[m["l_hip"]] + pos[m["r_hip"]]))
        neck_chains = [longest_path(ch, pos, c) for c in above]
        path = max(neck_chains, key=lambda p: float(pos[p[-1]] @ up_axis))
        m["neck"] = path[0]
        head = next((j for j in path if "head" in name_tokens(sk.names[j])), None)
        if head is None:
            head = next((j for j in path[1:] if len(ch[j]) >= 2), None)
        if head is None and len(path) >= 2:
            head = path[-1]
        if head is not None and head != path[0]:
            m["head"] = head


def load_joint_map(path: str | os.PathLike) -> dict[str, str]:
    """Read a JSON joint map ``{"pelvis": "Hips", "l_hip": "LeftUpLeg", ...}`` (canonical
    name -> source name). Raises ``FormatError`` naming the file for bad JSON, a non-object,
    non-string values or unknown canonical names."""
    path = Path(path)
    data = read_json_file(path, "joint map")
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise FormatError(path, "a joint map must be a JSON object {canonical joint: source joint}")
    bad = sorted(set(data) - set(CANONICAL_JOINTS))
    if bad:
        raise FormatError(path, f"unknown canonical joints {bad}; they are {list(CANONICAL_JOINTS)}")
    return dict(data)


def _check_map(sk: Skeleton, joint_map: dict[str, str]) -> dict[int, int]:
    bad = sorted(set(joint_map) - set(CANONICAL_JOINTS))
    if bad:
        raise SkeletonError(f"joint map names unknown canonical joints {bad}")
    missing = [v for v in joint_map.values() if v not in sk]
    if missing:
        raise SkeletonError(f"joint map names source joints the skeleton lacks: {missing}")
    need = [k for k in REQUIRED if k not in joint_map]
    if need:
        raise SkeletonError(f"joint map lacks {need} (needed for the root and the leg length)")
    vals = list(joint_map.values())
    dup = sorted({v for v in vals if vals.count(v) > 1})
    if dup:
        raise SkeletonError(f"joint map uses source joints twice: {dup}")
    return {CANONICAL_JOINTS.index(k): sk.index(v) for k, v in joint_map.items()}


# --------------------------------------------------------------------------- geometry
_AXES = np.concatenate([np.eye(3), -np.eye(3)])


def _snap(v: np.ndarray, max_deg: float | None) -> np.ndarray:
    v = v / max(np.linalg.norm(v), 1e-12)
    a = _AXES[np.argmax(_AXES @ v)]
    if max_deg is None or np.dot(a, v) >= np.cos(np.deg2rad(max_deg)):
        return a
    return v


def rest_facing(skeleton: Skeleton, joint_map: dict[str, str] | None = None, *,
                up: np.ndarray | None = None) -> np.ndarray:
    """Rotation (3, 3) taking the source's world vectors to canonical axes: its rows are
    the source character's left, up and forward directions (in world coordinates, i.e.
    after ``Skeleton.base``), found from the rest pose. Up is ``up`` (a unit world vector,
    e.g. ``plausibility.HumanReading.up``, measured in the motion) or else the world axis
    nearest to the hips -> chest (or neck / head) direction; left is the right -> left hip
    direction plus the right -> left shoulder one, made horizontal (snapped to a world
    axis when within 10 degrees); forward = left x up."""
    sk = skeleton
    jm = joint_map if joint_map is not None else auto_joint_map(sk)
    pos, _ = sk.rest_global()

    def p(name: str) -> np.ndarray:
        return pos[sk.index(jm[name])]

    hips = 0.5 * (p("l_hip") + p("r_hip"))
    top = next((n for n in ("spine3", "neck", "head", "spine2", "spine1") if n in jm), None)
    if up is not None:
        up = _unit(np.asarray(up, np.float64))
    elif top is not None and np.linalg.norm(p(top) - hips) > 1e-9:
        up = _snap(p(top) - hips, None)
    else:  # legs only: up is opposite the hips -> ankles direction
        up = _snap(hips - 0.5 * (p("l_ankle") + p("r_ankle")), None)
    lat = p("l_hip") - p("r_hip")
    lat = lat / max(np.linalg.norm(lat), 1e-12)
    for a, b in (("l_shoulder", "r_shoulder"), ("l_collar", "r_collar")):
        if a in jm and b in jm:
            d = p(a) - p(b)
            lat = lat + d / max(np.linalg.norm(d), 1e-12)
            break
    lat = lat - np.dot(lat, up) * up
    if np.linalg.norm(lat) < 1e-9:
        raise SkeletonError("rest_facing: the left and right hips coincide in the rest pose")
    left = _snap(lat, 10.0)
    left = left - np.dot(left, up) * up
    left /= np.linalg.norm(left)
    fwd = np.cross(left, up)
    return np.stack([left, up, fwd])


def limb_facing(skeleton: Skeleton, joint_map: dict[str, str] | None = None) -> np.ndarray:
    """:func:`rest_facing` of the map's *limbs* (torso joints left out), so up is opposite
    the hips -> ankles direction: for bipeds the same as ``rest_facing``, for a quadruped
    it does not call the horizontal spine "up". Rows left, up, forward (world -> canonical)."""
    jm = joint_map if joint_map is not None else auto_joint_map(skeleton)
    torso = {"pelvis", "spine1", "spine2", "spine3", "neck", "head"}
    return rest_facing(skeleton, {k: v for k, v in jm.items() if k not in torso})


def source_leg_length(skeleton: Skeleton, joint_map: dict[str, str]) -> float:
    """Mean hip -> knee -> ankle length of the source's two legs in its rest pose, in world
    units (file units times any scale in ``base``)."""
    pos, _ = skeleton.rest_global()
    total = 0.0
    for s in "lr":
        a, b, c = (pos[skeleton.index(joint_map[f"{s}_{j}"])] for j in ("hip", "knee", "ankle"))
        total += float(np.linalg.norm(b - a) + np.linalg.norm(c - b))
    return total / 2.0


def _kabsch(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rotations (F, 3, 3) taking unit vectors ``v`` (N, 3) onto ``w`` (F, N, 3) in the
    least-squares sense."""
    h = np.einsum("fni,nj->fij", w, v)  # sum_n w_n v_n^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def retarget_to_canonical(motion: Motion, joint_map: dict[str, str] | None = None, *,
                          source: str | os.PathLike | None = None, human_check: bool = True) -> Motion:
    """Copy a human motion onto ``canonical_skeleton()`` (see the module doc for the
    method). ``joint_map`` is canonical name -> source name (default ``auto_joint_map``);
    ``source`` names the file in messages.

    The motion is first checked as a human motion (``plausibility.prepare_human_motion``):
    up is measured, a rest pose that is not an upright body (the Bandai-Namco files rest
    along +X) is replaced by the motion's most upright frame, and what cannot be told
    (no legs, no upright pose anywhere: a quadruped) raises ``ImplausibleMotionError``.
    ``human_check=False`` skips that check and takes up from the rest pose: for a body
    that is knowingly not human (the evaluation maps a bird's clip into the canonical space
    to measure every method the same way), never for a user's human motion.

    Returns a ``Motion`` on the canonical skeleton at the source's fps: ``local_rot``
    (F, 24, 4), ``root_pos`` (F, 3) in metres, Y-up, the body facing +Z where the source
    faces in its (upright) rest pose, feet on y = 0.
    """
    from motions_runtime.plausibility import prepare_human_motion

    if joint_map is not None:
        _check_map(motion.skeleton, joint_map)  # a bad map is named before anything is measured on it
    if human_check:
        motion, jm, reading = prepare_human_motion(motion, joint_map, source=source)
        up = reading.up
    else:
        jm, up = (dict(joint_map) if joint_map is not None else auto_joint_map(motion.skeleton)), None
    sk = motion.skeleton
    cmap = _check_map(sk, jm)
    can = canonical_skeleton()
    cpos0, _ = can.rest_global()
    c_mat = rest_facing(sk, jm, up=up)
    cq = rot.r_to_q(c_mat)
    spos0, sq0 = sk.rest_global()
    spos, sq = motion.fk()  # (F, J, 3), (F, J, 4) world
    f = motion.num_frames
    scale = max(float(np.ptp(spos0, axis=0).max()), 1e-9)

    # Canonical children lists; targets = nearest mapped descendants, one per branch,
    # skipping those whose source joint sits on top of this joint's source joint.
    cch = [can.children(i) for i in range(len(can))]

    def targets(c: int) -> list[int]:
        out, stack = [], list(cch[c])
        while stack:
            k = stack.pop(0)
            if k in cmap and not _coincident(spos0, cmap[k], cmap[c], scale):
                out.append(k)
            else:
                stack.extend(cch[k])
        return out

    g = np.zeros((f, len(can), 4))  # canonical global rotations
    s_rest: dict[int, np.ndarray] = {}
    for c in range(len(can)):
        p = can.parents[c]
        if c not in cmap:
            g[:, c] = g[:, p] if p >= 0 else rot.q_identity((f,))
            continue
        s = cmap[c]
        a_t = rot.q_mul(cq, sq[:, s])
        a_0 = rot.q_mul(cq, sq0[s])
        d_t = rot.q_mul(a_t, rot.q_conj(a_0))  # (F, 4) rotation away from the rest pose
        tg = targets(c)
        v = _unit(np.array([cpos0[k] - cpos0[c] for k in tg])) if tg else np.zeros((0, 3))
        w0 = _unit(np.array([(spos0[cmap[k]] - spos0[s]) @ c_mat.T for k in tg])) if tg else np.zeros((0, 3))
        wt = _unit(np.stack([(spos[:, cmap[k]] - spos[:, s]) @ c_mat.T for k in tg], axis=1)) if tg else None
        if len(tg) >= 2 and np.linalg.svd(v, compute_uv=False)[1] > 0.1:
            s_rest[c] = rot.r_to_q(_kabsch(v, w0[None])[0])
            g[:, c] = rot.r_to_q(_kabsch(v, wt))
        elif tg:
            vv, ww0 = _unit(v.mean(0)), _unit(w0.mean(0))
            s_rest[c] = rot.q_between(vv, ww0)
            b = rot.q_mul(d_t, s_rest[c])
            pred = rot.q_rotate(b, np.broadcast_to(vv, (f, 3)))
            g[:, c] = rot.q_mul(rot.q_between(pred, _unit(wt.mean(1))), b)
        else:
            anc = p
            while anc >= 0 and anc not in s_rest:
                anc = can.parents[anc]
            s_rest[c] = s_rest[anc] if anc >= 0 else rot.q_identity()
            g[:, c] = rot.q_mul(d_t, s_rest[c])
    local = np.zeros_like(g)
    for c in range(len(can)):
        p = can.parents[c]
        local[:, c] = g[:, c] if p < 0 else rot.q_mul(rot.q_conj(g[:, p]), g[:, c])
    local = rot.q_continuous(rot.q_normalize(local), axis=0)

    # Root: the canonical hips' centre follows the scaled source hips' centre.
    k = leg_length(can) / max(source_leg_length(sk, jm), 1e-12)
    src_hips = 0.5 * (spos[:, sk.index(jm["l_hip"])] + spos[:, sk.index(jm["r_hip"])])
    can_hip_off = 0.5 * (can.offsets[can.index("l_hip")] + can.offsets[can.index("r_hip")])
    root = k * (src_hips @ c_mat.T) - rot.q_rotate(g[:, 0], np.broadcast_to(can_hip_off, (f, 3)))
    out = Motion(can, local, root, motion.fps, motion.name)
    cpos = out.positions()
    feet = [can.index(n) for n in FOOT_JOINTS]
    low = cpos[:, feet, 1].min(axis=1)
    rest_low = cpos0[feet, 1].min()
    shift = rest_low - float(np.percentile(low, 5))
    root = root + np.array([0.0, shift, 0.0])
    log.debug("retarget %s: scale %.4g, facing rows %s, ground shift %.3g m", motion.name, k, c_mat.round(3).tolist(), shift)
    return out.replace(root_pos=root)


# --------------------------------------------------------------------------- inverse
#: Bones whose canonical clip-mean direction lies within this angle of the target's rest
#: bone copy the canonical direction as is; others are re-aimed about the target's rest.
ABSOLUTE_MAX_DEG = 45.0


def _heading(q: np.ndarray) -> np.ndarray:
    """Yaw-only quaternions (F, 4) about +Y of canonical global rotations ``q`` (F, 4)."""
    fwd = rot.q_rotate(q, np.broadcast_to(np.array([0.0, 0.0, 1.0]), q.shape[:-1] + (3,)))
    yaw = np.arctan2(fwd[..., 0], fwd[..., 2])
    return rot.axis_angle_q(np.array([0.0, 1.0, 0.0]), yaw)


def retarget_from_canonical(motion: Motion, skeleton: Skeleton, joint_map: dict[str, str] | None = None, *,
                            rest_motion: Motion | None = None) -> Motion:
    """Copy a canonical motion (``canonical_skeleton()``) onto any character ``skeleton``:
    the inverse of ``retarget_to_canonical`` (bone-direction matching, mirrored).

    ``joint_map`` is canonical name -> target joint name (default ``auto_joint_map``;
    raises ``SkeletonError`` when none can be built). ``rest_motion``: a motion on
    ``skeleton`` whose first frame replaces the skeleton's rest pose as the reference
    (for rigs whose bind pose is not a standing pose); default the skeleton's rest.

    Method, with ``F`` the target facing (rows left, up, forward; ``F^T`` takes canonical
    vectors to target world) and canonical rest rotations identity, so the canonical
    global rotation ``G_c(t)`` is the joint's rotation away from its rest:

    * **Facing.** ``F = rest_facing`` of the map's *limbs* (torso joints left out), so up
      is opposite the hips -> ankles direction; for bipeds this equals ``rest_facing`` of
      the whole map, for a quadruped it avoids calling the horizontal spine "up".
    * **Targets.** A mapped target joint ``j`` (canonical ``c``) aims its rest bones
      towards the nearest mapped joints below it (one per branch, skipping those on top
      of ``j``) along the canonical bones ``u_k(t)`` (FK positions, ``c -> c_k``). Per
      bone, if the clip-mean of ``u_k`` (yaw removed with the pelvis heading ``Y(t)``) lies
      within ``ABSOLUTE_MAX_DEG`` of ``F w_k0`` (the target's rest bone), the bone copies
      the canonical direction as is (humans, including A-pose vs T-pose rests: the clip,
      not the T-pose, says where the arms hang); otherwise it is an anatomical analogue
      with another rest direction (a hoof's cannon bone vs a human foot, a quadruped's
      spine) and is re-aimed by the constant ``S_k`` taking that mean onto ``F w_k0``:
      ``w_k(t) = F^T Y S_k Y^-1 u_k(t)``, so it moves about its own rest.
    * **Rotations.** Two or more non-parallel targets (pelvis: hips + spine): ``G_j(t)`` is
      the Kabsch rotation taking the local rest bones ``Q0_j^-1 w_k0`` onto ``w_k(t)``. One
      target: ``G_j = swing(B -> w(t)) B`` with ``B = F^T Y S Y^-1 G_c(t) F R_j`` and
      ``R_j = between(w_k0, F^T u_k0) Q0_j`` (the target's rest turned onto the canonical
      rest bone), so the bone points exactly along ``w(t)`` and its twist is the canonical
      joint's. A mapped joint with no target (ankle without toe, head, hands) carries the
      canonical rotation relative to its nearest mapped ancestor ``a``:
      ``G_j = G_a(t) Q0_a^-1 F^T (G_ca^-1 G_c)(t) F Q0_j``. Unmapped joints (tails, ears,
      wings, props, joints above the pelvis) keep their rest local rotation.
      Local rotations are ``G_parent^-1 G_j`` (they include the rest rotations).
    * **Root.** Joint 0's translation is its rest translation plus
      ``k F^T (root(t) - root_rest)`` (in the file frame under ``base``), with
      ``k = target leg length / canonical leg length``; then one vertical shift puts the
      5th percentile over the clip of the lowest mapped foot (``FOOT_JOINTS``) at its rest
      height. When mapped joints hang from a second root (Wuson's front half is one), which
      keeps its rest offset since a ``Motion`` translates joint 0 only, the root stays at
      rest instead (in place, no ground shift), with a warning.

    Returns a ``Motion`` on ``skeleton`` with the canonical motion's frame count, fps and
    name; ``local_rot`` (F, J, 4) unit and continuous, ``root_pos`` (F, 3) in file units.
    """
    can = canonical_skeleton()
    if tuple(motion.skeleton.names) != tuple(can.names):
        raise SkeletonError(f"retarget_from_canonical: the motion {motion.name!r} is not on the canonical "
                            f"skeleton (joints {list(motion.skeleton.names)[:5]}...)")
    sk = skeleton
    jm = dict(joint_map) if joint_map is not None else auto_joint_map(sk)
    cmap = _check_map(sk, jm)  # canonical index -> target index
    fr = _from_canonical_frames(motion, sk, jm, cmap, rest_motion)
    g, reaimed = _target_globals(fr)
    local = np.zeros_like(g)
    for j in range(len(sk)):
        p = int(sk.parents[j])
        g_par = g[:, p] if p >= 0 else np.broadcast_to(fr.base_q, (motion.num_frames, 4))
        local[:, j] = rot.q_mul(rot.q_conj(g_par), g[:, j])
    local = rot.q_continuous(rot.q_normalize(local), axis=0)
    root, k, shift = _target_root(motion, fr, jm, cmap, local)
    if shift is not None:
        log.debug("retarget %s -> %d joints: scale %.4g, re-aimed bones %s, ground shift %.3g", motion.name, len(sk),
                  k, reaimed, shift)
    return Motion(sk, local, root, motion.fps, motion.name)


@dataclass(frozen=True, eq=False)
class _Frames:
    """What the steps of ``retarget_from_canonical`` share: the target at its reference
    pose and the canonical clip, in world space (names as in its docstring)."""

    sk: Skeleton
    inv: dict[int, int]      # target joint index -> canonical joint index
    c_mat: np.ndarray        # (3, 3) F: target world -> canonical axes (rows left, up, forward)
    fq: np.ndarray           # (4,) F as a quaternion
    base_q: np.ndarray       # (4,) rotation of ``sk.base``
    rest_local: np.ndarray   # (J, 4) reference local rotations
    rest_root: np.ndarray    # (3,) reference root translation
    tpos0: np.ndarray        # (J, 3) reference world positions
    tq0: np.ndarray          # (J, 4) reference world rotations
    scale: float             # size of the reference pose (largest extent)
    cpos0: np.ndarray        # (24, 3) canonical rest positions
    cpos: np.ndarray         # (F, 24, 3) canonical world positions
    cq: np.ndarray           # (F, 24, 4) canonical world rotations
    yaw: np.ndarray          # (F, 4) canonical pelvis heading

    def to_target(self, q: np.ndarray) -> np.ndarray:
        """``F^T q F``: a canonical-frame rotation in target world."""
        return rot.q_mul(rot.q_conj(self.fq), rot.q_mul(q, self.fq))


def _from_canonical_frames(motion: Motion, sk: Skeleton, jm: dict[str, str], cmap: dict[int, int],
                           rest_motion: Motion | None) -> _Frames:
    """The target's facing and reference pose (``rest_motion``'s first frame, else the
    rest) and the canonical clip's FK, for ``retarget_from_canonical``."""
    c_mat = limb_facing(sk, jm)
    if rest_motion is not None:
        if tuple(rest_motion.skeleton.names) != tuple(sk.names):
            raise SkeletonError("retarget_from_canonical: rest_motion is not on the target skeleton")
        rest_local, rest_root = rest_motion.local_rot[0], rest_motion.root_pos[0]
    else:
        rest_local, rest_root = sk.rest_rot, sk.offsets[0]
    tpos0, tq0 = (a[0] for a in fk(sk, rest_local[None], rest_root[None]))
    cpos0, _ = canonical_skeleton().rest_global()
    cpos, cq = motion.fk()  # (F, 24, 3), (F, 24, 4) canonical world
    return _Frames(
        sk=sk, inv={t: c for c, t in cmap.items()}, c_mat=c_mat, fq=rot.r_to_q(c_mat),
        base_q=rot.r_to_q(_orthonormal(sk.base[:3, :3])), rest_local=rest_local, rest_root=rest_root,
        tpos0=tpos0, tq0=tq0, scale=max(float(np.ptp(tpos0, axis=0).max()), 1e-9), cpos0=cpos0, cpos=cpos, cq=cq,
        yaw=_heading(cq[:, 0]),
    )


def _aim_targets(fr: _Frames, j: int) -> list[int]:
    """The nearest mapped joints below target joint ``j``, one per branch, skipping those
    on top of ``j``: the joints its rest bones aim at."""
    out, stack = [], list(fr.sk.children(j))
    while stack:
        k = stack.pop(0)
        if k in fr.inv and not _coincident(fr.tpos0, k, j, fr.scale):
            out.append(k)
        else:
            stack.extend(fr.sk.children(k))
    return out


def _target_globals(fr: _Frames) -> tuple[np.ndarray, list[str]]:
    """(F, J, 4) global rotation of every target joint (``retarget_from_canonical``,
    "Rotations"), and the re-aimed bones as ``"joint->child"`` names."""
    sk, inv, tq0 = fr.sk, fr.inv, fr.tq0
    f = fr.cq.shape[0]
    g = np.zeros((f, len(sk), 4))  # target global rotations
    reaimed: list[str] = []
    for j in range(len(sk)):
        p = int(sk.parents[j])
        g_par = g[:, p] if p >= 0 else np.broadcast_to(fr.base_q, (f, 4))
        if j not in inv:
            g[:, j] = rot.q_mul(g_par, fr.rest_local[j])
            continue
        c = inv[j]
        tg = _aim_targets(fr, j)
        if not tg:
            a = p
            while a >= 0 and a not in inv:
                a = int(sk.parents[a])
            if a < 0:
                g[:, j] = rot.q_mul(g_par, fr.rest_local[j])
                continue
            rel = fr.to_target(rot.q_mul(rot.q_conj(fr.cq[:, inv[a]]), fr.cq[:, c]))  # (F, 4)
            g[:, j] = rot.q_mul(rot.q_mul(g[:, a], rot.q_conj(tq0[a])), rot.q_mul(rel, tq0[j]))
            continue
        g[:, j], names = _aimed_global(fr, j, c, tg)
        reaimed += names
    return g, reaimed


def _aimed_global(fr: _Frames, j: int, c: int, tg: list[int]) -> tuple[np.ndarray, list[str]]:
    """(F, 4) global rotation of target joint ``j`` (canonical ``c``) whose rest bones aim at
    the joints ``tg``: Kabsch over two or more non-parallel bones, else swing plus the
    canonical twist; and the names of its re-aimed bones."""
    sk, tq0, c_mat = fr.sk, fr.tq0, fr.c_mat
    f = fr.cq.shape[0]
    yaw = fr.yaw
    max_cos = np.cos(np.deg2rad(ABSOLUTE_MAX_DEG))
    cks = [fr.inv[k] for k in tg]
    u_t = _unit(fr.cpos[:, cks] - fr.cpos[:, c][:, None])  # (F, N, 3) canonical bones
    u_0 = _unit(fr.cpos0[cks] - fr.cpos0[c])  # (N, 3)
    w_0 = _unit(fr.tpos0[tg] - fr.tpos0[j])  # (N, 3) target rest bones, world
    fw_0 = w_0 @ c_mat.T  # (N, 3) in canonical axes
    u_y = rot.q_rotate(rot.q_conj(yaw)[:, None], u_t)  # heading removed
    mean = u_y.mean(axis=0)
    ok = np.linalg.norm(mean, axis=-1) > 1e-6
    mean = np.where(ok[:, None], _unit(mean), u_0)
    s_k = np.where((np.sum(mean * fw_0, -1) >= max_cos)[:, None], rot.q_identity((len(tg),)),
                   rot.q_between(mean, fw_0))  # (N, 4)
    reaimed = [f"{sk.names[j]}->{sk.names[k]}" for k, q in zip(tg, s_k) if q[3] < 1.0 - 1e-12]
    ys = rot.q_mul(yaw[:, None], rot.q_mul(s_k[None], rot.q_conj(yaw)[:, None]))  # (F, N, 4)
    w_t = rot.q_rotate(rot.q_mul(rot.q_conj(fr.fq), ys), u_t)  # (F, N, 3) desired, target world
    v_loc = rot.q_rotate(rot.q_conj(tq0[j]), w_0)  # (N, 3) rest bones, joint frame
    if len(tg) >= 2 and np.linalg.svd(v_loc, compute_uv=False)[1] > 0.1:
        return rot.r_to_q(_kabsch(v_loc, w_t)), reaimed
    v, w = _unit(v_loc.mean(0)), _unit(w_t.mean(1))  # (3,), (F, 3)
    r_j = rot.q_mul(rot.q_between(_unit(w_0.mean(0)), _unit(u_0.mean(0)) @ c_mat), tq0[j])
    b = rot.q_mul(fr.to_target(rot.q_mul(ys[:, 0], fr.cq[:, c])), r_j)  # (F, 4)
    pred = rot.q_rotate(b, np.broadcast_to(v, (f, 3)))
    return rot.q_mul(rot.q_between(pred, w), b), reaimed


def _target_root(motion: Motion, fr: _Frames, jm: dict[str, str], cmap: dict[int, int], local: np.ndarray
                 ) -> tuple[np.ndarray, float, float | None]:
    """(F, 3) root translation of the target (``retarget_from_canonical``, "Root"), the leg
    scale ``k`` and the ground shift (None when the root stays at rest: mapped joints hang
    from a second root)."""
    sk, c_mat, rest_root, f = fr.sk, fr.c_mat, fr.rest_root, motion.num_frames
    can = canonical_skeleton()
    # Root: the rest translation plus the scaled canonical root displacement.
    k = source_leg_length(sk, jm) / max(leg_length(can), 1e-12)
    lin_inv = np.linalg.inv(sk.base[:3, :3])
    disp = k * ((motion.root_pos - can.offsets[0]) @ c_mat)  # (F, 3) target world
    root = rest_root + disp @ lin_inv.T
    # A second root carrying mapped joints (Wuson's front half) keeps its rest offset (a
    # Motion moves joint 0 only): moving joint 0 would tear the body, so stay in place.
    top = np.arange(len(sk))
    for j in range(len(sk)):
        if sk.parents[j] >= 0:
            top[j] = top[sk.parents[j]]
    detached = sorted({sk.names[top[j]] for j in fr.inv if top[j] != top[0]})
    if detached:
        log.warning("retarget %s: mapped joints hang from other roots %s; the root stays at rest (in place)",
                    motion.name, detached)
        return np.tile(rest_root, (f, 1)), k, None
    out = Motion(sk, local, root, motion.fps, motion.name)
    feet = [cmap[CANONICAL_JOINTS.index(n)] for n in FOOT_JOINTS if n in jm]
    up = c_mat[1]
    low = (out.positions()[:, feet] @ up).min(axis=1)
    rest_low = float((fr.tpos0[feet] @ up).min())
    shift = rest_low - float(np.percentile(low, 5))
    return root + (shift * up) @ lin_inv.T, k, shift
