"""Blender armature data ⇄ the runtime's ``Skeleton`` / ``Motion`` (numpy only, no ``bpy``).

Blender gives, per bone, its rest matrix in armature space (``Bone.matrix_local``, 4x4,
the bone's +Y along the bone) and, per frame, its posed matrix (``PoseBone.matrix``);
the runtime wants glTF-style nodes: a local rest rotation and offset per joint in the
parent joint's frame, ``base`` above the roots, Y-up. Two things differ:

- **axes**: Blender is Z-up, glTF Y-up. ``AXIS`` maps a Blender vector to glTF
  (x, y, z) → (x, z, -y), as Blender's glTF exporter does; the skeleton's root space is
  ``AXIS`` applied to armature space and ``base = AXIS @ object matrix @ AXIS⁻¹``.
- **joint frames**: a bone's frame need not be the node frame a bundle was trained in
  (Blender's glTF importer turns bones to point at their children, "Bone Dir"
  Temperance, the default). When a bundle fits, the skeleton takes the bundle's rest
  rotations (``frames``) and every bone gets a constant correction ``C_b`` (3x3) with
  ``bone rest frame = node rest frame @ C_b``; without one the node frames are the bone
  frames (``C_b = I``). Offsets always come from the armature's bone heads, so the rest
  pose in world is Blender's.

With node rotations ``q`` (local, xyzw) and rest rotations ``r``, Blender's pose basis of a
bone is ``C_b⁻¹ (r_b⁻¹ q_b) C_b`` in rotation; the functions below go through 4x4
matrices so that the root's translation and animated joint translations come along.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.errors import SkeletonError
from motions_runtime.kinematics import fk_matrices
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

__all__ = ["AXIS", "ArmatureRest", "Rig", "rig_from_armature", "motion_from_pose", "pose_basis"]

#: Blender (Z-up) → glTF (Y-up): (x, y, z) → (x, z, -y)
AXIS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_AXIS4 = np.eye(4)
_AXIS4[:3, :3] = AXIS
#: a joint translation further than this (in armature units) from its rest offset is animated
TRANSLATED_EPS = 1e-5


@dataclass(frozen=True)
class ArmatureRest:
    """What the add-on reads from a Blender armature at rest.

    Attributes:
        names: bone names (J,), any order.
        parents: parent bone name per bone (J,), None for a root.
        matrix_local: (J, 4, 4) ``Bone.matrix_local``: rest bone matrices in armature space.
        matrix_world: (4, 4) the armature object's world matrix.
    """

    names: tuple[str, ...]
    parents: tuple[str | None, ...]
    matrix_local: np.ndarray
    matrix_world: np.ndarray


@dataclass(frozen=True)
class Rig:
    """An armature matched to a runtime skeleton.

    Attributes:
        skeleton: the runtime skeleton (joints in ``order``'s order, root space = ``AXIS``
            applied to armature space).
        order: (J,) index into ``ArmatureRest.names`` of each skeleton joint.
        correction: (J, 3, 3) ``C_b``: node rest frame → bone rest frame.
        rest: the armature it came from.
    """

    skeleton: Skeleton
    order: np.ndarray
    correction: np.ndarray
    rest: ArmatureRest


def _topological(names: tuple[str, ...], parents: tuple[str | None, ...]) -> list[int]:
    """Bone indices, every parent before its children (siblings in the given order)."""
    index = {n: i for i, n in enumerate(names)}
    kids: dict[int | None, list[int]] = {}
    for i, p in enumerate(parents):
        if p is not None and p not in index:
            raise SkeletonError(f"bone {names[i]!r}: its parent {p!r} is not in the armature")
        kids.setdefault(None if p is None else index[p], []).append(i)
    out, todo = [], list(reversed(kids.get(None, [])))
    while todo:
        i = todo.pop()
        out.append(i)
        todo.extend(reversed(kids.get(i, [])))
    if len(out) != len(names):
        raise SkeletonError("the armature's bone parents form a cycle")
    return out


def rig_from_armature(rest: ArmatureRest, frames: Skeleton | None = None) -> Rig:
    """The runtime skeleton of an armature (module docstring).

    Args:
        rest: the armature at rest.
        frames: a skeleton with the same joint names and hierarchy (a bundle's,
            ``Manifest.build_skeleton``) whose joint order and rest rotations (node frames)
            to take; None: the bones' own order (parents first) and frames.

    Returns:
        the :class:`Rig`; its skeleton's offsets put every joint at its bone's head.
    """
    names, parents = tuple(rest.names), tuple(rest.parents)
    if len(set(names)) != len(names):
        raise SkeletonError("bone names must be unique")
    index = {n: i for i, n in enumerate(names)}
    if frames is not None:
        if sorted(frames.names) != sorted(names):
            raise SkeletonError("the frames' skeleton has other joints than the armature")
        order = [index[n] for n in frames.names]
    else:
        order = _topological(names, parents)
    pos_of = {b: k for k, b in enumerate(order)}
    par = np.array([-1 if parents[b] is None else pos_of[index[parents[b]]] for b in order], np.int64)
    m = np.asarray(rest.matrix_local, np.float64)[order]  # (J, 4, 4) armature space
    heads = m[:, :3, 3] @ AXIS.T  # (J, 3) root space
    bone_r = AXIS @ m[:, :3, :3]  # (J, 3, 3) bone rest frames in root space
    j = len(order)
    node_r = np.zeros((j, 3, 3))
    if frames is not None:
        if not np.array_equal(np.asarray(frames.parents), par):
            raise SkeletonError("the frames' skeleton has another hierarchy than the armature")
        fr = rot.q_to_r(frames.rest_rot)
        for i in range(j):
            node_r[i] = fr[i] if par[i] < 0 else node_r[par[i]] @ fr[i]
    else:
        node_r = bone_r / np.linalg.norm(bone_r, axis=1, keepdims=True)  # columns unit length
    offsets = np.zeros((j, 3))
    rest_r = np.zeros((j, 3, 3))
    for i in range(j):
        p = par[i]
        offsets[i] = heads[i] if p < 0 else node_r[p].T @ (heads[i] - heads[p])
        rest_r[i] = node_r[i] if p < 0 else node_r[p].T @ node_r[i]
    base = _AXIS4 @ np.asarray(rest.matrix_world, np.float64) @ _AXIS4.T
    sk = Skeleton(tuple(names[b] for b in order), par, offsets, rot.r_to_q(rest_r), base=base)
    correction = np.swapaxes(node_r, -1, -2) @ bone_r  # (J, 3, 3)
    return Rig(sk, np.asarray(order, np.int64), correction, rest)


def motion_from_pose(rig: Rig, pose: np.ndarray, fps: float, name: str = "") -> Motion:
    """A clip from posed bone matrices.

    Args:
        rig: :func:`rig_from_armature`.
        pose: (F, J, 4, 4) ``PoseBone.matrix`` per frame, in ``ArmatureRest.names`` order
            (armature space).
        fps: frames per second of the samples.

    Returns:
        the Motion on ``rig.skeleton``: local rotations in the skeleton's node frames,
        the root's head as ``root_pos``, and the joints whose local translation moves
        (more than ``TRANSLATED_EPS``) as ``translated``.
    """
    sk = rig.skeleton
    p = np.asarray(pose, np.float64)[:, rig.order]  # (F, J, 4, 4)
    heads = p[..., :3, 3] @ AXIS.T  # (F, J, 3) root space
    lin = AXIS @ p[..., :3, :3]
    lin = lin / np.linalg.norm(lin, axis=-2, keepdims=True)  # pose scale dropped
    node = lin @ np.swapaxes(rig.correction, -1, -2)  # (F, J, 3, 3) node frames, root space
    local = np.zeros_like(node)
    trans = np.zeros_like(heads)
    for i, par in enumerate(sk.parents):
        if par < 0:
            local[:, i], trans[:, i] = node[:, i], heads[:, i]
        else:
            inv = np.swapaxes(node[:, par], -1, -2)
            local[:, i] = inv @ node[:, i]
            trans[:, i] = (inv @ (heads[:, i] - heads[:, par])[..., None])[..., 0]
    moved = np.abs(trans - sk.offsets).max(axis=0).max(axis=-1) > TRANSLATED_EPS  # (J,)
    translated = tuple(int(i) for i in np.flatnonzero(moved) if i > 0)
    return Motion(sk, rot.r_to_q(local), trans[:, 0], fps, name=name, translated=translated,
                  joint_pos=trans[:, list(translated)] if translated else None)


def pose_basis(rig: Rig, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Blender's pose channels (``PoseBone.matrix_basis``) of a runtime clip.

    Args:
        rig: :func:`rig_from_armature`.
        motion: a clip on a skeleton with ``rig.skeleton``'s joint names (any order).

    Returns:
        ``rotation_quaternion`` (F, J, 4) **wxyz** (continuous over frames) and
        ``location`` (F, J, 3), armature units, per bone in ``ArmatureRest.names`` order.
    """
    sk = rig.skeleton
    if sorted(motion.skeleton.names) != sorted(sk.names):
        raise SkeletonError("the motion's joints are not the armature's")
    take = [motion.skeleton.index(n) for n in sk.names]
    local = motion.local_rot[:, take]
    lp = motion.local_translations()[:, take]  # (F, J, 3)
    g = fk_matrices(sk, local, motion.root_pos, world=False, local_pos=lp)  # (F, J, 4, 4) root space
    f, j = g.shape[:2]
    bone = np.zeros_like(g)  # posed bone matrices in armature space
    bone[..., :3, :3] = AXIS.T @ g[..., :3, :3] @ rig.correction
    bone[..., :3, 3] = g[..., :3, 3] @ AXIS  # AXIS.T applied
    bone[..., 3, 3] = 1.0
    m = np.asarray(rig.rest.matrix_local, np.float64)[rig.order]
    basis = np.zeros_like(bone)
    for i, par in enumerate(sk.parents):
        rest_local = m[i] if par < 0 else np.linalg.inv(m[par]) @ m[i]
        pose_local = bone[:, i] if par < 0 else np.linalg.inv(bone[:, par]) @ bone[:, i]
        basis[:, i] = np.linalg.inv(rest_local) @ pose_local
    q = rot.q_continuous(rot.r_to_q(basis[..., :3, :3]), axis=0)  # (F, J, 4) xyzw
    out_q = np.zeros((f, j, 4))
    out_l = np.zeros((f, j, 3))
    out_q[:, rig.order] = q[..., [3, 0, 1, 2]]
    out_l[:, rig.order] = basis[..., :3, 3]
    return out_q, out_l
