"""Writing: the input's JSON as pygltflib objects, new animations appended to its one GLB
buffer (``append_animation``), the atomic GLB save (``save_glb``) and the whole
copy-and-add step (``add_animations``, DESIGN §9: add, never replace).

Part of ``motions_runtime.formats.gltf`` (see the package docstring); ``append_animation``
and ``save_glb`` are the one glTF writer, shared with ``motions_runtime.formats.glb_character``.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import os
import typing
from collections import Counter
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pygltflib

from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.fileio import atomic_path
from motions_runtime.formats.gltf.container import _load, _Raw
from motions_runtime.formats.gltf.rig import _node_local, _rig, _Rig
from motions_runtime.formats.gltf.skin import _renormalise_into
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

logger = logging.getLogger(__package__)  # one logger for the package: "motions_runtime.formats.gltf"


@functools.lru_cache(maxsize=None)
def _schema(cls: type) -> dict[str, tuple[str, type | None]]:
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if typing.get_origin(tp) is typing.Union:
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        kind, sub = "plain", None
        if typing.get_origin(tp) in (list, typing.List):
            (inner,) = typing.get_args(tp) or (None,)
            if inner is pygltflib.Attributes or dataclasses.is_dataclass(inner):
                kind, sub = "list", inner
        elif tp is pygltflib.Attributes or dataclasses.is_dataclass(tp):
            kind, sub = "obj", tp
        out[f.name] = (kind, sub)
    return out


def _build(cls: type, d: dict, where: str, dropped: list[str]):
    """pygltflib object from its JSON dict (fast; pygltflib's own decoder is ~100x slower)."""
    if cls is pygltflib.Attributes:
        return pygltflib.Attributes(**d)
    sch = _schema(cls)
    kw = {}
    for k, v in d.items():
        s = sch.get(k)
        if s is None:
            dropped.append(f"{where}.{k}")
            continue
        kind, sub = s
        if v is None or kind == "plain":
            kw[k] = v
        elif kind == "obj":
            kw[k] = _build(sub, v, f"{where}.{k}", dropped)
        else:
            kw[k] = [_build(sub, x, f"{where}.{k}[{i}]", dropped) for i, x in enumerate(v)]
    return cls(**kw)


def _to_pygltf(raw: _Raw) -> tuple[pygltflib.GLTF2, bytearray]:
    """The document as a pygltflib ``GLTF2`` with all buffers merged into one GLB blob."""
    dropped: list[str] = []
    try:
        g = _build(pygltflib.GLTF2, raw.doc, "", dropped)
    except (TypeError, ValueError, AttributeError) as e:
        raise raw.fail(f"cannot convert the glTF JSON for writing: {e}") from None
    if dropped:
        logger.warning("%s: properties unknown to glTF 2.0 are not copied: %s", raw.path, dropped[:10])
    blob = bytearray()
    starts = []
    for data in raw.buffers:
        blob += b"\0" * (-len(blob) % 8)
        starts.append(len(blob))
        blob += data
    for v in g.bufferViews:
        v.byteOffset = starts[v.buffer or 0] + (v.byteOffset or 0)
        v.buffer = 0
    for a in g.accessors:
        if a.bufferView is None:
            a.byteOffset = None  # pygltflib's default 0 would need a bufferView (validator error)
    g.buffers = [pygltflib.Buffer(byteLength=len(blob))] if raw.buffers else []
    for im in g.images:
        if im.uri and not im.uri.startswith("data:"):
            logger.warning("%s: image %r is referenced by a relative uri; copy it beside the output", raw.path, im.uri)
    return g, blob


def _append_data(g: pygltflib.GLTF2, blob: bytearray, data: bytes, target: int | None = None) -> int:
    """Append bytes to the blob as a new bufferView (4-byte aligned); returns its index."""
    blob += b"\0" * (-len(blob) % 4)
    g.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
    blob += data
    if not g.buffers:
        g.buffers.append(pygltflib.Buffer(byteLength=0))
    g.buffers[0].byteLength = len(blob)
    return len(g.bufferViews) - 1


def append_animation(g: pygltflib.GLTF2, blob: bytearray, joint_nodes: Sequence[int], motion: Motion,
                     name: str, *, root_motion: bool = True) -> int:
    """Add ``motion`` to ``g`` as a new animation ``name``; its data goes at the end of ``blob``.

    One bufferView holds the animation: a shared float time accessor 0..(F-1)/fps (min/max
    set), one VEC4 float rotation accessor per joint (renormalised, hemisphere-continuous
    in time by ``rotations.q_continuous``), when ``root_motion`` one VEC3 translation
    accessor for joint 0 (``motion.root_pos``), and one VEC3 translation accessor per
    animated joint translation (``motion.translated`` / ``joint_pos``, written whatever
    ``root_motion`` says: they are the body's own motion). Every channel is ``ANIM_LINEAR``
    and targets ``joint_nodes[j]`` (one channel per node and path). Without ``root_motion``
    the root keeps its rest translation in viewers (no translation channel is written).

    Args:
        g, blob: the document being written and its single GLB buffer (mutated).
        joint_nodes: (J,) node index per joint of ``motion.skeleton``.
        motion: the clip; rotations (F, J, 4) xyzw, root_pos (F, 3) in file units.
        name: the animation's name.

    Returns:
        the new animation's index.
    """
    f, j = motion.num_frames, motion.skeleton.num_joints
    if len(joint_nodes) != j:
        raise MotionsError(f"{j} joints but {len(joint_nodes)} joint nodes")
    times = (np.arange(f, dtype=np.float64) / motion.fps).astype(np.float32)
    q = rot.q_continuous(rot.q_normalize(np.asarray(motion.local_rot, np.float64)), axis=0)
    q32 = (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)  # (F, J, 4)
    parts = [times.tobytes()]
    offsets = [0]
    size = times.nbytes
    for jj in range(j):
        offsets.append(size)
        chunk = np.ascontiguousarray(q32[:, jj]).tobytes()
        parts.append(chunk)
        size += len(chunk)
    # (joint, (F, 3) translation) channels: the root's, then the animated joints'
    moves = [(0, motion.root_pos)] if root_motion else []
    moves += [(int(jt), motion.joint_pos[:, k]) for k, jt in enumerate(motion.translated)]
    move_offsets = []
    for _, p in moves:
        move_offsets.append(size)
        chunk = np.ascontiguousarray(p, np.float32).tobytes()
        parts.append(chunk)
        size += len(chunk)
    view = _append_data(g, blob, b"".join(parts))
    first = len(g.accessors)
    g.accessors.append(pygltflib.Accessor(
        bufferView=view, byteOffset=0, componentType=pygltflib.FLOAT, count=f, type=pygltflib.SCALAR,
        min=[float(times[0])], max=[float(times[-1])],
    ))
    anim = pygltflib.Animation(name=name, samplers=[], channels=[])
    channels = [(offsets[1 + jj], pygltflib.VEC4, int(joint_nodes[jj]), pygltflib.ROTATION) for jj in range(j)]
    channels += [(off, pygltflib.VEC3, int(joint_nodes[jt]), pygltflib.TRANSLATION)
                 for (jt, _), off in zip(moves, move_offsets)]
    for off, atype, node, path in channels:
        g.accessors.append(pygltflib.Accessor(
            bufferView=view, byteOffset=off, componentType=pygltflib.FLOAT, count=f, type=atype,
        ))
        anim.samplers.append(pygltflib.AnimationSampler(input=first, output=len(g.accessors) - 1,
                                                        interpolation=pygltflib.ANIM_LINEAR))
        anim.channels.append(pygltflib.AnimationChannel(
            sampler=len(anim.samplers) - 1,
            target=pygltflib.AnimationChannelTarget(node=node, path=path),
        ))
    g.animations.append(anim)
    return len(g.animations) - 1


def save_glb(g: pygltflib.GLTF2, blob: bytes | bytearray, path: str | os.PathLike) -> Path:
    """Write ``g`` with ``blob`` as its BIN chunk to ``path`` (``save_binary`` into
    ``fileio.atomic_path``'s temporary file beside it: never a half-written file)."""
    dst = Path(path)
    if dst.suffix.lower() != ".glb":
        raise FormatError(dst, "output must be a .glb file")
    if not dst.parent.is_dir():
        raise FormatError(dst, "output folder does not exist")
    if g.buffers:
        g.buffers[0].byteLength = len(blob)
        g.buffers[0].uri = None
    g.set_binary_blob(bytes(blob))
    try:
        with atomic_path(dst) as tmp:
            if not g.save_binary(str(tmp)):
                raise FormatError(dst, "pygltflib could not write the file")
    except OSError as e:
        raise FormatError(dst, f"cannot write: {e.strerror or e}") from None
    return dst


def _matrix_joints_to_trs(raw: _Raw, g: pygltflib.GLTF2, rig: _Rig) -> None:
    """Joint nodes given by ``matrix`` cannot be animated (glTF forbids TRS channels on
    them): store the same transform as translation / rotation / scale instead."""
    moved = []
    for n in rig.joint_nodes:
        node = g.nodes[n]
        if node.matrix is not None:
            t, q, s = _node_local(raw.list("nodes")[n])
            node.matrix = None
            node.translation = [float(x) for x in t]
            node.rotation = [float(x) for x in q]
            node.scale = [float(x) for x in s]
            moved.append(node.name or n)
    if moved:
        logger.info("%s: joint nodes %s given by a matrix are written as TRS (same transform)", raw.path, moved)


def add_animations(src_path: str | os.PathLike, dst_path: str | os.PathLike, motions: Sequence[Motion],
                   names: Sequence[str] | None = None, *, root_motion: bool = True,
                   skin: int | str | None = None) -> Path:
    """Copy a glTF character and add one new named animation per motion (DESIGN §9).

    Meshes, skins, materials, nodes and existing animations are copied unchanged (their
    JSON, and the bytes their accessors reference; buffer views are repacked by pygltflib's
    ``save_binary``, and a ``.gltf`` input's buffers are merged into the GLB BIN chunk), with
    one exception: float skin weights whose per-vertex sum fails the Khronos validator
    (``ACCESSOR_WEIGHTS_NON_NORMALIZED``, e.g. the assimp-converted Wuson GLB, off by
    ~1e-6) are renormalised in the copy with ``renormalise_weights`` (only the failing
    vertices change, by ~1e-6; logged), so that the written file has 0 validator errors.
    Joint nodes given by a ``matrix`` are written as the same transform in TRS form, since
    glTF forbids animating matrix nodes. The input file is never modified. See ``append_animation`` for the layout of new animations.

    Args:
        src_path: the character (``.glb`` or ``.gltf``), read with ``read_gltf``'s skin choice.
        dst_path: the output ``.glb``; must not be the input.
        motions: clips on the file's skeleton (same joint names and hierarchy; joint order
            may differ and is matched by name). ``root_pos`` is in the file's units.
        names: one name per motion; default ``motion.name`` (or ``motion_<i>``).
        root_motion: write the root translation (joint 0) channel.
        skin: which skin (see ``read_gltf``).

    Returns:
        the written path.

    Raises:
        FormatError: bad input file (not glTF, no skin), a skeleton mismatch (lists
            ``Skeleton.topology_diff``), a name that clashes with an existing animation or
            repeats, or ``dst_path`` equal to ``src_path``.
    """
    src, dst = Path(src_path), Path(dst_path)
    if src.resolve() == dst.resolve() or (dst.exists() and src.exists() and os.path.samefile(src, dst)):
        raise FormatError(dst, "output is the input file; refusing to overwrite the input")
    if dst.suffix.lower() != ".glb":
        raise FormatError(dst, "output must be a .glb file")
    raw = _load(src)
    rig = _rig(raw, skin)
    motions = list(motions)
    if not motions:
        raise FormatError(dst, "no motions to add")
    existing = {str(a.get("name")) for a in raw.list("animations") if a.get("name")}
    names = _new_names(dst, motions, names, existing, src)
    ordered = [_on_skeleton(src, rig.skeleton, m, n) for m, n in zip(motions, names)]
    g, blob = _to_pygltf(raw)
    _matrix_joints_to_trs(raw, g, rig)
    changed = _renormalise_into(raw, g, blob, rig)
    if changed:
        logger.warning("%s: renormalised the skin weights of %d vertices (validator ACCESSOR_WEIGHTS_NON_NORMALIZED)",
                       src, changed)
    for m, n in zip(ordered, names):
        append_animation(g, blob, rig.joint_nodes, m, n, root_motion=root_motion)
    out = save_glb(g, blob, dst)
    logger.info("%s: wrote %d new animation(s) %s", out, len(ordered), names)
    return out


def _new_names(dst: Path, motions: Sequence[Motion], names: Sequence[str] | None, existing: Iterable[str] = (),
               src: Path | None = None) -> list[str]:
    """The names of the new animations (default ``motion.name`` or ``motion_<i>``): one per
    motion, non-empty, distinct, and none of ``existing`` (the animations already in
    ``src``); ``FormatError`` naming ``dst`` (or ``src`` for a clash) otherwise."""
    if names is None:
        names = [m.name or f"motion_{i}" for i, m in enumerate(motions)]
    names = [str(n) for n in names]
    if len(names) != len(motions):
        raise FormatError(dst, f"{len(motions)} motions but {len(names)} names")
    clash = sorted(set(names) & set(existing))
    if clash:
        raise FormatError(src or dst, f"animation names {clash} already exist in the file")
    rep = sorted(n for n, c in Counter(names).items() if c > 1)
    if rep or any(not n for n in names):
        raise FormatError(dst, f"animation names must be non-empty and distinct; repeated: {rep}")
    return names


def _on_skeleton(src: Path, file_sk: Skeleton, m: Motion, n: str) -> Motion:
    """Motion ``m`` (to be written as ``n``) with its joints in the order of the file's
    skeleton; ``FormatError`` when it is on another skeleton (``Skeleton.topology_diff``)."""
    sk = m.skeleton
    if sk.names == file_sk.names and np.array_equal(sk.parents, file_sk.parents):
        return m
    diff = file_sk.topology_diff(sk)
    if diff and diff != ["same joints in a different order"]:
        raise FormatError(src, f"motion {n!r} is on another skeleton than the file's: " + "; ".join(diff[:10]))
    perm = [sk.index(x) for x in file_sk.names]
    inv = {old: new for new, old in enumerate(perm)}
    moved = sorted((inv[i], k) for k, i in enumerate(m.translated) if inv[i] != 0)
    out = Motion(file_sk, m.local_rot[:, perm], m.root_pos, m.fps, m.name, tuple(i for i, _ in moved),
                 m.joint_pos[:, [k for _, k in moved]] if moved else None)
    if perm[0] != 0:
        logger.warning("%s: motion %r has another root joint order; its root_pos is written on %r",
                       src, n, file_sk.names[0])
    return out
