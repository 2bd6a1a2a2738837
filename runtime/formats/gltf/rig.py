"""The skeleton of one skin: which skin, the joint order, parents through non-joint nodes,
rest transforms, and the nodes above the root joints (``Skeleton.base``).

Part of ``motions_runtime.formats.gltf`` (see the package docstring and ``read_gltf`` for
the rules).
"""

from __future__ import annotations

import functools
import logging
from collections import Counter
from dataclasses import dataclass

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.formats.gltf.container import _Raw
from motions_runtime.skeleton import Skeleton

logger = logging.getLogger(__package__)  # one logger for the package: "motions_runtime.formats.gltf"


@dataclass(frozen=True)
class _Rig:
    skin: int
    skeleton: Skeleton
    joint_nodes: tuple[int, ...]
    skinned_nodes: tuple[int, ...]  # nodes that carry a mesh with this skin
    vertex_count: int
    above_nodes: dict  # non-joint ancestors of the root joints: node -> rest (t, q, s)

    @functools.cached_property
    def node_to_joint(self) -> dict[int, int]:
        return {n: i for i, n in enumerate(self.joint_nodes)}


def _node_local(node: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest translation (3,), rotation (4,) xyzw and scale (3,) of a node."""
    if node.get("matrix") is not None:
        m = np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # column-major
        t, q, s = rot.matrix_to_trs(m)
        return t, q, s
    t = np.asarray(node.get("translation", (0.0, 0.0, 0.0)), np.float64)
    q = np.asarray(node.get("rotation", (0.0, 0.0, 0.0, 1.0)), np.float64)
    s = np.asarray(node.get("scale", (1.0, 1.0, 1.0)), np.float64)
    return t, q, s


def _node_matrix(node: dict) -> np.ndarray:
    if node.get("matrix") is not None:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T
    return rot.trs_to_matrix(*_node_local(node))


def _node_parents(raw: _Raw) -> np.ndarray:
    nodes = raw.list("nodes")
    parent = np.full(len(nodes), -1, np.int64)
    for i, n in enumerate(nodes):
        for c in n.get("children") or []:
            if not isinstance(c, int) or not 0 <= c < len(nodes):
                raise raw.fail(f"node {i} has a missing child {c}")
            if parent[c] >= 0:
                raise raw.fail(f"node {c} has two parents ({parent[c]} and {i})")
            parent[c] = i
    # cycle check: every chain must end at a root (each node visited once: linear time)
    state = np.zeros(len(nodes), np.int8)  # 0 unseen, 1 on the current chain, 2 ends at a root
    for i in range(len(nodes)):
        chain, k = [], i
        while k >= 0 and state[k] == 0:
            state[k] = 1
            chain.append(k)
            k = int(parent[k])
        if k >= 0 and state[k] == 1:
            raise raw.fail(f"the node hierarchy has a cycle through node {k}")
        state[chain] = 2
    return parent


def _primitive_vertices(raw: _Raw, mesh_index: int) -> int:
    meshes = raw.list("meshes")
    if not 0 <= mesh_index < len(meshes):
        raise raw.fail(f"mesh {mesh_index} does not exist")
    n = 0
    accs = raw.list("accessors")
    for prim in meshes[mesh_index].get("primitives") or []:
        pa = (prim.get("attributes") or {}).get("POSITION")
        if isinstance(pa, int) and 0 <= pa < len(accs):
            n += int(accs[pa].get("count", 0))
    return n


def _choose_skin(raw: _Raw, skin: int | str | None) -> tuple[int, tuple[int, ...], int]:
    skins = raw.list("skins")
    if not skins:
        raise raw.fail("has no skin (a character needs a skinned mesh with a skeleton)")
    nodes = raw.list("nodes")
    users: dict[int, list[int]] = {}
    verts: dict[int, int] = {}
    for i, n in enumerate(nodes):
        s, m = n.get("skin"), n.get("mesh")
        if isinstance(s, int) and isinstance(m, int):
            users.setdefault(s, []).append(i)
            verts[s] = verts.get(s, 0) + _primitive_vertices(raw, m)
    if skin is None:
        # The skin used by the most mesh vertices; the first skin when no mesh uses one.
        k = max(range(len(skins)), key=lambda s: (verts.get(s, 0), -s))
    elif isinstance(skin, str):
        names = [s.get("name") for s in skins]
        if skin not in names:
            raise raw.fail(f"no skin named {skin!r}; skins are {names}")
        k = names.index(skin)
    else:
        if not 0 <= skin < len(skins):
            raise raw.fail(f"skin {skin} does not exist ({len(skins)} skins)")
        k = int(skin)
    return k, tuple(users.get(k, ())), verts.get(k, 0)


def _rig(raw: _Raw, skin: int | str | None = None) -> _Rig:
    """The skeleton of the chosen skin (the rules are at ``read_gltf``)."""
    k, skinned, nverts = _choose_skin(raw, skin)
    nodes = raw.list("nodes")
    joints = raw.list("skins")[k].get("joints") or []
    if not joints:
        raise raw.fail(f"skin {k} has no joints")
    if any(not isinstance(j, int) or not 0 <= j < len(nodes) for j in joints) or len(set(joints)) != len(joints):
        raise raw.fail(f"skin {k} joints must be distinct existing node indices")
    parent = _node_parents(raw)
    jp = _joint_parents(raw, parent, joints)
    order = _joint_order(nodes, parent, joints, jp)
    sk = _skeleton(raw, k, parent, order, jp)
    above_nodes = {}
    for r in np.flatnonzero(sk.parents < 0):
        a = int(parent[order[r]])
        while a >= 0:
            above_nodes[a] = _node_local(nodes[a])
            a = int(parent[a])
    return _Rig(k, sk, tuple(int(n) for n in order), skinned, nverts, above_nodes)


def _joint_parents(raw: _Raw, parent: np.ndarray, joints: list[int]) -> dict[int, int]:
    """Joint node -> its nearest ancestor node that is a joint (-1 for a root joint); warns
    when non-joint nodes that move lie between two joints (the skeleton ignores them)."""
    nodes = raw.list("nodes")
    jset = set(joints)
    jp = {}
    for j in joints:
        between = []  # the non-joint nodes passed on the way up
        a = int(parent[j])
        while a >= 0 and a not in jset:
            between.append(a)
            a = int(parent[a])
        if a >= 0 and between:
            moved = [b for b in between if not np.allclose(_node_matrix(nodes[b]), np.eye(4), atol=1e-7)]
            if moved:
                logger.warning(
                    "%s: non-joint nodes %s lie between joints %r and %r; their transforms are "
                    "ignored by the skeleton", raw.path, moved, nodes[a].get("name"), nodes[j].get("name"),
                )
        jp[j] = a
    return jp


def _joint_order(nodes: list, parent: np.ndarray, joints: list[int], jp: dict[int, int]) -> list[int]:
    """The skin's joints in skin order when that is topological (parents first), else in
    depth-first pre-order of the node tree (children in file order)."""
    order = list(joints)
    pos = {n: i for i, n in enumerate(order)}
    if any(jp[n] >= 0 and pos[jp[n]] >= i for i, n in enumerate(order)):
        jset = set(joints)
        order = []
        stack = [n for n in range(len(nodes)) if parent[n] < 0][::-1]
        while stack:
            n = stack.pop()
            if n in jset:
                order.append(n)
            stack.extend((nodes[n].get("children") or [])[::-1])
    return order


def _skeleton(raw: _Raw, k: int, parent: np.ndarray, order: list[int], jp: dict[int, int]) -> Skeleton:
    """The ``Skeleton`` of joints ``order``: node names (repeats get ``.1``, ``.2``), rest TRS,
    and as ``base`` the world matrix of the nodes above root joint 0 (a warning when another
    root joint has other ones above it)."""
    nodes = raw.list("nodes")
    pos = {n: i for i, n in enumerate(order)}
    names, seen = [], Counter()
    for i, n in enumerate(order):
        nm = str(nodes[n].get("name") or f"node_{n}")
        seen[nm] += 1
        names.append(nm if seen[nm] == 1 else f"{nm}.{seen[nm] - 1}")
    try:
        trs = [_node_local(nodes[n]) for n in order]
        parents = np.array([pos[jp[n]] if jp[n] >= 0 else -1 for n in order], np.int64)

        def above(n: int) -> np.ndarray:
            """World matrix of the nodes above node ``n``."""
            m = np.eye(4)
            a = int(parent[n])
            while a >= 0:
                m = _node_matrix(nodes[a]) @ m
                a = int(parent[a])
            return m

        base = above(order[0])
        for i in np.flatnonzero(parents < 0)[1:]:
            if not np.allclose(above(order[i]), base, atol=1e-6):
                logger.warning(
                    "%s: root joint %r has another parent transform than %r; the skeleton uses "
                    "the first root's (base)", raw.path, names[i], names[0],
                )
        return Skeleton(
            tuple(names),
            parents,
            np.array([t for t, _, _ in trs]),
            np.array([q for _, q, _ in trs]),
            np.array([s for _, _, s in trs]),
            base,
            1.0,
        )
    except (ValueError, TypeError) as e:  # SkeletonError is a ValueError
        raise raw.fail(f"skin {k}: bad joint node transforms ({e})") from None
