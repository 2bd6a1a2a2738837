"""A viewable ``.glb`` for any skeleton and motions (BVH, DeepMimic, canonical, ...).

``make_character_glb`` builds a stick-figure character: one box per bone (from a joint to
each of its children, a small cube on leaf joints), rigidly skinned to that joint, with
flat normals and a per-side vertex colour (left blue, right red, centre grey, from
``skeleton.side_of_name``). The node tree is ``Armature`` (the root node: ``skeleton.base``,
times ``skeleton.unit`` when ``to_metres``) -> the joints (rest TRS as nodes) and a skinned
mesh node at the scene root. Inverse bind matrices are the inverses of the joints' rest
world matrices. The motions become animations through the project's one glTF writer
(``formats.gltf.append_animation`` / ``save_glb``), so the Khronos validator reports no
errors and ``read_gltf`` of the file returns the same joint names, parents and clips.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Sequence

import numpy as np
import pygltflib

from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError
from motions_runtime.formats.gltf import append_animation, save_glb
from motions_runtime.formats.gltf.writer import _new_names
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton, side_of_name

logger = logging.getLogger(__name__)

__all__ = ["make_character_glb", "bone_mesh"]

_COLOURS = {1: (0.25, 0.45, 0.9), -1: (0.9, 0.3, 0.25), 0: (0.75, 0.75, 0.72)}
# Box faces: corner indices (counter-clockwise seen from outside) and the outward axis.
# Corners: bit 0 = along the bone (0 start, 1 end), bit 1 = +u side, bit 2 = +v side.
_FACES = (
    ((0, 4, 6, 2), (-1, 0, 0)),  # start cap (-d)
    ((1, 3, 7, 5), (1, 0, 0)),   # end cap (+d)
    ((0, 1, 5, 4), (0, -1, 0)),  # -u
    ((2, 6, 7, 3), (0, 1, 0)),   # +u
    ((0, 2, 3, 1), (0, 0, -1)),  # -v
    ((4, 5, 7, 6), (0, 0, 1)),   # +v
)


def _rest_world(skeleton: Skeleton) -> np.ndarray:
    """Rest matrices (J, 4, 4) of every joint in the roots' parent space (``T @ R @ S``)."""
    local = rot.trs_to_matrix(skeleton.offsets, skeleton.rest_rot, skeleton.rest_scale)
    g = np.zeros_like(local)
    for i, p in enumerate(skeleton.parents):
        g[i] = local[i] if p < 0 else g[p] @ local[i]
    return g


def _box(p0: np.ndarray, p1: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box of square cross-section ``width`` from ``p0`` to ``p1``: positions (24, 3),
    normals (24, 3) and triangles (12, 3), with outward counter-clockwise faces."""
    d = p1 - p0
    length = np.linalg.norm(d)
    dn = d / length
    helper = np.array([0.0, 1.0, 0.0]) if abs(dn[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, dn)
    u /= np.linalg.norm(u)
    v = np.cross(dn, u)  # (dn, u, v) is right-handed
    h = 0.5 * width
    corners = np.array([p0 + (c & 1) * d + (h if c & 2 else -h) * u + (h if c & 4 else -h) * v for c in range(8)])
    axes = np.stack([dn, u, v])
    pos, nrm, tri = [], [], []
    for quad, axis in _FACES:
        base = len(pos)
        n = np.asarray(axis, np.float64) @ axes
        pos.extend(corners[list(quad)])
        nrm.extend([n] * 4)
        tri.extend([(base, base + 1, base + 2), (base, base + 2, base + 3)])
    pos, nrm, tri = np.array(pos), np.array(nrm), np.array(tri)
    # keep the winding outward whatever the handedness of the quads above
    centre = 0.5 * (p0 + p1)
    a, b, c = pos[tri[:, 0]], pos[tri[:, 1]], pos[tri[:, 2]]
    face_n = np.cross(b - a, c - a)
    flip = np.sum(face_n * (a - centre), axis=1) < 0
    tri[flip] = tri[flip][:, ::-1]
    return pos, nrm, tri


def bone_mesh(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rest-pose stick-figure geometry in the roots' parent space (file units).

    One box per (joint, child) pair from the joint to the child, of width
    ``clip(0.2 * length, 0.015 * size, 0.05 * size)`` (``size``: extent of the rest pose),
    and a cube of ``0.03 * size`` on each leaf joint; both are skinned to the joint.

    Returns:
        positions (V, 3), normals (V, 3), triangles (T, 3) and the joint of each vertex (V,).
    """
    g = _rest_world(skeleton)
    p = g[:, :3, 3]
    size = float(np.max(np.ptp(p, axis=0))) if len(skeleton) > 1 else 0.0
    if size <= 0:
        size = max(float(np.max(np.linalg.norm(skeleton.offsets, axis=1))), 1.0)
    pos, nrm, tri, jnt = [], [], [], []
    count = 0

    def add(geom: tuple[np.ndarray, np.ndarray, np.ndarray], j: int) -> None:
        nonlocal count
        a, n, t = geom
        pos.append(a)
        nrm.append(n)
        tri.append(t + count)
        jnt.append(np.full(a.shape[0], j))
        count += a.shape[0]

    for j in range(len(skeleton)):
        kids = skeleton.children(j)
        drawn = False
        for c in kids:
            length = float(np.linalg.norm(p[c] - p[j]))
            if length < 1e-6 * size:
                continue
            add(_box(p[j], p[c], float(np.clip(0.2 * length, 0.015 * size, 0.05 * size))), j)
            drawn = True
        if not drawn:
            h = 0.015 * size
            # a leaf: a small cube along the parent direction (or up for a lone joint)
            par = skeleton.parents[j]
            d = p[j] - p[par] if par >= 0 and np.linalg.norm(p[j] - p[par]) > 1e-9 else np.array([0.0, 1.0, 0.0])
            d = d / np.linalg.norm(d)
            add(_box(p[j] - h * d, p[j] + h * d, 2 * h), j)
    return np.concatenate(pos), np.concatenate(nrm), np.concatenate(tri), np.concatenate(jnt)


def _add_accessor(g: pygltflib.GLTF2, blob: bytearray, data: np.ndarray, ctype: int, atype: str,
                  target: int | None, minmax: bool = False) -> int:
    blob += b"\0" * (-len(blob) % 4)
    raw = np.ascontiguousarray(data).tobytes()
    g.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(raw), target=target))
    blob += raw
    acc = pygltflib.Accessor(bufferView=len(g.bufferViews) - 1, byteOffset=0, componentType=ctype,
                             count=int(data.shape[0]), type=atype)
    if minmax:
        acc.min = [float(x) for x in data.min(axis=0)]
        acc.max = [float(x) for x in data.max(axis=0)]
    g.accessors.append(acc)
    return len(g.accessors) - 1


def make_character_glb(skeleton: Skeleton, motions: Sequence[Motion], path: str | os.PathLike, *,
                       names: Sequence[str] | None = None, root_motion: bool = True,
                       to_metres: bool = True) -> Path:
    """Write a viewable skinned ``.glb`` of ``skeleton`` with ``motions`` as animations.

    Args:
        skeleton: any skeleton (names, parents, rest offsets / rotations / scales, base).
        motions: clips on that skeleton (same names and parents); may be empty.
        path: the output ``.glb`` (written atomically).
        names: animation names; default each motion's ``name`` (or ``motion_<i>``).
        root_motion: write the root translation channel (``Motion.root_pos``).
        to_metres: scale the root node by ``skeleton.unit`` so viewers show metres; the
            joints keep the file's units (``read_gltf`` then reports this scale in ``base``).

    Returns:
        the written path.

    Raises:
        FormatError: a motion on another skeleton (lists ``Skeleton.topology_diff``),
            repeated names, or an unwritable path.
    """
    dst = Path(path)
    motions = list(motions)
    for i, m in enumerate(motions):
        if not m.skeleton.same_topology(skeleton):
            diff = skeleton.topology_diff(m.skeleton)
            raise FormatError(dst, f"motion {i} ({m.name!r}) is on another skeleton: " + "; ".join(diff[:10]))
    names = _new_names(dst, motions, names)
    j = len(skeleton)
    root_m = skeleton.base.copy()
    if to_metres and skeleton.unit != 1.0:
        root_m = np.diag([skeleton.unit] * 3 + [1.0]) @ root_m
    g = pygltflib.GLTF2()
    g.asset = pygltflib.Asset(generator="motions make_character_glb (pygltflib)", version="2.0")
    blob = bytearray()
    g.buffers = [pygltflib.Buffer(byteLength=0)]
    _add_nodes(g, skeleton, root_m)
    v = _add_bone_mesh(g, blob, skeleton, root_m)
    g.buffers[0].byteLength = len(blob)
    joint_nodes = list(range(1, j + 1))
    for m, n in zip(motions, names):
        append_animation(g, blob, joint_nodes, m, n, root_motion=root_motion)
    out = save_glb(g, blob, dst)
    logger.info("%s: wrote a %d-joint character (%d vertices) with %d animation(s)", out, j, v, len(motions))
    return out


def _add_nodes(g: pygltflib.GLTF2, skeleton: Skeleton, root_m: np.ndarray) -> None:
    """The node tree and scene: node 0 the ``Armature`` holding ``root_m`` (TRS when it is
    one, else a matrix), nodes 1..J the joints at their rest TRS, node J + 1 the mesh."""
    j = len(skeleton)
    # nodes: 0 = Armature, 1..J = joints, J + 1 = mesh
    t, q, s = rot.matrix_to_trs(root_m)
    arm = pygltflib.Node(name="Armature", children=[1 + r for r in skeleton.roots])
    if np.allclose(rot.trs_to_matrix(t, q, s), root_m, atol=1e-9):
        if not np.allclose(t, 0):
            arm.translation = [float(x) for x in t]
        if not np.allclose(q, (0, 0, 0, 1)):
            arm.rotation = [float(x) for x in q]
        if not np.allclose(s, 1):
            arm.scale = [float(x) for x in s]
    else:
        arm.matrix = [float(x) for x in root_m.T.reshape(-1)]
    g.nodes.append(arm)
    for k in range(j):
        node = pygltflib.Node(
            name=skeleton.names[k],
            translation=[float(x) for x in skeleton.offsets[k]],
            rotation=[float(x) for x in skeleton.rest_rot[k]],
            children=[1 + c for c in skeleton.children(k)],
        )
        if not np.allclose(skeleton.rest_scale[k], 1.0):
            node.scale = [float(x) for x in skeleton.rest_scale[k]]
        g.nodes.append(node)
    g.nodes.append(pygltflib.Node(name="mesh", mesh=0, skin=0))
    g.scenes = [pygltflib.Scene(name="Scene", nodes=[0, j + 1])]
    g.scene = 0


def _add_bone_mesh(g: pygltflib.GLTF2, blob: bytearray, skeleton: Skeleton, root_m: np.ndarray) -> int:
    """The bone mesh (``bone_mesh``, under ``root_m``, coloured by body side), its material
    and the skin (inverse bind matrices of the rest pose), appended to ``g`` and ``blob``;
    returns the vertex count."""
    j = len(skeleton)
    world = root_m @ _rest_world(skeleton)  # (J, 4, 4)
    ibm = np.linalg.inv(world)
    ibm[:, 3, :] = (0.0, 0.0, 0.0, 1.0)
    pos, nrm, tri, jnt = bone_mesh(skeleton)
    lin = root_m[:3, :3]
    pos = pos @ lin.T + root_m[:3, 3]
    nrm = nrm @ np.linalg.inv(lin)  # inverse transpose, applied to row vectors
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    if np.linalg.det(lin) < 0:
        tri = tri[:, ::-1]
    colours = np.array([_COLOURS[side_of_name(skeleton.names[k])] for k in jnt])

    v = pos.shape[0]
    a_pos = _add_accessor(g, blob, pos.astype(np.float32), pygltflib.FLOAT, pygltflib.VEC3, pygltflib.ARRAY_BUFFER, True)
    a_nrm = _add_accessor(g, blob, nrm.astype(np.float32), pygltflib.FLOAT, pygltflib.VEC3, pygltflib.ARRAY_BUFFER)
    a_col = _add_accessor(g, blob, colours.astype(np.float32), pygltflib.FLOAT, pygltflib.VEC3, pygltflib.ARRAY_BUFFER)
    joints = np.zeros((v, 4), np.uint8 if j <= 256 else np.uint16)
    joints[:, 0] = jnt
    a_jnt = _add_accessor(g, blob, joints, pygltflib.UNSIGNED_BYTE if j <= 256 else pygltflib.UNSIGNED_SHORT,
                          pygltflib.VEC4, pygltflib.ARRAY_BUFFER)
    weights = np.zeros((v, 4), np.float32)
    weights[:, 0] = 1.0
    a_wgt = _add_accessor(g, blob, weights, pygltflib.FLOAT, pygltflib.VEC4, pygltflib.ARRAY_BUFFER)
    big = v > 65535
    a_idx = _add_accessor(g, blob, tri.reshape(-1).astype(np.uint32 if big else np.uint16),
                          pygltflib.UNSIGNED_INT if big else pygltflib.UNSIGNED_SHORT, pygltflib.SCALAR,
                          pygltflib.ELEMENT_ARRAY_BUFFER)
    a_ibm = _add_accessor(g, blob, np.transpose(ibm, (0, 2, 1)).reshape(j, 16).astype(np.float32),
                          pygltflib.FLOAT, pygltflib.MAT4, None)
    g.materials = [pygltflib.Material(
        name="bones",
        pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(baseColorFactor=[1.0, 1.0, 1.0, 1.0],
                                                            metallicFactor=0.0, roughnessFactor=0.8),
    )]
    g.meshes = [pygltflib.Mesh(name="bones", primitives=[pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=a_pos, NORMAL=a_nrm, COLOR_0=a_col, JOINTS_0=a_jnt, WEIGHTS_0=a_wgt),
        indices=a_idx, material=0, mode=pygltflib.TRIANGLES,
    )])]
    g.skins = [pygltflib.Skin(name="skeleton", inverseBindMatrices=a_ibm, skeleton=0, joints=list(range(1, j + 1)))]
    return v
