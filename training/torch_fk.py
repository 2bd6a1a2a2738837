"""Differentiable forward kinematics in torch, mirroring ``motions_runtime.kinematics.fk``
for the network feature layout (6-D local rotations). Used by the reconstruction loss
(paper Eq. 4: joint positions and velocities)."""

from __future__ import annotations

import numpy as np
import torch

from motions_runtime.skeleton import Skeleton


def r6_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """6-D rotations (..., 6) to matrices (..., 3, 3) by Gram-Schmidt (Zhou et al. 2019);
    the two halves are the first two columns, as ``motions_runtime.rotations.r6_to_r``."""
    a, b = r6[..., :3], r6[..., 3:]
    c0 = torch.nn.functional.normalize(a, dim=-1, eps=1e-8)
    b = b - (c0 * b).sum(-1, keepdim=True) * c0
    c1 = torch.nn.functional.normalize(b, dim=-1, eps=1e-8)
    c2 = torch.cross(c0, c1, dim=-1)
    return torch.stack([c0, c1, c2], dim=-1)


class SkeletonFK(torch.nn.Module):
    """FK for one skeleton: ``forward(r6 (..., J, 6), root (..., 3)) -> positions (..., J, 3)``.

    Uses the skeleton's offsets and rest scales; ``base`` is left out (positions are in the
    skeleton's root space), which is what losses want."""

    def __init__(self, skeleton: Skeleton, length_unit: float = 1.0):
        super().__init__()
        self.parents = [int(p) for p in skeleton.parents]
        offs = np.asarray(skeleton.offsets, np.float32) / float(length_unit)
        self.register_buffer("offsets", torch.from_numpy(offs), persistent=False)
        self.register_buffer("scale", torch.from_numpy(np.asarray(skeleton.rest_scale, np.float32)), persistent=False)

    def forward(self, r6: torch.Tensor, root: torch.Tensor, joints: list[int] | None = None) -> torch.Tensor:
        """Positions (..., J, 3), or (..., len(joints), 3) of ``joints`` only (then only
        their ancestors are computed: the foot term needs 4 chains of a 49-joint horse)."""
        need = range(len(self.parents)) if joints is None else self.ancestors(joints)
        idx = torch.tensor(list(need))
        r = r6_to_matrix(r6[..., idx, :]) * self.scale[idx, None, :]  # (..., J', 3, 3) local linear maps
        pos: dict[int, torch.Tensor] = {}
        lin: dict[int, torch.Tensor] = {}
        for k, i in enumerate(need):
            p = self.parents[i]
            if p < 0:
                pos[i] = root if i == 0 else self.offsets[i].expand_as(root)
                lin[i] = r[..., k, :, :]
            else:
                pos[i] = pos[p] + (lin[p] @ self.offsets[i].unsqueeze(-1)).squeeze(-1)
                lin[i] = lin[p] @ r[..., k, :, :]
        return torch.stack([pos[i] for i in (need if joints is None else joints)], dim=-2)

    def ancestors(self, joints: list[int]) -> list[int]:
        """``joints`` and every joint above them, in ascending (parents-first) order."""
        out: set[int] = set()
        for j in joints:
            while j >= 0 and j not in out:
                out.add(j)
                j = self.parents[j]
        return sorted(out)
