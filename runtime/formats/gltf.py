"""glTF 2.0 / GLB reading and animation writing (DESIGN §9).

Reading (``read_gltf``) parses the GLB container and JSON itself and decodes accessors with
``numpy.frombuffer``: pygltflib's dataclass decoding takes ~40 s on the 32 MB 0 A.D.
infantry file (247 clips); this reader takes under a second (all 378 biped clips in about
1.3 s here). It returns the skeleton of one skin and every animation sampled on a common
frame grid as ``Motion`` clips.

Writing (``add_animations``) follows DESIGN §9: *add, never replace*. The output is a copy of
the input with one new named animation per motion; meshes, skins, materials and existing
animations are untouched (the exceptions, skin weights that the Khronos validator rejects
as non-normalised and matrix joint nodes, are documented at ``add_animations``). Each new
animation has one shared time accessor 0..(F-1)/fps with min/max, rotations as float VEC4
xyzw, renormalised and hemisphere-continuous, ``ANIM_LINEAR`` interpolation, channels only
on skin joints (plus the root translation on joint 0 and the animated translations of other
joints, ``Motion.translated``), one channel per (node, path). The
file is built with pygltflib (the input's JSON is turned into pygltflib objects directly,
~100x faster than its own decoder), saved with ``save_binary`` into a temporary file in the
destination folder and moved into place with ``os.replace``. ``append_animation`` and
``save_glb`` are the one glTF writer, shared with ``motions_runtime.formats.glb_character``.

Conventions: glTF is Y-up, metres, right-handed; quaternions are xyzw (as in
``motions_runtime.rotations``); a node's local transform is ``T @ R @ S``.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import json
import logging
import os
import stat
import struct
import tempfile
import typing
import urllib.parse
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pygltflib

from motions_runtime import limits
from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

logger = logging.getLogger(__name__)

__all__ = [
    "GltfCharacter",
    "SkinWeights",
    "read_gltf",
    "read_skin_weights",
    "animation_names",
    "add_animations",
    "append_animation",
    "save_glb",
    "renormalise_weights",
    "DEFAULT_FPS",
]

DEFAULT_FPS = 30.0
"""Frame rate used when the key spacing of a file does not reveal one."""

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# glTF normalised integers -> float (spec §3.11): signed types clamp at -1.
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0, 5125: 4294967295.0}
_WEIGHT_TOL = 2e-7  # per non-zero weight: the Khronos validator's tolerance on sum(weights) - 1


# =============================================================================== raw file
class _Raw:
    """A parsed glTF document: the JSON dict, the decoded buffers and an accessor cache."""

    def __init__(self, path: Path, doc: dict, buffers: list[bytes]):
        self.path = path
        self.doc = doc
        self.buffers = buffers
        self._cache: dict[int, np.ndarray] = {}

    def list(self, key: str) -> list:
        v = self.doc.get(key)
        return v if isinstance(v, list) else []

    def fail(self, problem: str) -> FormatError:
        return FormatError(self.path, problem)

    # ------------------------------------------------------------------ accessors
    def accessor(self, index: int, *, as_float: bool = True) -> np.ndarray:
        """Accessor ``index`` as a (count, components) array (float64 when ``as_float``;
        normalised integers are scaled to [0, 1] / [-1, 1]); sparse values are applied."""
        key = index if as_float else -1 - index
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        accs = self.list("accessors")
        if not isinstance(index, int) or not 0 <= index < len(accs):
            raise self.fail(f"accessor {index} does not exist ({len(accs)} accessors)")
        a = accs[index]
        try:
            ctype = int(a["componentType"])
            count = int(a["count"])
            ncomp = _NCOMP[a["type"]]
            dt = _DTYPES[ctype]
        except (KeyError, TypeError, ValueError):
            raise self.fail(f"accessor {index} has a bad componentType/count/type: {a}") from None
        if "bufferView" in a:
            out = self._view_array(a, index, dt, count, ncomp)
        else:
            # all zeros (plus sparse values): bounded by the file's bytes, not only its word
            room = max(1 << 20, sum(len(b) for b in self.buffers))
            if count * ncomp > room:
                raise self.fail(f"accessor {index} has no bufferView and declares {count} x {a['type']} "
                                f"values, more than the file's {room} buffer bytes allow")
            out = np.zeros((count, ncomp), dt)
        sp = a.get("sparse")
        if sp:
            out = np.array(out, copy=True)
            try:
                n = int(sp["count"])
                ii = self._plain(sp["indices"], _DTYPES[int(sp["indices"]["componentType"])], n, 1, index)
                vv = self._plain(sp["values"], dt, n, ncomp, index)
            except (KeyError, TypeError, ValueError):
                raise self.fail(f"accessor {index} has a malformed sparse block") from None
            ii = ii[:, 0].astype(np.int64)
            if n and (ii.min() < 0 or ii.max() >= count):
                raise self.fail(f"accessor {index}: sparse indices out of range [0, {count})")
            out[ii] = vv
        if as_float:
            if a.get("normalized") and ctype in _NORM:
                out = np.maximum(out.astype(np.float64) / _NORM[ctype], -1.0)
            else:
                out = out.astype(np.float64)
        out.setflags(write=False)
        self._cache[key] = out
        return out

    def _view_span(self, view_index: int, accessor_index: int) -> tuple[int, int, int, int | None]:
        """(buffer index, byte offset, byte length, byte stride) of a buffer view."""
        views = self.list("bufferViews")
        if not isinstance(view_index, int) or not 0 <= view_index < len(views):
            raise self.fail(f"accessor {accessor_index} names missing bufferView {view_index}")
        v = views[view_index]
        b = v.get("buffer", 0)
        if not isinstance(b, int) or not 0 <= b < len(self.buffers):
            raise self.fail(f"bufferView {view_index} names missing buffer {b}")
        off = int(v.get("byteOffset", 0))
        length = int(v.get("byteLength", 0))
        if off + length > len(self.buffers[b]):
            raise self.fail(
                f"bufferView {view_index} ends at byte {off + length} beyond buffer {b} "
                f"({len(self.buffers[b])} bytes)"
            )
        stride = v.get("byteStride")
        return b, off, length, (int(stride) if stride else None)

    def _view_array(self, a: dict, index: int, dt: np.dtype, count: int, ncomp: int) -> np.ndarray:
        b, off, length, stride = self._view_span(a["bufferView"], index)
        start = off + int(a.get("byteOffset", 0))
        elem = dt.itemsize * ncomp
        step = stride or elem
        need = step * (count - 1) + elem if count else 0
        if start + need > off + length:
            raise self.fail(
                f"accessor {index} ({count} x {a['type']}) reads past the end of bufferView "
                f"{a['bufferView']}"
            )
        buf = self.buffers[b]
        if count == 0:
            return np.zeros((0, ncomp), dt)
        if step == elem:
            return np.frombuffer(buf, dt, count * ncomp, start).reshape(count, ncomp)
        if step % dt.itemsize or need % dt.itemsize:
            raise self.fail(f"bufferView {a['bufferView']}: byteStride {step} is not a multiple of "
                            f"the component size {dt.itemsize}")
        base = np.frombuffer(buf, dt, need // dt.itemsize, start)
        return np.lib.stride_tricks.as_strided(
            base, shape=(count, ncomp), strides=(step, dt.itemsize), writeable=False
        ).copy()

    def _plain(self, block: dict, dt: np.dtype, count: int, ncomp: int, index: int) -> np.ndarray:
        """A tightly packed sparse indices / values block."""
        b, off, length, _ = self._view_span(block["bufferView"], index)
        start = off + int(block.get("byteOffset", 0))
        if start + dt.itemsize * ncomp * count > off + length:
            raise self.fail(f"accessor {index}: sparse block reads past its bufferView")
        return np.frombuffer(self.buffers[b], dt, count * ncomp, start).reshape(count, ncomp)

    def accessor_span(self, index: int) -> tuple[int, int, int, int]:
        """(buffer, first byte, stride, element bytes) of a non-sparse accessor."""
        a = self.list("accessors")[index]
        dt = _DTYPES[int(a["componentType"])]
        elem = dt.itemsize * _NCOMP[a["type"]]
        b, off, _, stride = self._view_span(a["bufferView"], index)
        return b, off + int(a.get("byteOffset", 0)), stride or elem, elem


def _load(path: str | os.PathLike) -> _Raw:
    """Parse a ``.glb`` or ``.gltf`` file; raises ``FormatError`` for anything else."""
    p = Path(path)
    data = limits.read_bytes(p, limits.MAX_INPUT_BYTES, "file")
    buffers: list[bytes] = []
    if data[:4] == _GLB_MAGIC:
        if len(data) < 20:
            raise FormatError(p, "truncated GLB header")
        version, length = struct.unpack_from("<II", data, 4)
        if version != 2:
            raise FormatError(p, f"GLB version {version} is not supported (only glTF 2.0)")
        if length > len(data):
            raise FormatError(p, f"GLB header says {length} bytes but the file has {len(data)}")
        pos, doc, bin_chunk = 12, None, None
        while pos + 8 <= length:
            clen, ctype = struct.unpack_from("<II", data, pos)
            body = data[pos + 8 : pos + 8 + clen]
            if len(body) != clen:
                raise FormatError(p, "truncated GLB chunk")
            if ctype == _CHUNK_JSON and doc is None:
                doc = _parse_json(p, body)
            elif ctype == _CHUNK_BIN and bin_chunk is None:
                bin_chunk = body
            pos += 8 + ((clen + 3) & ~3)
        if doc is None:
            raise FormatError(p, "GLB file has no JSON chunk")
    else:
        doc = _parse_json(p, data, not_gltf_hint=True)
        bin_chunk = None
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise FormatError(p, "not a glTF file (no 'asset' object in its JSON)")
    ver = str(doc["asset"].get("version", ""))
    if not ver.startswith("2"):
        raise FormatError(p, f"glTF version {ver!r} is not supported (only 2.x)")
    _check_schema(p, doc)
    bufs = doc.get("buffers", [])
    if not isinstance(bufs, list):
        raise FormatError(p, f"'buffers' must be a list, got {type(bufs).__name__}")
    for i, b in enumerate(bufs):
        if not isinstance(b, dict):
            raise FormatError(p, f"buffer {i} must be an object, got {type(b).__name__}")
        n = b.get("byteLength")
        if type(n) is not int or n < 0:
            raise FormatError(p, f"buffer {i}: byteLength must be an integer >= 0, got {n!r}")
        if n > limits.MAX_INPUT_BYTES:
            raise FormatError(p, f"buffer {i}: byteLength {n} is over the limit of {limits.MAX_INPUT_BYTES} bytes")
        uri = b.get("uri")
        if uri is None:
            if i != 0 or bin_chunk is None:
                raise FormatError(p, f"buffer {i} has no uri and there is no GLB BIN chunk for it")
            blob = bin_chunk
        elif not isinstance(uri, str):
            raise FormatError(p, f"buffer {i}: uri must be a string, got {type(uri).__name__}")
        elif uri.startswith("data:"):
            try:
                blob = base64.b64decode(uri.split(",", 1)[1], validate=False)
            except (IndexError, ValueError):
                raise FormatError(p, f"buffer {i} has a malformed data URI") from None
        else:
            blob = read_confined(p, uri, f"buffer {i}", n)
        if len(blob) < n:
            raise FormatError(p, f"buffer {i} holds {len(blob)} bytes, byteLength says {n}")
        buffers.append(blob)
    images = doc.get("images", [])
    for i, im in enumerate(images if isinstance(images, list) else []):
        uri = im.get("uri") if isinstance(im, dict) else None
        if uri is not None and not (isinstance(uri, str) and uri.startswith("data:")):
            if not isinstance(uri, str):
                raise FormatError(p, f"image {i}: uri must be a string, got {type(uri).__name__}")
            confined_path(p, uri, f"image {i}")  # never read; copied as a uri into the output
    return _Raw(p, doc, buffers)


def confined_path(path: str | os.PathLike, uri: str, what: str) -> Path:
    """The file that a relative glTF ``uri`` names, if it lies inside the folder of ``path``.

    The uri is percent-decoded and must be a relative path without ``..``, without a URL
    scheme (``file:``, ``http:``, a drive letter), without a NUL, and, once symbolic links
    are resolved, must still name something inside the folder: a file from a stranger must
    not read (and copy into the output) whatever the user can read. Raises ``FormatError``
    naming ``path`` and ``what`` (e.g. ``"buffer 0"``) otherwise."""
    p = Path(path)
    rel = urllib.parse.unquote(uri)
    if not rel or "\0" in rel or any(ord(ch) < 32 for ch in rel):
        raise FormatError(p, f"{what}: uri {uri!r} is empty or holds control characters")
    if urllib.parse.urlsplit(rel).scheme or ":" in rel.split("/")[0]:
        raise FormatError(p, f"{what}: uri {uri!r} is not a relative path (only data: and relative file uris are read)")
    parts = rel.replace("\\", "/").split("/")
    if rel.startswith(("/", "\\")) or ".." in parts:
        raise FormatError(p, f"{what}: uri {uri!r} leaves the character's folder (absolute or '..')")
    folder = p.parent.resolve()
    inner = [x for x in parts if x not in ("", ".")]
    # decided without touching anything outside the folder (links are checked as text)
    if not limits.path_inside(folder, "/".join(inner)):
        raise FormatError(p, f"{what}: uri {uri!r} is a symbolic link out of the character's folder")
    return folder.joinpath(*inner).resolve()


def read_confined(path: str | os.PathLike, uri: str, what: str, length: int) -> bytes:
    """The first ``length`` bytes of the regular file that ``uri`` names inside the folder of
    ``path`` (see ``confined_path``). FIFOs, devices and folders are refused without
    blocking (the file is opened non-blocking and checked with ``fstat``); a file shorter
    than ``length`` gives its bytes (the caller reports the shortfall)."""
    p = Path(path)
    real = confined_path(p, uri, what)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(real, flags)
    except OSError as e:
        raise FormatError(p, f"{what}: cannot read {uri!r}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FormatError(p, f"{what}: uri {uri!r} is not a regular file")
        return limits.read_fd_upto(fd, length)
    except OSError as e:
        raise FormatError(p, f"{what}: cannot read {uri!r}: {e.strerror or e}") from None
    finally:
        os.close(fd)


def _parse_json(p: Path, body: bytes, not_gltf_hint: bool = False) -> dict:
    try:
        text = body.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        what = "not a glTF or GLB file" if not_gltf_hint else "GLB JSON chunk is not UTF-8"
        raise FormatError(p, f"{what} (UnicodeDecodeError at byte {e.start})") from None
    try:
        return json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as e:
        what = "not a glTF or GLB file" if not_gltf_hint else "GLB JSON chunk is not valid JSON"
        raise FormatError(p, f"{what} ({type(e).__name__}: {str(e)[:80]})") from None
    except (ValueError, RecursionError) as e:
        msg = f"nests deeper than {limits.MAX_JSON_DEPTH} levels" if isinstance(e, RecursionError) else str(e)[:80]
        raise FormatError(p, f"glTF JSON is not valid: {msg}") from None


def _no_constant(c: str):
    raise ValueError(f"{c} is not a JSON number")


# ------------------------------------------------------------------------- schema
# One declarative check of the glTF JSON properties this module reads or copies (glTF 2.0
# schema, types and ranges), so that type confusion ("children": 7, "buffers": [1],
# "byteLength": "abc", negative offsets) is one FormatError naming the property instead of a
# TypeError deep inside a reader. Unknown properties are left to the writer (not copied).
_UINT, _NUM, _STR, _BOOL, _OBJ = "uint", "number", "string", "bool", "object"


def _idx(target: str) -> tuple[str, str]:
    return ("index", target)


def _idx_list(target: str) -> tuple[str, str]:
    return ("index list", target)


def _nums(n: int) -> tuple[str, int]:
    return ("numbers", n)


_SPARSE = {"count": _UINT, "indices": {"bufferView": _idx("bufferViews"), "byteOffset": _UINT,
                                        "componentType": ("enum", tuple(_DTYPES))},
           "values": {"bufferView": _idx("bufferViews"), "byteOffset": _UINT}}
_GLTF_SCHEMA: dict[str, dict] = {
    "accessors": {"bufferView": _idx("bufferViews"), "byteOffset": _UINT, "componentType": ("enum", tuple(_DTYPES)),
                  "normalized": _BOOL, "count": _UINT, "type": ("enum", tuple(_NCOMP)), "name": _STR,
                  "min": _nums(-16), "max": _nums(-16), "sparse": _SPARSE},
    "animations": {"name": _STR,
                   "channels": ("list", {"sampler": _UINT, "target": {"node": _idx("nodes"), "path": _STR}}),
                   "samplers": ("list", {"input": _idx("accessors"), "output": _idx("accessors"),
                                         "interpolation": ("enum", ("LINEAR", "STEP", "CUBICSPLINE"))})},
    "buffers": {"byteLength": _UINT, "uri": _STR, "name": _STR},
    "bufferViews": {"buffer": _idx("buffers"), "byteOffset": _UINT, "byteLength": _UINT,
                    "byteStride": ("range", (4, 252)), "target": _UINT, "name": _STR},
    "images": {"uri": _STR, "bufferView": _idx("bufferViews"), "mimeType": _STR, "name": _STR},
    "materials": {"name": _STR},
    "meshes": {"name": _STR, "primitives": ("list", {"attributes": ("index map", "accessors"),
                                                     "indices": _idx("accessors"), "material": _idx("materials"),
                                                     "mode": _UINT})},
    "nodes": {"name": _STR, "children": _idx_list("nodes"), "mesh": _idx("meshes"), "skin": _idx("skins"),
              "camera": _idx("cameras"), "translation": _nums(3), "rotation": _nums(4), "scale": _nums(3),
              "matrix": _nums(16)},
    "samplers": {"name": _STR},
    "scenes": {"name": _STR, "nodes": _idx_list("nodes")},
    "skins": {"name": _STR, "joints": _idx_list("nodes"), "skeleton": _idx("nodes"),
              "inverseBindMatrices": _idx("accessors")},
    "textures": {"name": _STR, "source": _idx("images"), "sampler": _idx("samplers")},
    "cameras": {"name": _STR},
}
_REQUIRED = {"accessors": ("componentType", "count", "type"), "bufferViews": ("byteLength",),
             "buffers": ("byteLength",), "animations": ("channels", "samplers"), "meshes": ("primitives",),
             "skins": ("joints",)}


def _is_int(v) -> bool:
    return type(v) is int  # bool is not an index


def _check_schema(p: Path, doc: dict) -> None:
    """Raise ``FormatError`` naming the first property of ``doc`` whose type or range is
    wrong (see ``_GLTF_SCHEMA``), or a document nested deeper than ``MAX_JSON_DEPTH``."""
    if not limits.json_depth_ok(doc):
        raise FormatError(p, f"glTF JSON nests deeper than {limits.MAX_JSON_DEPTH} levels")
    sizes = {k: len(doc[k]) if isinstance(doc.get(k), list) else 0 for k in _GLTF_SCHEMA}

    def bad(where: str, want: str, v) -> FormatError:
        shown = repr(v)
        return FormatError(p, f"{where} must be {want}, got {shown[:60]}")

    def check(where: str, spec, v) -> None:
        if isinstance(spec, dict):
            if not isinstance(v, dict):
                raise bad(where, "an object", v)
            for k, sub in spec.items():
                if k in v:
                    check(f"{where}.{k}", sub, v[k])
            return
        if spec == _UINT:
            if not (_is_int(v) and v >= 0):
                raise bad(where, "an integer >= 0", v)
        elif spec == _STR:
            if not isinstance(v, str):
                raise bad(where, "a string", v)
        elif spec == _BOOL:
            if not isinstance(v, bool):
                raise bad(where, "true or false", v)
        elif spec[0] == "enum":
            if v not in spec[1] or isinstance(v, bool):
                raise bad(where, f"one of {list(spec[1])}", v)
        elif spec[0] == "range":
            lo, hi = spec[1]
            if not (_is_int(v) and lo <= v <= hi):
                raise bad(where, f"an integer in {lo}..{hi}", v)
        elif spec[0] == "index":
            if not (_is_int(v) and 0 <= v < sizes[spec[1]]):
                raise bad(where, f"an index into '{spec[1]}' (0..{sizes[spec[1]] - 1})", v)
        elif spec[0] == "index list":
            if not isinstance(v, list):
                raise bad(where, f"a list of indices into '{spec[1]}'", v)
            for i, x in enumerate(v):
                check(f"{where}[{i}]", ("index", spec[1]), x)
        elif spec[0] == "index map":
            if not isinstance(v, dict):
                raise bad(where, f"an object of indices into '{spec[1]}'", v)
            for k, x in v.items():
                check(f"{where}.{k}", ("index", spec[1]), x)
        elif spec[0] == "numbers":
            n = spec[1]
            if not (isinstance(v, list) and (len(v) == n if n > 0 else 1 <= len(v) <= -n)
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)):
                raise bad(where, f"a list of {n if n > 0 else f'1..{-n}'} finite numbers", v)
        elif spec[0] == "list":
            if not isinstance(v, list):
                raise bad(where, "a list", v)
            for i, x in enumerate(v):
                check(f"{where}[{i}]", spec[1], x)
        else:  # pragma: no cover
            raise AssertionError(spec)

    if "scene" in doc:
        check("scene", ("index", "scenes"), doc["scene"])
    for key, spec in _GLTF_SCHEMA.items():
        if key not in doc:
            continue
        items = doc[key]
        if not isinstance(items, list):
            raise bad(f"'{key}'", "a list", items)
        for i, item in enumerate(items):
            check(f"{key}[{i}]", spec, item)
            for r in _REQUIRED.get(key, ()):
                if r not in item:
                    raise FormatError(p, f"{key}[{i}] has no '{r}'")
    for i, a in enumerate(doc.get("accessors") or []):
        if a["count"] > limits.MAX_ACCESSOR_ELEMENTS:
            raise FormatError(p, f"accessors[{i}].count {a['count']} is over the limit of "
                                 f"{limits.MAX_ACCESSOR_ELEMENTS}")
        sp = a.get("sparse")
        if sp is not None:
            for r in ("count", "indices", "values"):
                if r not in sp:
                    raise FormatError(p, f"accessors[{i}].sparse has no '{r}'")
            if "bufferView" not in sp["indices"] or "bufferView" not in sp["values"] or "componentType" not in sp["indices"]:
                raise FormatError(p, f"accessors[{i}].sparse indices/values need a bufferView (and indices a componentType)")
            if sp["count"] > a["count"]:
                raise FormatError(p, f"accessors[{i}].sparse.count {sp['count']} is over the accessor's count {a['count']}")
    for i, an in enumerate(doc.get("animations") or []):
        for j, c in enumerate(an["channels"]):
            if "sampler" not in c or "target" not in c or "path" not in c["target"]:
                raise FormatError(p, f"animations[{i}].channels[{j}] needs a sampler and a target with a path")
        for j, smp in enumerate(an["samplers"]):
            if "input" not in smp or "output" not in smp:
                raise FormatError(p, f"animations[{i}].samplers[{j}] needs an input and an output accessor")


# =============================================================================== skeleton
@dataclass(frozen=True, eq=False)
class GltfCharacter:
    """What ``read_gltf`` returns.

    Attributes:
        path: the file read.
        skeleton: the skin's joints, ``parents[i] < i`` (see ``read_gltf`` for the order).
        joint_nodes: glTF node index of each skeleton joint, (J,).
        animations: every animation of the file by name, sampled at ``fps``.
        mesh_vertex_count: vertices (sum of POSITION counts) of the meshes on nodes that use
            the chosen skin.
        skin_weights_renormalised: True when some skin weights of those meshes do not sum to
            1 within the Khronos validator's tolerance, so that ``read_skin_weights`` returns
            them renormalised and ``add_animations`` rewrites them (e.g. the assimp-converted
            Wuson GLB).
        skin: index of the chosen skin.
        fps: the common frame rate of ``animations``.
    """

    path: Path
    skeleton: Skeleton
    joint_nodes: tuple[int, ...]
    animations: dict[str, Motion]
    mesh_vertex_count: int
    skin_weights_renormalised: bool
    skin: int = 0
    fps: float = DEFAULT_FPS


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
    k, skinned, nverts = _choose_skin(raw, skin)
    nodes = raw.list("nodes")
    joints = raw.list("skins")[k].get("joints") or []
    if not joints:
        raise raw.fail(f"skin {k} has no joints")
    if any(not isinstance(j, int) or not 0 <= j < len(nodes) for j in joints) or len(set(joints)) != len(joints):
        raise raw.fail(f"skin {k} joints must be distinct existing node indices")
    parent = _node_parents(raw)
    jset = set(joints)

    def joint_parent(node: int) -> tuple[int, list[int]]:
        """Nearest ancestor that is a joint, and the non-joint nodes passed on the way."""
        between = []
        a = int(parent[node])
        while a >= 0 and a not in jset:
            between.append(a)
            a = int(parent[a])
        return a, between

    jp = {}
    for j in joints:
        a, between = joint_parent(j)
        if a >= 0 and between:
            moved = [b for b in between if not np.allclose(_node_matrix(nodes[b]), np.eye(4), atol=1e-7)]
            if moved:
                logger.warning(
                    "%s: non-joint nodes %s lie between joints %r and %r; their transforms are "
                    "ignored by the skeleton", raw.path, moved, nodes[a].get("name"), nodes[j].get("name"),
                )
        jp[j] = a

    order = list(joints)
    pos = {n: i for i, n in enumerate(order)}
    if any(jp[n] >= 0 and pos[jp[n]] >= i for i, n in enumerate(order)):
        # Not topological: depth-first pre-order of the node tree (children in file order).
        order = []
        stack = [n for n in range(len(nodes)) if parent[n] < 0][::-1]
        while stack:
            n = stack.pop()
            if n in jset:
                order.append(n)
            stack.extend((nodes[n].get("children") or [])[::-1])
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
        sk = Skeleton(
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
    above_nodes = {}
    for r in np.flatnonzero(parents < 0):
        a = int(parent[order[r]])
        while a >= 0:
            above_nodes[a] = _node_local(nodes[a])
            a = int(parent[a])
    return _Rig(k, sk, tuple(int(n) for n in order), skinned, nverts, above_nodes)


# =============================================================================== sampling
def _interp_weights(x: np.ndarray, t: np.ndarray, tol: float, step: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key indices i0, i1 and blend w in [0, 1] for sample times ``t`` on key times ``x``
    (clamped outside the key range, as glTF specifies). A sample within ``tol`` of a key
    counts as on it (key times are float32). ``step``: i0 = i1 = the last key at or before t."""
    k = x.shape[0]
    n = t.shape[0]
    if k == 1:
        z = np.zeros(n, np.int64)
        return z, z, np.zeros(n)
    if step:
        i = np.clip(np.searchsorted(x, t + tol, side="right") - 1, 0, k - 1)
        return i, i, np.zeros(n)
    i1 = np.clip(np.searchsorted(x, t + tol, side="right"), 1, k - 1)
    i0 = i1 - 1
    dx = x[i1] - x[i0]
    w = np.where(dx > 0, (t - x[i0]) / np.where(dx > 0, dx, 1.0), 1.0)
    w = np.clip(w, 0.0, 1.0)
    w[np.abs(t - x[i0]) <= tol] = 0.0
    w[np.abs(t - x[i1]) <= tol] = 1.0
    return i0, i1, w


def _hermite(v0, b0, v1, a1, s, dt) -> np.ndarray:
    """glTF CUBICSPLINE between keys (spec Appendix C): values v, out-tangent b0, in-tangent a1."""
    s = s[:, None]
    dt = dt[:, None]
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * v0 + (s3 - 2 * s2 + s) * dt * b0 + (-2 * s3 + 3 * s2) * v1 + (s3 - s2) * dt * a1


def _detect_fps(raw: _Raw, anims: list[dict]) -> float:
    """Most common key spacing over all animation inputs, as a frame rate (snapped to an
    integer when within 1 %); ``DEFAULT_FPS`` when no input has two keys."""
    inputs = {s.get("input") for a in anims for s in a.get("samplers") or []}
    diffs = []
    for i in inputs:
        if isinstance(i, int):
            x = raw.accessor(i)[:, 0]
            if x.shape[0] > 1:
                diffs.append(np.diff(x))
    if not diffs:
        return DEFAULT_FPS
    d = np.round(np.concatenate(diffs), 5)
    d = d[np.isfinite(d) & (d > 0)]          # spacings under 5e-6 s round to 0: no frame rate
    if d.size == 0:
        return DEFAULT_FPS
    vals, counts = np.unique(d, return_counts=True)
    fps = 1.0 / float(vals[np.argmax(counts)])
    r = round(fps)
    if r > 0 and abs(fps - r) < 0.01 * r:
        fps = float(r)
    if not 1.0 <= fps <= 1000.0:
        logger.warning("%s: key spacing gives %.3g fps; using %g", raw.path, fps, DEFAULT_FPS)
        return DEFAULT_FPS
    return fps


def _sample_animation(raw: _Raw, rig: _Rig, anim: dict, ai: int, fps: float, name: str,
                      warned: dict[str, set], interp_cache: dict) -> Motion:
    """One animation on the frame grid ``k / fps`` (see ``read_gltf``)."""
    sk = rig.skeleton
    jnode = rig.node_to_joint
    samplers = anim.get("samplers") or []
    channels = anim.get("channels") or []

    def fail(msg: str) -> FormatError:
        return raw.fail(f"animation {ai} ({name!r}): {msg}")

    targets: dict[tuple[int, str], tuple[dict, np.ndarray]] = {}
    tmax = 0.0
    for ci, c in enumerate(channels):
        tgt = c.get("target") or {}
        s = c.get("sampler")
        if not isinstance(s, int) or not 0 <= s < len(samplers):
            raise fail(f"channel {ci} names missing sampler {s}")
        smp = samplers[s]
        x = raw.accessor(smp.get("input", -1))[:, 0]
        if x.size == 0:
            raise fail(f"sampler {s} has no keys")
        if not np.all(np.isfinite(x)):
            raise fail(f"sampler {s} has key times that are NaN or infinite")
        if float(x[-1]) > limits.MAX_SECONDS:
            raise fail(f"sampler {s} has a key at {float(x[-1]):.6g} s, over the limit of {limits.MAX_SECONDS:g} s")
        tmax = max(tmax, float(x[-1]))
        node, path = tgt.get("node"), tgt.get("path")
        if node in jnode and path in ("rotation", "translation", "scale"):
            targets[(node, path)] = (smp, x)  # a repeated (node, path): the last one wins
        elif node in rig.above_nodes and path in ("rotation", "translation", "scale"):
            # a node above the skeleton (its transform is Skeleton.base): report if it moves
            ref = rig.above_nodes[node][("translation", "rotation", "scale").index(path)]
            vals = raw.accessor(smp.get("output", -1))
            if smp.get("interpolation") == "CUBICSPLINE":
                vals = vals[1::3]
            if vals.shape[1:] == ref.shape:
                dev = np.abs(vals - ref)
                if path == "rotation":
                    dev = np.minimum(dev, np.abs(vals + ref))
                if np.max(dev) > 1e-5 * max(1.0, float(np.max(np.abs(ref)))):
                    nm = raw.list("nodes")[node].get("name") or f"node_{node}"
                    warned.setdefault(f"{path} of node above the skeleton (base)", set()).add(str(nm))
    f = int(round(tmax * fps)) + 1
    j = sk.num_joints
    limits.check_clip(raw.path, f, j, f"animation {ai} ({name!r}) at {fps:g} fps")
    t = np.arange(f) / fps
    local = np.array(np.broadcast_to(sk.rest_rot, (f, j, 4)))
    root = np.array(np.broadcast_to(sk.offsets[0], (f, 3)))
    lin_j, lin_q0, lin_q1, lin_w = [], [], [], []
    size = max(float(np.max(np.linalg.norm(sk.offsets, axis=1))), 1e-9)
    trans: dict[int, np.ndarray] = {}  # joint (not 0) -> (F, 3) animated local translation
    quiet: set[str] = set()

    for (node, path), (smp, x) in targets.items():
        ji = jnode[node]
        out = raw.accessor(smp.get("output", -1))
        interp = smp.get("interpolation", "LINEAR")
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise fail(f"unknown interpolation {interp!r}")
        ncomp = 4 if path == "rotation" else 3
        k = x.shape[0]
        cubic = interp == "CUBICSPLINE"
        if out.shape != ((3 * k) if cubic else k, ncomp):
            raise fail(f"{path} output of node {node} has shape {out.shape}, expected "
                       f"({(3 * k) if cubic else k}, {ncomp}) for {k} keys ({interp})")
        if path == "scale":
            # A Motion holds no scale (no sample file animates one, docs/foundation.md): report it.
            vals = out[1::3] if cubic else out
            if np.max(np.abs(vals - sk.rest_scale[ji])) > 1e-4:
                warned.setdefault("joint scale", set()).add(sk.names[ji])
            continue
        if path == "translation" and ji != 0:
            vals = out[1::3] if cubic else out
            if np.max(np.abs(vals - sk.offsets[ji])) <= 1e-4 * size:
                quiet.add(sk.names[ji])  # constant at the rest offset: nothing to learn
                continue
            dest = trans.setdefault(ji, np.array(np.broadcast_to(sk.offsets[ji], (f, 3))))
        else:
            dest = root
        ck = (f, interp == "STEP", x.tobytes())
        hit = interp_cache.get(ck)
        if hit is None:
            if k > 1 and np.any(x[1:] < x[:-1]):
                raise fail(f"key times of the {path} sampler of node {node} are not increasing")
            i0, i1, w = _interp_weights(x, t, 1e-4 / fps, step=interp == "STEP")
            # keys on the frame grid: no interpolation needed (w is 0 or 1 everywhere)
            exact = not np.any((w > 0) & (w < 1))
            if exact:
                i0 = np.where(w >= 1, i1, i0)
            hit = (i0, i1, w, exact)
            interp_cache[ck] = hit
        i0, i1, w, exact = hit
        if cubic:
            a, v, b = out[0::3], out[1::3], out[2::3]
            val = _hermite(v[i0], b[i0], v[i1], a[i1], w, x[i1] - x[i0])
            if path == "rotation":
                local[:, ji] = rot.q_normalize(val)
            else:
                dest[:] = val
        elif exact:
            if path == "rotation":
                local[:, ji] = out[i0]
            else:
                dest[:] = out[i0]
        elif path == "rotation":
            lin_j.append(ji)
            lin_q0.append(out[i0])
            lin_q1.append(out[i1])
            lin_w.append(w)
        else:
            dest[:] = out[i0] * (1.0 - w[:, None]) + out[i1] * w[:, None]
    if lin_j:
        q = rot.q_slerp(np.stack(lin_q0), np.stack(lin_q1), np.stack(lin_w)[..., None])  # (C, F, 4)
        local[:, lin_j] = np.swapaxes(q, 0, 1)
    if quiet:
        logger.debug("%s: animation %r: translation channels of %d joints hold their rest offset (ignored): %s",
                     raw.path, name, len(quiet), sorted(quiet)[:8])
    tr = tuple(sorted(trans))
    return Motion(sk, local, root, fps, name, tr, np.stack([trans[i] for i in tr], axis=1) if tr else None)


def read_gltf(path: str | os.PathLike, *, fps: float | None = None,
              skin: int | str | None = None) -> GltfCharacter:
    """Read a skinned character and all its animations from a ``.glb`` or ``.gltf`` file.

    Skeleton (DESIGN §2):
        * Skin: ``skin`` (index or name) if given, else the skin used by the mesh nodes with
          the most vertices (the first skin when no mesh node uses one).
        * Joints are that skin's ``joints``, kept in skin order when it is already
          topological (``parents[i] < i``), else in depth-first pre-order of the node tree
          (children in file order). A joint's parent is its nearest ancestor node that is a
          joint; several roots are allowed (0 A.D. wolf, Wuson).
        * Rest offsets / rotations / scales are the nodes' TRS (``matrix`` nodes are
          decomposed with ``rotations.matrix_to_trs``); ``base`` is the world matrix of the
          nodes above root joint 0; ``unit`` is 1 (glTF is metres).

    Animations: every animation becomes a ``Motion`` named as in the file (unnamed ones
    ``animation_<i>``, repeated names get ``.1``, ``.2``), sampled at ``t = k / fps`` for
    ``k = 0 .. round(t_last * fps)`` (glTF time starts at 0; before its first key and after
    its last a channel holds its end value). LINEAR rotations are slerped, translations
    lerped, STEP holds, CUBICSPLINE is evaluated as a Hermite spline (rotations then
    normalised). One-key channels hold; joints without a channel keep their rest rotation;
    sparse accessors are decoded. ``root_pos`` is the translation of joint 0 (animated, else
    its rest offset). Translation channels of other joints (other roots and non-root
    joints) that leave the rest offset by more than 1e-4 of the largest offset anywhere in
    the clip become ``Motion.translated`` / ``joint_pos`` (0 A.D. files animate many: pelvis,
    legs, ears, props, the wolf's extra roots; counts in docs/foundation.md); those that
    hold the rest offset are ignored (debug log). Scale channels do not fit a ``Motion``
    (no sample file animates one): they stay at rest, with one logged warning per file
    when they move by more than 1e-4 of the scale.
    Channels on non-joint nodes are ignored; when they animate a node above the skeleton
    (whose rest transform is ``base``, e.g. Wuson's 'Root' bob in Wuson_Run) a warning says
    so.

    Args:
        path: the file.
        fps: sampling rate of every clip; ``None`` detects it from the most common key
            spacing of the file (30 for 0 A.D. and the assimp files, 60 for Minetest),
            falling back to ``DEFAULT_FPS``.
        skin: which skin to read (index or name); ``None`` chooses as above.

    Raises:
        FormatError: the file is not glTF 2.0, has no skin, or holds malformed data; the
            message names the file and the problem.
    """
    raw = _load(path)
    rig = _rig(raw, skin)
    anims = raw.list("animations")
    if fps is None:
        fps = _detect_fps(raw, anims)
    elif not (np.isfinite(fps) and fps > 0):
        raise FormatError(raw.path, f"fps must be positive, got {fps}")
    out: dict[str, Motion] = {}
    warned: dict[str, set] = {}
    cache: dict = {}
    for ai, a in enumerate(anims):
        nm = str(a.get("name") or f"animation_{ai}")
        base, n = nm, 0
        while nm in out:
            n += 1
            nm = f"{base}.{n}"
        try:
            out[nm] = _sample_animation(raw, rig, a, ai, float(fps), nm, warned, cache)
        except MotionsError as e:
            if isinstance(e, FormatError):
                raise
            raise raw.fail(f"animation {ai} ({nm!r}): {e}") from None
    for kind, joints in warned.items():
        logger.warning("%s: animated %s of %s ignored (kept at rest)", raw.path, kind, sorted(joints)[:8])
    renorm = any(w.changed > 0 for w in _skin_weights(raw, rig))
    return GltfCharacter(raw.path, rig.skeleton, rig.joint_nodes, out, rig.vertex_count, renorm, rig.skin, float(fps))


# =============================================================================== skin weights
@dataclass(frozen=True, eq=False)
class SkinWeights:
    """Skin weights of one mesh primitive.

    Attributes:
        mesh, primitive: where they are.
        accessors: the WEIGHTS_n accessor indices, in set order.
        joints: (V, 4 * sets) joint indices into the skin's ``joints``.
        weights: (V, 4 * sets) float32 weights, renormalised by ``renormalise_weights``
            (bit-identical to the file where the file's sums already pass the validator).
        max_error: the largest |sum of file weights - 1| over vertices.
        changed: number of vertices whose weights were renormalised.
    """

    mesh: int
    primitive: int
    accessors: tuple[int, ...]
    joints: np.ndarray
    weights: np.ndarray
    max_error: float
    changed: int


def renormalise_weights(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Renormalise float32 skin weights so that every vertex passes the Khronos validator.

    The validator adds a vertex's non-zero weights in float32, in component order, and
    requires ``|sum - 1| <= 2e-7 * (number of non-zero weights)``. Vertices that pass are
    returned bit-identical; the others are divided by their sum (float64), rounded to
    float32, and the float32 residual is put on their largest weight.

    Args:
        w: (V, C) weights (C = 4 per WEIGHTS_n set; components of set s are columns 4s..4s+3).

    Returns:
        (V, C) float32 weights, and a (V,) bool mask of the vertices that were changed.
    """
    w = np.asarray(w, np.float32)
    v, c = w.shape
    sets = c // 4
    order = [s * 4 + k for k in range(4) for s in range(sets)]  # validator: component-major

    def sum32(a: np.ndarray) -> np.ndarray:
        acc = np.zeros(a.shape[0], np.float32)
        for col in order:
            acc = acc + np.where(a[:, col] > 0, a[:, col], np.float32(0))
        return acc

    tol = _WEIGHT_TOL * np.maximum((w != 0).sum(axis=1), 1)
    bad = (np.abs(sum32(w).astype(np.float64) - 1.0) > tol) & (w.sum(axis=1, dtype=np.float64) > 0) & np.all(w >= 0, axis=1)
    out = w.copy()
    if np.any(bad):
        sub = w[bad].astype(np.float64)
        sub = (sub / sub.sum(axis=1, keepdims=True)).astype(np.float32)
        big = np.argmax(sub, axis=1)
        rows = np.arange(sub.shape[0])
        for _ in range(4):
            resid = 1.0 - sum32(sub).astype(np.float64)
            if np.all(np.abs(resid) <= 0.5 * _WEIGHT_TOL):
                break
            sub[rows, big] = (sub[rows, big].astype(np.float64) + resid).astype(np.float32)
        out[bad] = sub
    return out, bad


def _skin_weights(raw: _Raw, rig: _Rig) -> list[SkinWeights]:
    nodes = raw.list("nodes")
    meshes = sorted({nodes[n]["mesh"] for n in rig.skinned_nodes})
    accs = raw.list("accessors")
    out = []
    for m in meshes:
        for pi, prim in enumerate(raw.list("meshes")[m].get("primitives") or []):
            att = prim.get("attributes") or {}
            ws = [att[f"WEIGHTS_{s}"] for s in range(8) if f"WEIGHTS_{s}" in att]
            js = [att[f"JOINTS_{s}"] for s in range(8) if f"JOINTS_{s}" in att]
            if not ws:
                continue
            if any(int(accs[a].get("componentType", 0)) != 5126 for a in ws):
                continue  # integer (normalised) weights are left as they are
            w = np.concatenate([raw.accessor(a, as_float=False) for a in ws], axis=1)
            jj = np.concatenate([raw.accessor(a, as_float=False) for a in js], axis=1) if len(js) == len(ws) else np.zeros(w.shape, np.int64)
            err = float(np.max(np.abs(w.sum(axis=1, dtype=np.float64) - 1.0))) if w.size else 0.0
            new, changed = renormalise_weights(w)
            out.append(SkinWeights(m, pi, tuple(ws), jj, new, err, int(changed.sum())))
    return out


def animation_names(path: str | os.PathLike) -> list[str]:
    """The names of the animations stored in a ``.glb`` / ``.gltf`` file (unnamed ones
    skipped), read from its JSON without sampling anything: what ``add_animations`` refuses
    to add again."""
    return [a["name"] for a in _load(path).list("animations") if isinstance(a, dict) and a.get("name")]


def read_skin_weights(path: str | os.PathLike, *, skin: int | str | None = None) -> list[SkinWeights]:
    """Float skin weights of every primitive of the meshes using the chosen skin (see
    ``read_gltf``), renormalised with ``renormalise_weights``. Primitives with integer
    (normalised) weights are skipped."""
    raw = _load(path)
    return _skin_weights(raw, _rig(raw, skin))


# =============================================================================== writing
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
    for jj in range(j):
        g.accessors.append(pygltflib.Accessor(
            bufferView=view, byteOffset=offsets[1 + jj], componentType=pygltflib.FLOAT, count=f,
            type=pygltflib.VEC4,
        ))
        anim.samplers.append(pygltflib.AnimationSampler(input=first, output=len(g.accessors) - 1,
                                                        interpolation=pygltflib.ANIM_LINEAR))
        anim.channels.append(pygltflib.AnimationChannel(
            sampler=len(anim.samplers) - 1,
            target=pygltflib.AnimationChannelTarget(node=int(joint_nodes[jj]), path=pygltflib.ROTATION),
        ))
    for (jt, _), off in zip(moves, move_offsets):
        g.accessors.append(pygltflib.Accessor(
            bufferView=view, byteOffset=off, componentType=pygltflib.FLOAT, count=f,
            type=pygltflib.VEC3,
        ))
        anim.samplers.append(pygltflib.AnimationSampler(input=first, output=len(g.accessors) - 1,
                                                        interpolation=pygltflib.ANIM_LINEAR))
        anim.channels.append(pygltflib.AnimationChannel(
            sampler=len(anim.samplers) - 1,
            target=pygltflib.AnimationChannelTarget(node=int(joint_nodes[jt]), path=pygltflib.TRANSLATION),
        ))
    g.animations.append(anim)
    return len(g.animations) - 1


def save_glb(g: pygltflib.GLTF2, blob: bytes | bytearray, path: str | os.PathLike) -> Path:
    """Write ``g`` with ``blob`` as its BIN chunk to ``path`` (``save_binary`` into a
    temporary file in the same folder, then ``os.replace``: never a half-written file)."""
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
        fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
        os.close(fd)
    except OSError as e:
        raise FormatError(dst, f"cannot write: {e.strerror or e}") from None
    try:
        if not g.save_binary(tmp):
            raise FormatError(dst, "pygltflib could not write the file")
        os.chmod(tmp, os.stat(dst).st_mode & 0o777 if dst.exists() else 0o644)  # mkstemp makes it 0600
        os.replace(tmp, dst)
    except OSError as e:
        raise FormatError(dst, f"cannot write: {e.strerror or e}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return dst


def _renormalise_into(raw: _Raw, g: pygltflib.GLTF2, blob: bytearray, rig: _Rig) -> int:
    """Rewrite float skin weights that fail the validator, in place in ``blob``."""
    changed = 0
    done: set[tuple[int, ...]] = set()
    for sw in _skin_weights(raw, rig):
        if not sw.changed or sw.accessors in done:
            continue
        done.add(sw.accessors)
        if any(raw.list("accessors")[a].get("sparse") for a in sw.accessors):
            logger.warning("%s: sparse skin weights are not renormalised", raw.path)
            continue
        for s, a in enumerate(sw.accessors):
            view = g.bufferViews[raw.list("accessors")[a]["bufferView"]]
            start = view.byteOffset + int(raw.list("accessors")[a].get("byteOffset", 0))
            count = int(raw.list("accessors")[a]["count"])
            stride = view.byteStride or 16
            dst = np.ndarray((count, 4), np.float32, buffer=blob, offset=start, strides=(stride, 4))
            dst[...] = sw.weights[:, 4 * s : 4 * s + 4]
        changed += sw.changed
    return changed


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
    if names is None:
        names = [m.name or f"motion_{i}" for i, m in enumerate(motions)]
    names = [str(n) for n in names]
    if len(names) != len(motions):
        raise FormatError(dst, f"{len(motions)} motions but {len(names)} names")
    existing = {str(a.get("name")) for a in raw.list("animations") if a.get("name")}
    clash = sorted(set(names) & existing)
    if clash:
        raise FormatError(src, f"animation names {clash} already exist in the file")
    rep = sorted(n for n, c in Counter(names).items() if c > 1)
    if rep or any(not n for n in names):
        raise FormatError(dst, f"animation names must be non-empty and distinct; repeated: {rep}")
    file_sk = rig.skeleton
    ordered = []
    for m, n in zip(motions, names):
        sk = m.skeleton
        if sk.names != file_sk.names or not np.array_equal(sk.parents, file_sk.parents):
            diff = file_sk.topology_diff(sk)
            if diff and diff != ["same joints in a different order"]:
                raise FormatError(src, f"motion {n!r} is on another skeleton than the file's: " + "; ".join(diff[:10]))
            perm = [sk.index(x) for x in file_sk.names]
            inv = {old: new for new, old in enumerate(perm)}
            moved = sorted((inv[i], k) for k, i in enumerate(m.translated) if inv[i] != 0)
            m = Motion(file_sk, m.local_rot[:, perm], m.root_pos, m.fps, m.name, tuple(i for i, _ in moved),
                       m.joint_pos[:, [k for _, k in moved]] if moved else None)
            if perm[0] != 0:
                logger.warning("%s: motion %r has another root joint order; its root_pos is written on %r",
                               src, n, file_sk.names[0])
        ordered.append(m)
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
