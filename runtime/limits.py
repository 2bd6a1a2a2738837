"""Resource limits of the runtime's readers and writers (docs/reliability.md).

Every file the runtime reads may come from a stranger. Each reader checks what a file
*declares* (frame counts, accessor counts, buffer lengths, image sizes, key times) against
these limits and against the bytes the file actually holds **before** it allocates, so that a
tiny hostile file gives one clear ``FormatError`` / ``BundleError`` instead of exhausting
memory. The limits are far above every real asset we know (the largest, the 0 A.D.
infantry GLB, is 32 MB with 247 clips; the longest clip ~3 minutes) and far below what
would take a machine down; a user with a bigger asset can raise them through the
environment variable named beside each (an integer or float), read once, on first use; a value
that is not a positive number is a ``SettingError``, never silently ignored.

The figures are module constants so that tests and the docs name one number.
"""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING


def _env_num(name: str, default, kind=int):
    """``default``, or the value of ``$name`` (unset or empty: the default). A value that is
    not a positive finite ``kind`` (``abc``, ``0``, ``-5``, ``1e6`` for an integer) is a
    ``SettingError`` naming the variable: a limit the user meant to set is never silently
    replaced by the default."""
    v = os.environ.get(name, "")
    if not v.strip():
        return default
    try:
        x = kind(v)
    except ValueError:
        x = None
    if x is None or not 0 < x < float("inf"):
        from motions_runtime.errors import SettingError

        what = "integer" if kind is int else "number"
        raise SettingError(f"${name}={v[:40]!r} is not a positive {what} (unset it for the default, {default})")
    return x


# The limits a user may raise through the environment: constant -> (variable, default,
# kind). They are module attributes like the fixed ones below (``limits.MAX_TEXT_BYTES``),
# read from the environment all at once on the first access of any of them (module
# ``__getattr__``), so that a bad value is a ``SettingError`` where the program uses limits
# (one line from the CLI), not a traceback while the package is imported.
_FROM_ENV: dict[str, tuple[str, int | float, type]] = {
    # Largest binary input read (a .glb, an external glTF buffer, an image), bytes (512 MiB).
    "MAX_INPUT_BYTES": ("MOTIONS_MAX_INPUT_BYTES", 512 << 20, int),
    # Largest text input (BVH, .egg, decompressed .egg.pz, DeepMimic JSON, glTF JSON, URDF),
    # bytes (64 MiB; the largest CMU BVH is 3.4 MB). Parsing text into tokens costs ~10x its size.
    "MAX_TEXT_BYTES": ("MOTIONS_MAX_TEXT_BYTES", 64 << 20, int),
    # Most joints a skeleton may have (0 A.D. rigs have ~100, Mixamo 65, SMPL 24).
    "MAX_JOINTS": ("MOTIONS_MAX_JOINTS", 4096, int),
    # Most frames a read clip may have after resampling (9.3 h at 30 fps).
    "MAX_FRAMES": ("MOTIONS_MAX_FRAMES", 1_000_000, int),
    # Most frames x joints of one read or resampled clip: its (F, J, 4) float64 rotations are
    # then at most 128 MB (e.g. 40 000 frames of a 100-joint rig, 22 min at 30 fps).
    "MAX_FRAME_VALUES": ("MOTIONS_MAX_FRAME_VALUES", 4_000_000, int),
    # Most frames ``stylize`` generates per clip (``--frames`` / ``--seconds``): 5.5 min at
    # 30 fps. The sampler's memory is linear in frames (about 90 KB per frame on the bundled
    # characters), so this bounds it near 1 GB.
    "MAX_OUTPUT_FRAMES": ("MOTIONS_MAX_OUTPUT_FRAMES", 10_000, int),
    # Largest key time / clip duration read, seconds (one day).
    "MAX_SECONDS": ("MOTIONS_MAX_SECONDS", 86_400.0, float),
    # Most elements of one glTF accessor (count), in any case never more than its bytes allow.
    "MAX_ACCESSOR_ELEMENTS": ("MOTIONS_MAX_ACCESSOR_ELEMENTS", 100_000_000, int),
    # Most pixels of a prompt image or video frame, checked from the file's header before it
    # is decoded (Pillow's own bomb limit is 89 M and only warns; 40 M = e.g. 8000 x 5000,
    # 120 MB as RGB).
    "MAX_IMAGE_PIXELS": ("MOTIONS_MAX_IMAGE_PIXELS", 40_000_000, int),
    # Most frames a prompt video may declare.
    "MAX_VIDEO_FRAMES": ("MOTIONS_MAX_VIDEO_FRAMES", 100_000, int),
    # Most entries (phrases) of a bundle's style bank, checked from the .npz headers before
    # any array is loaded (the shipped banks have ~100-300).
    "MAX_BANK_ENTRIES": ("MOTIONS_MAX_BANK_ENTRIES", 100_000, int),
}

if TYPE_CHECKING:  # what __getattr__ gives, for type checkers and readers
    MAX_INPUT_BYTES: int
    MAX_TEXT_BYTES: int
    MAX_JOINTS: int
    MAX_FRAMES: int
    MAX_FRAME_VALUES: int
    MAX_OUTPUT_FRAMES: int
    MAX_SECONDS: float
    MAX_ACCESSOR_ELEMENTS: int
    MAX_IMAGE_PIXELS: int
    MAX_VIDEO_FRAMES: int
    MAX_BANK_ENTRIES: int


def env_limits() -> dict[str, int | float]:
    """Every environment-settable limit, constant name -> value, read and checked now
    (``SettingError`` naming the first variable that is set to something unusable)."""
    return {name: _env_num(var, default, kind) for name, (var, default, kind) in _FROM_ENV.items()}


def __getattr__(name: str):
    if name in _FROM_ENV:
        globals().update(env_limits())
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _limit(name: str):
    """A limit's current value (as ``limits.NAME`` reads it; tests may patch it)."""
    return getattr(sys.modules[__name__], name)


MAX_BUNDLE_DIM: int = 100_000
"""Largest dimension a bundle manifest may declare (source_frames, feature and model widths,
schedule steps)."""

MIN_FRAME_TIME: float = 1e-4
"""Smallest frame time accepted (10 kHz); smaller ones (``Frame Time: 1e-300``) are errors."""

MAX_FRAME_TIME: float = 10.0
"""Largest frame time accepted (0.1 Hz)."""

MAX_JSON_DEPTH: int = 64
"""Deepest nesting of a glTF or manifest JSON document (glTF needs ~8)."""

MAX_NAME_CHARS: int = 256
"""Longest animation name / style prompt accepted on the command line, characters."""

MAX_PROMPT_CHARS: int = 2000
"""Longest text prompt, characters (the tokenizer truncates at 256 tokens anyway)."""


# --------------------------------------------------------------------------- checks
def check_size(path, nbytes: int, limit: int, what: str = "file") -> None:
    """``FormatError`` when ``nbytes`` (of ``path``) is over ``limit``."""
    if nbytes > limit:
        from motions_runtime.errors import FormatError

        raise FormatError(path, f"{what} of {nbytes} bytes is over the limit of {limit} bytes "
                                f"(docs/reliability.md)")


def check_clip(path, frames: int, joints: int, what: str = "clip") -> None:
    """``FormatError`` (naming ``path``, ``what``) when a clip of ``frames`` x ``joints`` is
    over ``MAX_FRAMES`` / ``MAX_FRAME_VALUES`` / ``MAX_JOINTS``: call before allocating."""
    from motions_runtime.errors import FormatError

    max_joints, max_frames, max_values = _limit("MAX_JOINTS"), _limit("MAX_FRAMES"), _limit("MAX_FRAME_VALUES")
    if joints > max_joints:
        raise FormatError(path, f"{what}: {joints} joints is over the limit of {max_joints}")
    if frames > max_frames or frames * max(joints, 1) > max_values:
        raise FormatError(path, f"{what}: {frames} frames x {joints} joints is over the limit of {max_frames} "
                                f"frames and {max_values} frame-joints (docs/reliability.md)")


def read_fd_upto(fd: int, n: int) -> bytes:
    """At most ``n`` bytes of an open file descriptor, in 16 MiB reads (fewer at its end)."""
    chunks, left = [], n
    while left > 0:
        c = os.read(fd, min(left, 1 << 24))
        if not c:
            break
        chunks.append(c)
        left -= len(c)
    return b"".join(chunks)


def read_bytes(path, limit: int, what: str = "file") -> bytes:
    """The bytes of the regular file ``path``, refusing files over ``limit`` bytes before
    reading them (and FIFOs or devices, without blocking): ``FormatError`` otherwise."""
    import stat

    from motions_runtime.errors import FormatError

    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as e:
        raise FormatError(path, f"cannot read the {what}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FormatError(path, f"the {what} is not a regular file")
        check_size(path, st.st_size, limit, what)
        data = read_fd_upto(fd, limit + 1)
        check_size(path, len(data), limit, what)  # grew while being read
        return data
    except OSError as e:
        raise FormatError(path, f"cannot read the {what}: {e.strerror or e}") from None
    finally:
        os.close(fd)


def read_text(path, limit: int = None, what: str = "file", errors: str = "strict") -> str:  # type: ignore[assignment]
    """``read_bytes`` (``MAX_TEXT_BYTES`` by default) decoded as UTF-8 (a BOM is dropped);
    undecodable bytes are a ``FormatError`` unless ``errors="replace"``."""
    from motions_runtime.errors import FormatError

    data = read_bytes(path, _limit("MAX_TEXT_BYTES") if limit is None else limit, what)
    try:
        return data.decode("utf-8-sig", errors=errors)
    except UnicodeDecodeError as e:
        raise FormatError(path, f"the {what} is not UTF-8 text (byte {e.start})") from None


def json_depth_ok(doc, limit: int = MAX_JSON_DEPTH) -> bool:
    """True when the parsed JSON ``doc`` nests at most ``limit`` deep (checked without
    recursion)."""
    stack = [(doc, 1)]
    while stack:
        x, d = stack.pop()
        if d > limit:
            return False
        if isinstance(x, dict):
            stack.extend((v, d + 1) for v in x.values())
        elif isinstance(x, list):
            stack.extend((v, d + 1) for v in x)
    return True


def parse_json(path, text, what: str = "JSON file", *, allow_nan: bool = True):
    """``json.loads`` with every failure (syntax, nesting deeper than ``MAX_JSON_DEPTH``,
    and NaN/Infinity literals unless ``allow_nan``) as one ``FormatError`` naming ``path``."""
    import json

    from motions_runtime.errors import FormatError

    def bad_constant(c):
        raise ValueError(f"{c} is not valid JSON")

    try:
        doc = json.loads(text, parse_constant=None if allow_nan else bad_constant)
    except json.JSONDecodeError as e:
        raise FormatError(path, f"the {what} is not valid JSON: {e.msg} at line {e.lineno}") from None
    except (ValueError, RecursionError, UnicodeDecodeError) as e:
        msg = "nests too deeply" if isinstance(e, RecursionError) else str(e)[:80]
        raise FormatError(path, f"the {what} is not valid JSON: {msg}") from None
    if not json_depth_ok(doc):
        raise FormatError(path, f"the {what} nests deeper than {MAX_JSON_DEPTH} levels")
    return doc


def text_problem(value: str, max_chars: int) -> str | None:
    """Why ``value`` cannot be a style prompt or an animation name, or None when it can: it
    must be encodable as UTF-8 (no lone surrogates, which is what undecodable command-line
    bytes become), hold no control characters (C0, DEL, C1: they would reach terminals and
    glTF JSON raw) and be at most ``max_chars`` characters."""
    import unicodedata

    if not isinstance(value, str):
        return f"must be text, got {type(value).__name__}"
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as e:
        return f"is not valid UTF-8 (undecodable byte or lone surrogate at character {e.start})"
    for i, ch in enumerate(value):
        if unicodedata.category(ch) == "Cc":
            return f"holds a control character {ch!r} at character {i}"
    if len(value) > max_chars:
        return f"is {len(value)} characters long, over the limit of {max_chars}"
    return None


def path_inside(root, rel: str, max_links: int = 40) -> bool:
    """True when the relative path ``rel`` under the folder ``root`` names something inside
    ``root`` once symbolic links are followed, decided **without touching anything outside
    it**: each component is ``lstat``-ed only while the walk is still inside, and a link's
    target is checked as text before it is followed. A missing component ends the walk
    (True: the caller reports the missing file). Absolute ``rel`` or one that leaves by
    ``..`` is False."""
    import stat

    top = os.path.realpath(root)

    def inside(x: str) -> bool:
        return x == top or x.startswith(top.rstrip(os.sep) + os.sep)

    if os.path.isabs(rel):
        return False
    parts = [x for x in rel.replace("\\", "/").split("/") if x not in ("", ".")]
    cur, links = top, 0
    while parts:
        part = parts.pop(0)
        if part == "..":
            cur = os.path.dirname(cur)
            if not inside(cur):
                return False
            continue
        nxt = os.path.join(cur, part)
        try:
            st = os.lstat(nxt)
        except OSError:
            return True
        if not stat.S_ISLNK(st.st_mode):
            cur = nxt
            continue
        links += 1
        if links > max_links:
            return False
        target = os.readlink(nxt)
        if os.path.isabs(target):
            target = os.path.normpath(target)
            if not inside(target):
                return False
            cur, parts = top, [x for x in os.path.relpath(target, top).split(os.sep) if x not in ("", ".")] + parts
        else:
            parts = [x for x in target.replace("\\", "/").split("/") if x not in ("", ".")] + parts
    return inside(cur)
