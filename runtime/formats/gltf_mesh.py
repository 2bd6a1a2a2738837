"""The skinned mesh of a glTF character, for drawing it (``motions_runtime.render``).

``read_skinned_mesh(path)`` returns the triangles of every mesh primitive that uses the
character's skin (the skin ``read_gltf`` chooses), their bind-pose vertex positions, the
skin weights with joint indices mapped onto ``read_gltf``'s skeleton order, one inverse
bind matrix per skeleton joint, and a base colour per triangle (``COLOR_0`` averaged over
the triangle's corners, else the material's ``baseColorFactor``, else a neutral grey;
textures are not read). glTF skinning (spec §3.7.3): a vertex ``v`` is drawn at
``sum_k w_k · G[j_k] · IBM[j_k] · v`` where ``G`` are the joints' world matrices; the mesh
node's own transform is ignored, as the spec says.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from motions_runtime.errors import FormatError
from motions_runtime.formats.gltf.container import _load, _Raw
from motions_runtime.formats.gltf.rig import _rig
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["SkinnedMesh", "read_skinned_mesh"]

DEFAULT_COLOUR = (0.72, 0.70, 0.66)
_TRIANGLES, _STRIP, _FAN = 4, 5, 6


@dataclass(frozen=True, eq=False)
class SkinnedMesh:
    """Triangles skinned to a skeleton.

    Attributes:
        skeleton: the skeleton of ``read_gltf`` (same joint order).
        positions: (V, 3) float64 bind-pose vertex positions (the skin's bind space).
        triangles: (T, 3) int64 vertex indices.
        joints: (V, K) int64 skeleton joint indices.
        weights: (V, K) float64 weights, each row summing to 1 (rows of zeros get joint 0).
        inverse_bind: (J, 4, 4) inverse bind matrix per skeleton joint.
        colours: (T, 3) float64 RGB in [0, 1] per triangle.
        winding: +1 when the triangles wind counter-clockwise seen from outside (their
            corner order agrees with the file's NORMALs on >= 95 % of them), -1 when they
            all wind the other way, 0 when it is unknown or mixed (draw both sides).
    """

    skeleton: Skeleton
    positions: np.ndarray
    triangles: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    inverse_bind: np.ndarray
    colours: np.ndarray
    winding: int = 0

    @property
    def num_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def skin(self, joint_world: np.ndarray) -> np.ndarray:
        """Posed vertex positions (..., V, 3) from joint world matrices (..., J, 4, 4)
        (``kinematics.fk_matrices``): linear-blend skinning."""
        s = (np.asarray(joint_world, np.float64) @ self.inverse_bind)[..., :3, :]  # (..., J, 3, 4)
        blend = 0.0
        for k in range(self.joints.shape[1]):  # K matrices per vertex, weighted
            w = self.weights[:, k]
            if np.any(w):
                blend = blend + w[:, None, None] * s[..., self.joints[:, k], :, :]  # (..., V, 3, 4)
        return np.einsum("...vab,vb->...va", blend[..., :3], self.positions) + blend[..., 3]


def _triangles(raw, prim: dict, n: int, where: str) -> np.ndarray | None:
    mode = int(prim.get("mode", _TRIANGLES))
    if "indices" in prim:
        idx = raw.accessor(prim["indices"], as_float=False).reshape(-1).astype(np.int64)
    else:
        idx = np.arange(n, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise raw.fail(f"{where}: indices out of range [0, {n})")
    if mode == _TRIANGLES:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if mode == _STRIP and len(idx) >= 3:
        k = np.arange(len(idx) - 2)
        tri = np.stack([idx[k], idx[k + 1], idx[k + 2]], axis=1)
        tri[1::2] = tri[1::2][:, [1, 0, 2]]
        return tri
    if mode == _FAN and len(idx) >= 3:
        k = np.arange(1, len(idx) - 1)
        return np.stack([np.full(len(k), idx[0]), idx[k], idx[k + 1]], axis=1)
    log.debug("%s: primitive mode %d has no triangles; skipped", where, mode)
    return None


def read_skinned_mesh(path: str | os.PathLike, *, skin: int | str | None = None) -> SkinnedMesh | None:
    """The triangles skinned to the character's skin (see the module docstring), or
    ``None`` when no mesh node uses that skin (a skeleton-only file).

    Raises:
        FormatError: malformed accessors, indices out of range, joint indices outside the
            skin, or a primitive without JOINTS_0 / WEIGHTS_0.
    """
    raw = _load(path)
    rig = _rig(raw, skin)
    nodes = raw.list("nodes")
    skin_doc = raw.list("skins")[rig.skin]
    skin_joints = skin_doc.get("joints") or []
    to_skel = np.array([rig.node_to_joint[int(n)] for n in skin_joints], np.int64)
    j = rig.skeleton.num_joints
    ibm = np.tile(np.eye(4), (j, 1, 1))
    if skin_doc.get("inverseBindMatrices") is not None:
        m = raw.accessor(skin_doc["inverseBindMatrices"])
        if m.shape != (len(skin_joints), 16):
            raise raw.fail(f"skin {rig.skin}: inverseBindMatrices is {m.shape}, expected ({len(skin_joints)}, 16)")
        ibm[to_skel] = m.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    materials = raw.list("materials")
    pos_l, tri_l, jnt_l, wgt_l, col_l, wind_l = [], [], [], [], [], []
    base = 0
    for mesh_index in sorted({nodes[n]["mesh"] for n in rig.skinned_nodes}):
        for pi, prim in enumerate(raw.list("meshes")[mesh_index].get("primitives") or []):
            where = f"mesh {mesh_index} primitive {pi}"
            att = prim.get("attributes") or {}
            if "POSITION" not in att:
                continue
            p = raw.accessor(att["POSITION"])
            if p.shape[1] != 3:
                raise raw.fail(f"{where}: POSITION must be VEC3")
            tri = _triangles(raw, prim, len(p), where)
            if tri is None or not len(tri):
                continue
            jj, ww = _joints_weights(raw, att, where, len(p), len(skin_joints))
            col = _face_colours(raw, prim, tri, materials)
            if "NORMAL" in att:
                nrm = raw.accessor(att["NORMAL"])
                if nrm.shape == p.shape:
                    face = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
                    agree = np.einsum("ta,ta->t", face, nrm[tri].sum(axis=1))
                    wind_l.append(agree)
            pos_l.append(p)
            tri_l.append(tri + base)
            jnt_l.append(to_skel[jj])
            wgt_l.append(ww)
            col_l.append(np.clip(col, 0.0, 1.0))
            base += len(p)
    if not tri_l:
        return None
    k = max(a.shape[1] for a in jnt_l)
    pad = lambda a: np.pad(a, ((0, 0), (0, k - a.shape[1])))  # noqa: E731
    weights = np.concatenate([pad(w) for w in wgt_l]).astype(np.float64)
    weights = np.clip(weights, 0.0, None)
    total = weights.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0
    weights[empty, 0] = 1.0
    total[empty] = 1.0
    winding = 0
    if len(wind_l) == len(tri_l):
        agree = np.concatenate(wind_l)
        for sign in (1, -1):
            if np.mean(sign * agree > 0) >= 0.95:
                winding = sign
    try:
        return SkinnedMesh(rig.skeleton, np.concatenate(pos_l), np.concatenate(tri_l),
                           np.concatenate([pad(j_) for j_ in jnt_l]), weights / total, ibm, np.concatenate(col_l),
                           winding)
    except ValueError as e:  # pragma: no cover - shapes were checked above
        raise FormatError(raw.path, f"cannot assemble the skinned mesh: {e}") from None


def _joints_weights(raw: _Raw, att: dict, where: str, nverts: int, nskin: int) -> tuple[np.ndarray, np.ndarray]:
    """(V, 4 * sets) skin-joint indices (int64, into the skin's ``joints``) and weights of a
    primitive's JOINTS_n / WEIGHTS_n sets, checked against its ``nverts`` vertices and the
    skin's ``nskin`` joints."""
    sets = [s for s in range(8) if f"JOINTS_{s}" in att and f"WEIGHTS_{s}" in att]
    if not sets:
        raise raw.fail(f"{where}: a skinned primitive needs JOINTS_0 and WEIGHTS_0")
    jj = np.concatenate([raw.accessor(att[f"JOINTS_{s}"], as_float=False) for s in sets], axis=1)
    ww = np.concatenate([raw.accessor(att[f"WEIGHTS_{s}"]) for s in sets], axis=1)
    if jj.shape != ww.shape or jj.shape[0] != nverts:
        raise raw.fail(f"{where}: JOINTS/WEIGHTS shapes {jj.shape} / {ww.shape} do not match {nverts} vertices")
    jj = jj.astype(np.int64)
    if jj.size and (jj.min() < 0 or jj.max() >= nskin):
        raise raw.fail(f"{where}: joint indices outside the skin's {nskin} joints")
    return jj, ww


def _face_colours(raw: _Raw, prim: dict, tri: np.ndarray, materials: list) -> np.ndarray:
    """(T, 3) colour per triangle: the mean COLOR_0 of its corners, else the material's
    base colour, else ``DEFAULT_COLOUR``."""
    att = prim.get("attributes") or {}
    if "COLOR_0" in att:
        c = raw.accessor(att["COLOR_0"])[:, :3]
        return c[tri].mean(axis=1)
    mi = prim.get("material")
    rgb = DEFAULT_COLOUR
    if isinstance(mi, int) and 0 <= mi < len(materials):
        f = (materials[mi].get("pbrMetallicRoughness") or {}).get("baseColorFactor")
        if isinstance(f, list) and len(f) >= 3:
            rgb = tuple(float(x) for x in f[:3])
    return np.tile(np.asarray(rgb, np.float64), (len(tri), 1))
