"""Forward kinematics (numpy)."""

from __future__ import annotations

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
