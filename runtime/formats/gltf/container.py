"""The glTF / GLB container: the GLB chunks, the JSON, the buffers (embedded, data: or a
relative uri confined to the file's folder) and accessor decoding with ``numpy.frombuffer``.

Part of ``motions_runtime.formats.gltf`` (see the package docstring). Every read of a file
from a stranger goes through here: sizes are bounded by ``motions_runtime.limits``, and no
file rides along (docs/reliability.md, "Files a character names"):

- a ``.glb`` is self-contained: a buffer or image uri that is not ``data:`` is refused
  unless the caller allows it (``_load(allow_external=True)``, or the scope of
  :func:`external_files` with ``allow_glb=True``: ``motions-runtime stylize --allow-external``);
- a ``.gltf`` (and an allowed ``.glb``) reads only the buffers its uris name and checks the
  images they name (never read, copied as uris), each a relative path inside the file's
  folder (``confined_path`` / ``read_confined``), never a hidden file or a file under a
  hidden folder, with a resource's extension (``BUFFER_EXTENSIONS``, ``IMAGE_EXTENSIONS``);
- every external file read is logged at INFO and recorded in the current
  :func:`external_files` scope, so that ``stylize`` can list them.
"""

from __future__ import annotations

import base64
import contextlib
import contextvars
import json
import logging
import os
import stat
import struct
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from motions_runtime import limits
from motions_runtime.errors import FormatError
from motions_runtime.formats.gltf.schema import _DTYPES, _NCOMP, _check_schema

logger = logging.getLogger(__package__)  # one logger for the package: "motions_runtime.formats.gltf"

#: the extensions a buffer / an image uri may end with (what those resources are)
BUFFER_EXTENSIONS = (".bin",)
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".webp", ".ktx2")

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
# glTF normalised integers -> float (spec §3.11): signed types clamp at -1.
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0, 5125: 4294967295.0}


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


@dataclass
class ExternalFiles:
    """The external-file policy of a scope (:func:`external_files`) and what it read:
    ``allow_glb``: a ``.glb`` may read the files its uris name; ``read``: every external
    file read in the scope, in order, each once (resolved paths)."""

    allow_glb: bool = False
    read: list[Path] = field(default_factory=list)


_SCOPE: contextvars.ContextVar[ExternalFiles | None] = contextvars.ContextVar("motions_gltf_external", default=None)


@contextlib.contextmanager
def external_files(allow_glb: bool = False) -> Iterator[ExternalFiles]:
    """A scope in which every glTF read records the external files it reads (the yielded
    :class:`ExternalFiles`' ``read``) and in which a ``.glb`` may read them if ``allow_glb``
    (outside any scope it may not)."""
    scope = ExternalFiles(allow_glb)
    token = _SCOPE.set(scope)
    try:
        yield scope
    finally:
        _SCOPE.reset(token)


def _load(path: str | os.PathLike, *, allow_external: bool | None = None) -> _Raw:
    """Parse a ``.glb`` or ``.gltf`` file; raises ``FormatError`` for anything else.

    ``allow_external``: may a ``.glb`` read the external files its uris name (None: what the
    current :func:`external_files` scope allows, else no). A ``.gltf`` always may, within
    the rules of :func:`confined_path`."""
    p = Path(path)
    data = limits.read_bytes(p, limits.MAX_INPUT_BYTES, "file")
    scope = _SCOPE.get()
    buffers: list[bytes] = []
    glb = data[:4] == _GLB_MAGIC
    if allow_external is None:
        allow_external = scope is not None and scope.allow_glb
    external_ok = allow_external or not glb

    def refuse_glb_uri(what: str, uri: str) -> None:
        if not external_ok:
            raise FormatError(p, f"{what}: uri {uri[:80]!r} names an external file, which a .glb does not read "
                                 f"(a .glb is self-contained; allow it with --allow-external)")

    if glb:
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
            real = confined_path(p, uri, f"buffer {i}", BUFFER_EXTENSIONS)  # its rules first, then the .glb's
            refuse_glb_uri(f"buffer {i}", uri)
            blob = read_confined(p, uri, f"buffer {i}", n, BUFFER_EXTENSIONS)
            logger.info("%s: read the external file %s (buffer %d)", p, real, i)
            if scope is not None and real not in scope.read:
                scope.read.append(real)
        if len(blob) < n:
            raise FormatError(p, f"buffer {i} holds {len(blob)} bytes, byteLength says {n}")
        buffers.append(blob)
    images = doc.get("images", [])
    for i, im in enumerate(images if isinstance(images, list) else []):
        uri = im.get("uri") if isinstance(im, dict) else None
        if uri is not None and not (isinstance(uri, str) and uri.startswith("data:")):
            if not isinstance(uri, str):
                raise FormatError(p, f"image {i}: uri must be a string, got {type(uri).__name__}")
            confined_path(p, uri, f"image {i}", IMAGE_EXTENSIONS)  # never read; copied as a uri into the output
            refuse_glb_uri(f"image {i}", uri)
    return _Raw(p, doc, buffers)


def confined_path(path: str | os.PathLike, uri: str, what: str, extensions: tuple[str, ...] | None = None) -> Path:
    """The file that a relative glTF ``uri`` names, if it lies inside the folder of ``path``.

    The uri is percent-decoded and must be a relative path without ``..``, without a URL
    scheme (``file:``, ``http:``, a drive letter), without a NUL, with no component that
    starts with ``.`` (a hidden file or folder: ``.ssh/id_rsa``, ``.env``), ending with one
    of ``extensions`` (case-insensitive; None: any), and, once symbolic links are resolved,
    must still name something inside the folder: a file from a stranger must not read (and
    copy into the output) whatever the user can read. Raises ``FormatError`` naming
    ``path`` and ``what`` (e.g. ``"buffer 0"``) otherwise."""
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
    if any(x.startswith(".") for x in inner):
        raise FormatError(p, f"{what}: uri {uri!r} names a hidden file or a file in a hidden folder")
    if extensions is not None and not (inner and inner[-1].lower().endswith(extensions)):
        raise FormatError(p, f"{what}: uri {uri!r} does not end with {' / '.join(extensions)}")
    # decided without touching anything outside the folder (links are checked as text)
    if not limits.path_inside(folder, "/".join(inner)):
        raise FormatError(p, f"{what}: uri {uri!r} is a symbolic link out of the character's folder")
    return folder.joinpath(*inner).resolve()


def read_confined(path: str | os.PathLike, uri: str, what: str, length: int,
                  extensions: tuple[str, ...] | None = None) -> bytes:
    """The first ``length`` bytes of the regular file that ``uri`` names inside the folder of
    ``path`` (see ``confined_path``). FIFOs, devices and folders are refused without
    blocking (the file is opened non-blocking and checked with ``fstat``); a file shorter
    than ``length`` gives its bytes (the caller reports the shortfall)."""
    p = Path(path)
    real = confined_path(p, uri, what, extensions)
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
