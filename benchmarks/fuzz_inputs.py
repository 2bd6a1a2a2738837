#!/usr/bin/env python
"""Mutation fuzzer of the runtime's readers and writers (docs/reliability.md).

Seeds are small real files built from the bundled sample data (a GLB character, the same
as a ``.gltf`` with an external buffer, a cropped CMU BVH, a cropped DeepMimic clip and its
URDF, the Panda3D walk ``.egg.pz``, a character bundle's ``manifest.json`` and its
``style_bank.npz``, a PNG and an animated GIF). Each case mutates one seed: byte flips / inserts / deletes / truncation,
structure-aware JSON edits (a value replaced by one of the wrong type or an extreme number,
a key dropped, deep nesting), numeric-token edits of the text formats (``Frames:
10000000``, ``Frame Time: 1e-300``), hostile uris, PNG headers of huge images with valid
CRCs, zlib bombs. The case runs in a process forked from this one (the runtime already
imported) under a time cap (SIGALRM) and an address-space cap (RLIMIT_AS); the parent reaps
it with ``wait4`` and records its peak RSS. A case passes when it either succeeds or raises
one ``MotionsError`` whose message is a single line, within the caps, with peak RSS at most
1 GB, its input files byte-identical afterwards and no partial output (no ``*.tmp`` left;
an output file only when the case succeeded).

What each kind runs:
    glb, gltf   ``read_gltf`` then ``add_animations`` (the first clip, renamed) -> out.glb
    bvh         ``read_bvh`` then ``write_bvh`` -> out.bvh
    deepmimic   ``read_deepmimic`` (clip mutated, or the URDF)
    egg         ``read_egg`` (the animation mutated, as .egg or .egg.pz)
    manifest    ``motions-runtime info`` in-process (stdout/stderr captured) and the
                sampler settings the manifest implies (``stylize.resolve_settings``)
    image, gif  ``prompts.load_image`` / ``prompts.load_video_frames``
    bank        ``style_bank.load_bank`` (a bundle's ``style_bank.npz``: .npy headers that
                declare huge shapes or other dtypes over the same data, dropped arrays)

The command kinds run commands in processes forked from the case process (the sampling of
``motions-runtime stylize`` replaced by a fixed clip, as in tests/test_hostile_inputs.py):
    concurrent  2-4 writers started at once on one output (``stylize`` -> out.glb, with or
                without --bvh out.bvh; ``add_animations``; ``write_bvh``; ``atomic_write_bytes``),
                random sleeps before the temporary file is made and renamed, over an old
                output or none, with or without a reader reading it over and over: each
                output is byte-for-byte the whole file of exactly one writer and reads back,
                every read saw a whole file, every writer exits 0 or with one line
    signal      SIGINT or SIGTERM to ``stylize`` after a random delay (0-1.3 x its own run
                time) or at a hooked instant (the temporary file about to be made / just made,
                half a GLB written, just before / after the rename, the clean-up's unlink):
                the whole output or no new output, no ``.tmp``, exit 130 / 143 with one stderr
                line that tells the truth about the outputs (or 0, finished)
    env         hostile ``MOTIONS_*`` values (the limits of ``limits._FROM_ENV``:
                empty, negative, NaN, huge, non-numeric, non-UTF-8, tiny; ``MOTIONS_MODELS``
                / ``MOTIONS_ENCODERS`` / ``MOTIONS_DATA``: missing, a file, a FIFO, a loop, a
                name too long, non-UTF-8, a list, folders of broken bundles) for ``info``,
                ``data``, ``stylize``, ``find_bundle`` + ``find_encoders`` or a reader: works,
                or one line that, from the CLI, names a variable that is set

Usage (from the repository root)::

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/fuzz_inputs.py --cases 10000 --seed 0 --workers 1 \
        --out benchmarks/results/fuzz_inputs_10k.json
    .venv/bin/python benchmarks/fuzz_inputs.py --cases 300 --seed 1     # the CI sample size

Writes ``benchmarks/results/fuzz_inputs.json`` (``--out``) and prints the Markdown table of
docs/reliability.md. Each distinct failure (kind, exception type, innermost runtime frame)
is listed with the path of one input that reproduces it (kept under ``--keep DIR``).
"""

from __future__ import annotations

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    __import__("os").environ.setdefault(_v, "1")

import argparse
import base64
import contextlib
import hashlib
import io
import json
import os
import random
import resource
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
import zlib
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
BUNDLE = ROOT / "models" / "bundles" / "wuson-walk"
#: the kinds that run commands in processes of their own (section "command kinds" below)
COMMAND_KINDS = ("concurrent", "signal", "env")
KINDS = ("glb", "gltf", "bvh", "deepmimic", "egg", "manifest", "image", "gif", "bank") + COMMAND_KINDS
MEMORY_OK = 1 << 30  # peak RSS a case may reach (1 GiB)


# =============================================================================== seeds
def _glb_parts(data: bytes) -> tuple[dict, bytes]:
    jlen = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + jlen])
    pos = 20 + jlen
    blob = b""
    if pos + 8 <= len(data):
        blen = struct.unpack_from("<I", data, pos)[0]
        blob = data[pos + 8:pos + 8 + blen]
    return doc, blob


def _glb_bytes(doc: dict, blob: bytes) -> bytes:
    js = _dumps(doc)
    js += b" " * (-len(js) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    out = struct.pack("<I", len(js)) + b"JSON" + js
    if blob:
        out += struct.pack("<I", len(blob)) + b"BIN\0" + blob
    return b"glTF" + struct.pack("<II", 2, 12 + len(out)) + out


def _png(w: int, h: int, pixels: bytes | None = None) -> bytes:
    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    raw = pixels if pixels is not None else b"".join(b"\0" + bytes((x * 7 + y * 3) % 256 for x in range(w * 3))
                                                      for y in range(h))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def build_seeds(folder: Path) -> dict[str, dict[str, bytes]]:
    """kind -> {file name: bytes} of the seed files (the first file is the one mutated,
    except where the mutator says otherwise)."""
    from PIL import Image

    seeds: dict[str, dict[str, bytes]] = {}
    glb = (DATA / "characters" / "zeroad" / "hawk.glb").read_bytes()
    seeds["glb"] = {"char.glb": glb}
    doc, blob = _glb_parts(glb)
    doc = dict(doc, buffers=[{"uri": "char.bin", "byteLength": len(blob)}])
    seeds["gltf"] = {"char.gltf": json.dumps(doc).encode(), "char.bin": blob}
    lines = (DATA / "human" / "cmu" / "01_01.bvh").read_text().split("\n")
    m = next(i for i, ln in enumerate(lines) if ln.strip() == "MOTION")
    bvh = lines[: m + 1] + ["Frames: 6", lines[m + 2]] + lines[m + 3: m + 9]
    seeds["bvh"] = {"clip.bvh": ("\n".join(bvh) + "\n").encode()}
    dm = json.loads((DATA / "human" / "deepmimic" / "humanoid3d_walk.txt").read_text())
    dm["Frames"] = dm["Frames"][:6]
    seeds["deepmimic"] = {"clip.txt": json.dumps(dm, indent=1).encode(),
                          "humanoid.urdf": (DATA / "human" / "deepmimic" / "humanoid.urdf").read_bytes()}
    anim = zlib.decompress((DATA / "characters" / "panda" / "panda-walk4.egg.pz").read_bytes())
    seeds["egg"] = {"panda-walk4.egg.pz": zlib.compress(anim),
                    "panda-model.egg.pz": (DATA / "characters" / "panda" / "panda-model.egg.pz").read_bytes()}
    seeds["manifest"] = {"manifest.json": (BUNDLE / "manifest.json").read_bytes()}
    seeds["image"] = {"style.png": _png(24, 16)}
    buf = io.BytesIO()
    frames = [Image.new("RGB", (20, 12), (40 * i, 90, 200 - 30 * i)) for i in range(4)]
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=50, loop=0)
    seeds["gif"] = {"style.gif": buf.getvalue()}
    seeds["bank"] = {"style_bank.npz": (BUNDLE / "style_bank.npz").read_bytes()}
    # the command kinds' inputs (unmutated: what is hostile there is the timing or the environment)
    seeds["concurrent"] = {"char.glb": glb}
    seeds["signal"] = {"char.glb": glb}
    seeds["env"] = {"char.glb": glb, "clip.bvh": seeds["bvh"]["clip.bvh"], "style.png": seeds["image"]["style.png"],
                    "style.gif": seeds["gif"]["style.gif"], **seeds["deepmimic"]}
    z = zlib.compressobj(1)
    chunk = b" 0" * (1 << 19)
    seeds["_bomb"] = {"bomb": z.compress(b"<Table> {") + b"".join(z.compress(chunk) for _ in range(70)) + z.flush()}
    return seeds


# =============================================================================== mutators
INTERESTING_NUMBERS = [0, -1, 1, 2, 7, 255, 65535, 2 ** 31 - 1, 2 ** 31, 2 ** 32, 2 ** 53, 2 ** 63, 10 ** 7, 10 ** 9,
                       -(10 ** 9), 1e300, -1e300, 1e-300, 1e-7, 0.5, 1000.0, 1e6, -0.0]
INTERESTING_TEXT = ["NaN", "Infinity", "-Infinity", "1e309", "-1e309", "nan", "inf", "abc", "", "0x10", "1e-300",
                    "10000000", "1000000000", "-5", "1000", "1e6", "3.5", "\u0000", "\udcff"]
HOSTILE_URIS = ["/etc/passwd", "../outside.bin", "..%2F..%2Fetc%2Fpasswd", "/dev/zero", "file:///etc/passwd",
                "C:\\Windows\\win.ini", "link_out.bin", "fifo.bin", "sub", "data:application/octet-stream;base64,@@",
                "char.bin%00", "http://example.com/x.bin", "", ".hidden.bin", "sub/.git/x.bin", "%2Echar.bin",
                "char.txt", "char.bin.json", "char.bin"]


def _deep(n: int, leaf=0):
    """``n`` nested lists; deep ones as a marker that ``_dumps`` expands (json.dumps would
    hit Python's recursion limit writing them)."""
    if n >= 200:
        return f"__DEEP_{n}__"
    x = leaf
    for _ in range(n):
        x = [x]
    return x


def _dumps(doc) -> bytes:
    """JSON bytes of a (mutated) document: NaN/Infinity literals allowed, deep markers
    expanded into real nesting."""
    import re

    text = json.dumps(doc, allow_nan=True)
    return re.sub(r'"__DEEP_(\d+)__"', lambda m: "[" * int(m.group(1)) + "0" + "]" * int(m.group(1)), text).encode()


def _weird_value(rng: random.Random):
    r = rng.random()
    if r < 0.35:
        return rng.choice(INTERESTING_NUMBERS)
    if r < 0.5:
        return rng.choice(["abc", "", "7", "many", "../../x", "\x07bell", "\u202eevil", "ddim", "cosine"])
    if r < 0.62:
        return rng.choice([[], [1], [1, 2, 3], ["a"], [[0, 0, 0]], [-1]])
    if r < 0.72:
        return rng.choice([{}, {"a": 1}, {"bufferView": 0}])
    if r < 0.8:
        return rng.choice([None, True, False])
    if r < 0.85:
        return _deep(rng.choice([40, 200, 5000]))
    return float("nan") if rng.random() < 0.5 else float("inf")


def _paths(doc, limit: int = 4000) -> list[tuple]:
    """Paths (tuples of keys / indices) of every node of a JSON document (iterative)."""
    out, stack = [], [((), doc)]
    while stack and len(out) < limit:
        p, x = stack.pop()
        out.append(p)
        if isinstance(x, dict):
            stack.extend((p + (k,), v) for k, v in x.items())
        elif isinstance(x, list):
            items = list(enumerate(x))
            if len(items) > 24:  # long numeric arrays: a sample of their elements
                items = items[:8] + items[-8:]
            stack.extend((p + (i,), v) for i, v in items)
    return out


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


def mutate_json(doc, rng: random.Random, n: int = 1):
    """``n`` structure-aware edits of a parsed JSON document (a deep copy is edited)."""
    doc = json.loads(json.dumps(doc, allow_nan=True))
    for _ in range(n):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            return _weird_value(rng)
        p = rng.choice(paths)
        parent, key = _get(doc, p[:-1]), p[-1]
        op = rng.random()
        if op < 0.55:
            parent[key] = _weird_value(rng)
        elif op < 0.7:
            del parent[key]
        elif op < 0.8 and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * rng.choice([-1, 10 ** 6, 10 ** 12, 1e-9]) + rng.choice([0, 1, -1])
        elif op < 0.9 and isinstance(parent, list):
            parent.insert(key, json.loads(json.dumps(parent[key])))
        else:
            parent[key] = [parent[key]] if rng.random() < 0.5 else {"x": parent[key]}
    return doc


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.choice([1, 1, 2, 4, 16])):
        op = rng.random()
        if not b:
            b += bytes(rng.randrange(256) for _ in range(8))
        i = rng.randrange(len(b))
        if op < 0.35:
            b[i] ^= 1 << rng.randrange(8)
        elif op < 0.55:
            b[i] = rng.choice([0, 0xFF, 0x7F, 0x80, ord("9"), ord("-"), ord("{"), ord("\n")])
        elif op < 0.7:
            del b[i:i + rng.randrange(1, 64)]
        elif op < 0.8:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 16)))
        elif op < 0.9:
            j = rng.randrange(len(b))
            b[i:i] = b[j:j + rng.randrange(1, 256)]
        else:
            del b[i:]
    return bytes(b)


def mutate_tokens(text: str, rng: random.Random) -> str:
    """Edit numeric tokens and lines of a text format (BVH, egg)."""
    lines = text.split("\n")
    for _ in range(rng.choice([1, 1, 2, 3])):
        op = rng.random()
        i = rng.randrange(len(lines))
        toks = lines[i].split()
        if op < 0.5 and toks:
            k = rng.randrange(len(toks))
            toks[k] = rng.choice(INTERESTING_TEXT)
            lines[i] = " ".join(toks)
        elif op < 0.6:
            del lines[i]
        elif op < 0.7:
            lines.insert(i, lines[rng.randrange(len(lines))])
        elif op < 0.8:
            lines[i] = lines[i] + " " + rng.choice(["{", "}", "<Joint> x {", "CHANNELS 3 Xrotation", "0 0 0"])
        else:
            lines = lines[:i]
            if not lines:
                lines = [""]
    return "\n".join(lines)


@dataclass
class Case:
    """One fuzz case: kind, files to write (name -> bytes), what was done, the extra
    set-up the mutation needs (symlinks, FIFOs) and the file the target reads."""

    index: int
    kind: str
    files: dict[str, bytes]
    what: str
    links: dict[str, str] = field(default_factory=dict)
    fifos: list[str] = field(default_factory=list)
    plan: dict = field(default_factory=dict)  # the command kinds: what to run and when (JSON-able)


def make_case(index: int, kind: str, seeds: dict, rng: random.Random) -> Case:
    files = dict(seeds[kind])
    if kind in COMMAND_KINDS:
        plan, what = make_plan(kind, rng)
        return Case(index, kind, files, what, plan=plan)
    main = next(iter(files))
    links: dict[str, str] = {}
    fifos: list[str] = []
    r = rng.random()
    if kind in ("glb", "gltf"):
        if kind == "glb":
            doc, blob = _glb_parts(files[main])
        else:
            doc, blob = json.loads(files[main]), files["char.bin"]
        if r < 0.15:
            uri = rng.choice(HOSTILE_URIS)
            tgt = rng.choice(["buffers", "images"])
            doc = json.loads(json.dumps(doc))
            if tgt == "buffers" or not doc.get("images"):
                doc["buffers"][0]["uri"] = uri
            else:
                doc["images"][0]["uri"] = uri
            what = f"{tgt} uri {uri!r}"
            if kind == "glb":
                blob = blob  # keep the BIN chunk: an uri must still not be read
            if uri == "link_out.bin":
                links["link_out.bin"] = "../outside.bin"
            elif uri == "fifo.bin":
                fifos.append("fifo.bin")
        elif r < 0.8:
            n = rng.choice([1, 1, 1, 2, 3])
            doc = mutate_json(doc, rng, n)
            what = f"{n} JSON edit(s)"
        else:
            blob = mutate_bytes(blob, rng)
            what = "BIN bytes"
        if kind == "glb":
            data = _glb_bytes(doc, blob) if isinstance(doc, dict) else _dumps(doc)
            files[main] = mutate_bytes(data, rng) if rng.random() < 0.1 else data
        else:
            files[main] = _dumps(doc)
            files["char.bin"] = blob
        return Case(index, kind, files, what, links, fifos)
    if kind in ("deepmimic", "manifest"):
        target = main if (kind == "manifest" or rng.random() < 0.85) else "humanoid.urdf"
        if target.endswith(".urdf"):
            files[target] = mutate_bytes(files[target], rng) if r < 0.5 else mutate_tokens(
                files[target].decode(), rng).encode("utf-8", "surrogatepass")
            return Case(index, kind, files, "URDF edit")
        if r < 0.8:
            n = rng.choice([1, 1, 2, 3])
            files[target] = _dumps(mutate_json(json.loads(files[target]), rng, n))
            return Case(index, kind, files, f"{n} JSON edit(s)")
        files[target] = mutate_bytes(files[target], rng)
        return Case(index, kind, files, "bytes")
    if kind == "bvh":
        if r < 0.1:  # a joint flood: thousands of JOINT blocks (over limits.MAX_JOINTS = 4096)
            n = rng.choice([100, 5000, 20000])
            text = files[main].decode()
            m = text.index("MOTION")
            close = text.rindex("}", 0, m)
            files[main] = (text[:close] + "JOINT flood{OFFSET 0 1 0}\n" * n + text[close:]).encode()
            return Case(index, kind, files, f"{n} extra joints")
        if r < 0.15:  # a data flood: far more values than Frames declares
            n = rng.choice([10, 1000, 200000])
            files[main] = files[main] + b"0 " * (n * 96) + b"\n"
            return Case(index, kind, files, f"{n} x 96 extra values")
        if r < 0.7:
            files[main] = mutate_tokens(files[main].decode(), rng).encode("utf-8", "surrogatepass")
            return Case(index, kind, files, "token edit")
        files[main] = mutate_bytes(files[main], rng)
        return Case(index, kind, files, "bytes")
    if kind == "egg":
        if r > 0.9:  # the model egg instead of the animation
            model = zlib.decompress(files["panda-model.egg.pz"]).decode()
            files["panda-model.egg.pz"] = zlib.compress(mutate_tokens(model, rng).encode("utf-8", "surrogatepass"))
            return Case(index, kind, files, "model token edit")
        text = zlib.decompress(files[main]).decode()
        if r < 0.05:
            files[main] = seeds["_bomb"]["bomb"]  # a zlib bomb: ~300 KB inflating to 70 MB
            return Case(index, kind, files, "zlib bomb")
        if r < 0.75:
            data = mutate_tokens(text, rng).encode("utf-8", "surrogatepass")
            files[main] = zlib.compress(data)
            return Case(index, kind, files, "token edit")
        files[main] = mutate_bytes(files[main], rng) if r < 0.85 else zlib.compress(mutate_bytes(text.encode(), rng))
        return Case(index, kind, files, "bytes")
    if kind == "image":
        if r < 0.2:
            w, h = rng.choice([(12000, 12000), (100000, 1), (1, 100000), (0, 5), (65535, 65535), (8000, 5001)])
            # a header that declares a huge image over a tiny compressed body
            files[main] = _png(w, h, pixels=b"\0" * 64) if w and h else _png(24, 16)[:16] + struct.pack(">II", w, h)
            return Case(index, kind, files, f"PNG header {w}x{h}")
        if r < 0.3:  # cut: without IEND (Pillow decoded such a file), or inside IDAT
            cut = rng.choice([12, 4, 30, len(files[main]) // 2])
            files[main] = files[main][:-cut]
            return Case(index, kind, files, f"PNG cut by {cut} bytes")
        files[main] = mutate_bytes(files[main], rng)
        return Case(index, kind, files, "bytes")
    if kind == "bank":
        if r < 0.6:
            files[main], what = mutate_npz(files[main], rng)
            return Case(index, kind, files, what)
        files[main] = mutate_bytes(files[main], rng)
        return Case(index, kind, files, "bytes")
    files[main] = mutate_bytes(files[main], rng)  # gif
    return Case(index, kind, files, "bytes")


HOSTILE_SHAPES = [(10 ** 9, 384), (60, 10 ** 7), (2 ** 40, 2 ** 40), (), (60,), (61, 384), (0, 384), (60, 384, 2),
                  (1,), (10 ** 6, 1)]
HOSTILE_DESCRS = ["|O", "<i8", "<U1000000", "<f8", "|b1", "<c16", "V8"]


def mutate_npz(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    """Structure-aware edits of an ``.npz`` (a zip of ``.npy`` files): one member's header
    declares another shape or dtype over its unchanged data, or a member is dropped."""
    import zipfile

    from numpy.lib import format as npf

    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    name = rng.choice(sorted(members))
    op = rng.random()
    if op < 0.2:
        del members[name]
        what = f"no {name}"
    else:
        f = io.BytesIO(members[name])
        npf.read_magic(f)
        shape, fortran, dtype = npf.read_array_header_1_0(f)
        body = members[name][f.tell():]
        d = {"descr": npf.dtype_to_descr(dtype), "fortran_order": fortran, "shape": shape}
        if op < 0.6:
            d["shape"] = rng.choice(HOSTILE_SHAPES)
        else:
            d["descr"] = rng.choice(HOSTILE_DESCRS)
        out = io.BytesIO()
        npf.write_array_header_1_0(out, d)  # magic, version and header
        members[name] = out.getvalue() + body
        what = f"{name} header {d['descr']} {d['shape']}"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for n, b in members.items():
            zf.writestr(n, b)
    return buf.getvalue(), what


# =============================================================================== command kinds
# concurrent, signal and env run real commands (``motions-runtime stylize`` in-process with the
# sampling replaced by a fixed clip, as tests/test_hostile_inputs.py's ``_fake_stylize`` does,
# and the atomic writers) in processes forked from the case process, and judge what is left.

SIGNAL_HOOKS = ("tmp-open-before", "tmp-open-after", "save-midway", "replace-before", "replace-after", "tmp-unlink")
CONCURRENT_OPS = ("stylize", "stylize+bvh", "glb", "bvh", "bytes")
ENV_COMMANDS = ("info", "data", "bundle", "read", "stylize")
ENV_NUMBERS = ["", " ", "0", "-1", "-5", "1", "2", "nan", "NaN", "inf", "-inf", "1e309", "1e6", "2.5", "abc", "0x10",
               "1_000", "\u0663", " 12 ", "9" * 5000, "99999999999999999999999", "1e-300", "5\n6", "+7", "007",
               "\udcff\udcfe", "12\udcff", "\u202e1"]
ENV_PATHS = ["", " ", "/nonexistent/motions", "{f}/afile.txt", "{f}/fifo", "/dev/null", "{f}/noperm", "{f}/loop",
             "{f}/" + "n" * 300, "{f}/\udcff\udcfe", "{f}/nope:{f}:/nonexistent", "~", "relative/dir", "{f}/bad-bundles",
             "{f}/good-data", "{f}/new\nline", "/"]
#: set by run_cases before forking: the seed clip (hawk's first animation), the Wuson skeleton,
#: the signal command's wall time and the bytes every writer's output must have
_PRE: dict = {}
_TIME_CAP: list = [20.0]  # the case's CPU cap (set in _child): a command kind's wall limit is 2x it
_RESULT_FD: list = [None]  # the case process's result pipe (set in _child), closed in its own children


class CaseFailure(Exception):
    """A command kind's case broke a promise: ``outcome`` classifies it as the other kinds
    are classified (traceback, hang, partial, contract)."""

    def __init__(self, outcome: str, message: str, where: str = ""):
        super().__init__(message)
        self.outcome, self.where = outcome, where


def make_plan(kind: str, rng: random.Random) -> tuple[dict, str]:
    """What a command kind's case runs (JSON-able), and its one-line description."""
    if kind == "concurrent":
        op, n = rng.choice(CONCURRENT_OPS), rng.choice([2, 2, 3, 4])
        plan = {"op": op, "writers": n, "reader": rng.random() < 0.4, "existing": rng.random() < 0.5,
                "jitter_ms": rng.choice([0, 0, 1, 5])}
        what = (f"{n} x {op}{' + reader' if plan['reader'] else ''}{', over an old output' if plan['existing'] else ''}"
                f", jitter {plan['jitter_ms']} ms")
        return plan, what
    if kind == "signal":
        plan = {"sig": rng.choice(["SIGINT", "SIGTERM"]), "bvh": rng.random() < 0.5, "existing": rng.random() < 0.25}
        if rng.random() < 0.6:
            plan["delay"] = round(rng.uniform(0.0, 1.3), 4)  # x the command's own wall time
            when = f"after {plan['delay']:.2f} x its run time"
        else:
            plan["hook"], plan["call"] = rng.choice(SIGNAL_HOOKS), rng.choice([1, 1, 2, 3])
            when = f"at {plan['hook']} #{plan['call']}"
        what = (f"{plan['sig']} {when} to stylize -o out.glb{' --bvh out.bvh' if plan['bvh'] else ''}"
                f"{' over an old output' if plan['existing'] else ''}")
        return plan, what
    from motions_runtime import limits, paths

    limit_vars = sorted(v for v, _, _ in limits._FROM_ENV.values())
    path_vars = [paths.MODELS_ENV, paths.ENCODERS_ENV, paths.DATA_ENV]
    env = {}
    for _ in range(rng.choice([1, 1, 2, 3])):
        if rng.random() < 0.6:
            env[rng.choice(limit_vars)] = rng.choice(ENV_NUMBERS)
        else:
            var = rng.choice(path_vars)
            choices = [v for v in ENV_PATHS if not (var == paths.DATA_ENV and v == "/")]  # `data` walks it all
            env[var] = rng.choice(choices)
    cmd = rng.choice(ENV_COMMANDS)
    plan = {"env": env, "command": cmd, "reader": rng.choice(["glb", "bvh", "deepmimic", "image", "gif", "bank"])}
    shown = ", ".join(f"{k}={v[:24]!r}" for k, v in env.items())
    return plan, f"{cmd}{' ' + plan['reader'] if cmd == 'read' else ''} with {shown}"


def _spawn(folder: Path, name: str, fn) -> int:
    """Fork a process that runs ``fn() -> exit code`` as a console script does (Python's
    own SIGINT handler, SIGTERM's default action, an uncaught exception printed as a
    traceback, exit 1), its stdout / stderr in ``folder/name.out`` / ``.err``."""
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        for fd, ext in ((1, "out"), (2, "err")):
            f = os.open(folder / f"{name}.{ext}", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(f, fd)
            os.close(f)
        # the standard streams of a fresh process (pytest's capture objects are inherited otherwise)
        sys.stdout = open(1, "w", encoding="utf-8", errors="strict", closefd=False)
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", closefd=False, buffering=1)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if _RESULT_FD[0] is not None:
            os.close(_RESULT_FD[0])  # the case's result pipe: the harness reads it to its end
        code = fn()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    except BaseException:  # noqa: BLE001 - what the interpreter does with an uncaught exception
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code if isinstance(code, int) else 1)


def _reap(pids: list[int], seconds: float) -> dict[int, int]:
    """pid -> exit code (negative: killed by that signal) of every pid, within ``seconds``
    of wall time; past it every one left is killed and the case is a hang."""
    deadline, out = time.monotonic() + seconds, {}
    while len(out) < len(pids):
        for pid in pids:
            if pid not in out:
                got, status = os.waitpid(pid, os.WNOHANG)
                if got:
                    out[pid] = os.waitstatus_to_exitcode(status)
        if len(out) < len(pids):
            if time.monotonic() > deadline:
                for pid in pids:
                    if pid not in out:
                        os.kill(pid, signal.SIGKILL)
                        os.waitpid(pid, 0)
                raise CaseFailure("hang", f"a command ran over {seconds:.0f} s of wall time")
            time.sleep(0.002)
    return out


def _lines(path: Path) -> list[str]:
    try:
        return [ln for ln in path.read_text(errors="backslashreplace").splitlines() if ln.strip()]
    except OSError:
        return []


def _interrupted_before_main(err_file: Path) -> bool:
    """Whether a stderr holds a KeyboardInterrupt traceback none of whose frames lies in the
    product past the first line of ``cli.main`` (only harness frames, or main's ``def``)."""
    err = _lines(err_file)
    if not err or not err[-1].startswith("KeyboardInterrupt") or not any(ln.startswith("Traceback") for ln in err):
        return False
    import inspect
    import re

    from motions_runtime import cli

    src, first = inspect.getsourcelines(cli.main)
    try_line = first + next(i for i, ln in enumerate(src) if ln.strip() == "try:")
    frames = [ln.strip() for ln in err if ln.strip().startswith("File ")]
    product = [f for f in frames if "motions_runtime" in f or "/runtime/" in f]
    if not product:
        return True
    m = re.search(r"line (\d+), in main$", product[0])
    return len(product) == 1 and m is not None and int(m.group(1)) < try_line


def _check_stderr(folder: Path, name: str) -> list[str]:
    """The non-empty stderr lines of process ``name``; a traceback there is a CaseFailure."""
    err = _lines(folder / f"{name}.err")
    if any(ln.startswith("Traceback") for ln in err):
        raise CaseFailure("traceback", f"{name}: {err[-1][:200]}", where=next(
            (ln.strip() for ln in reversed(err) if ln.strip().startswith("File ")), ""))
    return err


def _writer_motion(i: int):
    """The clip writer ``i`` writes: the seed clip moved i x 0.25 along x (each writer's
    output differs)."""
    import numpy as np

    m = _PRE["motion"]
    return m.replace(name=f"w{i}", root_pos=m.root_pos + np.array([0.25 * i, 0.0, 0.0]))


def _stylize_argv(folder: Path, name: str, bvh: bool) -> list[str]:
    return (["stylize", str(folder / "char.glb"), "--style", "walk", "--name", name, "-o", str(folder / "out.glb")]
            + (["--bvh", str(folder / "out.bvh")] if bvh else []))


def _cli_stylize(argv: list[str], motion) -> int:
    """``motions-runtime stylize`` in this process, its sampling replaced by ``motion``."""
    import motions_runtime.stylize as S
    from motions_runtime import cli

    S.stylize = lambda *a, **k: [motion]
    return cli.main(argv)


def _write_op(op: str, folder: Path, i: int) -> int:
    """Writer ``i`` of a concurrent case: its output(s) of ``op``, exit code."""
    from motions_runtime.fileio import atomic_write_bytes
    from motions_runtime.formats.bvh import write_bvh
    from motions_runtime.formats.gltf import add_animations

    if op.startswith("stylize"):
        return _cli_stylize(_stylize_argv(folder, f"w{i}", op.endswith("bvh")), _writer_motion(i))
    if op == "glb":
        add_animations(folder / "char.glb", folder / "out.glb", [_writer_motion(i)], [f"w{i}"])
    elif op == "bvh":
        write_bvh(folder / "out.bvh", _writer_motion(i))
    else:
        atomic_write_bytes(folder / "out.bin", _payload(i))
    return 0


def _payload(i: int) -> bytes:
    return bytes([65 + i]) * (1 << 18) + b"end of writer %d" % i


def _op_outputs(op: str) -> list[str]:
    return {"stylize": ["out.glb"], "stylize+bvh": ["out.glb", "out.bvh"], "glb": ["out.glb"], "bvh": ["out.bvh"],
            "bytes": ["out.bin"]}[op]


def _read_back(path: Path) -> None:
    """Read an output with the product's own reader (raises on a bad file)."""
    from motions_runtime.formats.bvh import read_bvh
    from motions_runtime.formats.gltf import read_gltf

    if path.suffix == ".glb":
        read_gltf(path)
    elif path.suffix == ".bvh":
        read_bvh(path)
    elif path.read_bytes() not in [_payload(i) for i in range(4)] + [_old_output("out.bin")]:
        raise ValueError(f"{path.name}: not a writer's payload")


def _digest(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except FileNotFoundError:
        return None


def _old_output(name: str) -> bytes:
    """The file an output replaces in the cases that start with one (a valid old version)."""
    return {"out.glb": (DATA / "characters" / "zeroad" / "hawk.glb").read_bytes(),
            "out.bvh": (DATA / "human" / "cmu" / "01_01.bvh").read_bytes(), "out.bin": b"old"}[name]


def _jitter(rng: random.Random, ms: float) -> None:
    """Random sleeps (up to ``ms``) before the atomic writer creates and renames its
    temporary file, so that concurrent writers interleave at those instants."""
    if not ms:
        return
    from motions_runtime import fileio

    real_open, real_replace = os.open, os.replace

    def open_(path, flags, mode=0o777, **kw):
        if str(path).endswith(".tmp"):
            time.sleep(rng.uniform(0, ms / 1000))
        return real_open(path, flags, mode, **kw)

    def replace(src, dst, **kw):
        time.sleep(rng.uniform(0, ms / 1000))
        return real_replace(src, dst, **kw)

    fileio.os.open, fileio.os.replace = open_, replace  # fileio.os is os: this process only


def _reader(op: str, folder: Path, allowed: set[str], may_miss: bool) -> int:
    """Read the output over and over while the writers run: every read is a whole file
    that the product's reader accepts and that one writer (or the old version) wrote."""
    path = folder / _op_outputs(op)[0]
    for k in range(40):
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            if not may_miss:
                print(f"read {k}: {path.name} missing while an old version was there", file=sys.stderr)
                return 3
            continue
        if hashlib.sha256(data).hexdigest() not in allowed:
            print(f"read {k}: {path.name} of {len(data)} bytes is no writer's whole file", file=sys.stderr)
            return 3
        try:
            _read_back(path)
        except FileNotFoundError:
            pass
        except Exception as e:  # noqa: BLE001 - any refusal of a whole file is the failure
            print(f"read {k}: {type(e).__name__}: {str(e)[:160]}".replace("\n", " "), file=sys.stderr)
            return 3
    return 0


def _run_concurrent(folder: Path, plan: dict, time_cap: float) -> tuple[str, str]:
    op, n = plan["op"], plan["writers"]
    outputs = _op_outputs(op)
    expected = {name: _PRE["digests"][op][name][:n] for name in outputs}
    if plan["existing"]:
        for name in outputs:
            (folder / name).write_bytes(_old_output(name))
    allowed = set(expected[outputs[0]]) | ({hashlib.sha256(_old_output(outputs[0])).hexdigest()}
                                           if plan["existing"] else set())
    go_r, go_w = os.pipe()

    def start(fn):
        def run():
            os.close(go_w)
            os.read(go_r, 1)  # every process starts at once
            return fn()
        return run

    pids = []
    for i in range(n):
        def writer(i=i):
            _jitter(random.Random(f"{folder.name}-{i}"), plan["jitter_ms"])
            return _write_op(op, folder, i)
        pids.append(_spawn(folder, f"w{i}", start(writer)))
    if plan["reader"]:
        pids.append(_spawn(folder, "r", start(lambda: _reader(op, folder, allowed, not plan["existing"]))))
    os.close(go_r)
    os.write(go_w, b"x" * len(pids))
    os.close(go_w)
    codes = _reap(pids, 2 * time_cap)
    ok = []
    for i, pid in enumerate(pids):
        name = f"w{i}" if i < n else "r"
        err = _check_stderr(folder, name)
        if codes[pid] == 0 and (name == "r" or not err):
            ok.append(i)
        elif name != "r" and codes[pid] == 2 and len(err) == 1:
            continue  # a one-line MotionsError: allowed, the others still decide the output
        else:
            raise CaseFailure("contract", f"{name} exit {codes[pid]}: {' | '.join(err)[:200]}")
    for name in outputs:
        d = _digest(folder / name)
        from_writers = [i for i in ok if i < n and expected[name][i] == d]
        if len(from_writers) != 1:
            raise CaseFailure("contract", f"{name} ({'missing' if d is None else d[:12]}) is not the whole output "
                                          f"of exactly one writer")
        try:
            _read_back(folder / name)
        except Exception as e:  # noqa: BLE001
            raise CaseFailure("contract", f"{name} does not read back: {type(e).__name__}: {str(e)[:150]}") from None
    return "ok", f"{op}: all exit 0" if len(ok) == len(pids) else f"{op}: some exit 2"


def _signal_hook(plan: dict):
    """Make this process signal itself at the instant ``plan['hook']`` names (its
    ``plan['call']``-th occurrence), the way tests/test_hostile_inputs.py does."""
    from motions_runtime import fileio

    sig = signal.Signals[plan["sig"]]
    hook, nth = plan["hook"], plan["call"]
    count = [0]

    def due() -> bool:
        count[0] += 1
        return count[0] == nth

    real_open, real_replace, real_unlink = os.open, os.replace, os.unlink
    if hook.startswith("tmp-open"):
        def open_(path, flags, mode=0o777, **kw):
            if not str(path).endswith(".tmp") or not due():
                return real_open(path, flags, mode, **kw)
            if hook == "tmp-open-before":
                os.kill(os.getpid(), sig)
            fd = real_open(path, flags, mode, **kw)
            if hook == "tmp-open-after":
                os.kill(os.getpid(), sig)
            return fd
        fileio.os.open = open_
    elif hook.startswith("replace"):
        def replace(src, dst, **kw):
            if not due():
                return real_replace(src, dst, **kw)
            if hook == "replace-before":
                os.kill(os.getpid(), sig)
            real_replace(src, dst, **kw)
            if hook == "replace-after":
                os.kill(os.getpid(), sig)
        fileio.os.replace = replace
    elif hook == "tmp-unlink":  # as the cleanup runs (CPython acts on it once the call returns)
        def unlink(path, **kw):
            if not str(path).endswith(".tmp") or not due():
                return real_unlink(path, **kw)
            try:
                real_unlink(path, **kw)
            finally:
                os.kill(os.getpid(), sig)
        fileio.os.unlink = unlink
    else:  # save-midway: half a file written, then the signal (test_sigterm_while_writing_...)
        import pygltflib

        real = pygltflib.GLTF2.save_binary

        def save_binary(self, path):
            if due():
                Path(path).write_bytes(b"glTF partial")
                os.kill(os.getpid(), sig)
            return real(self, path)
        pygltflib.GLTF2.save_binary = save_binary


def _run_signal(folder: Path, plan: dict, time_cap: float) -> tuple[str, str]:
    outputs = ["out.glb"] + (["out.bvh"] if plan["bvh"] else [])
    old = {}
    if plan["existing"]:
        for name in outputs:
            old[name] = _old_output(name)
            (folder / name).write_bytes(old[name])
    sig = signal.Signals[plan["sig"]]
    key = "stylize+bvh" if plan["bvh"] else "stylize"

    motion, argv = _writer_motion(0), _stylize_argv(folder, "s", plan["bvh"])  # before the fork: not the command's

    ready_r, ready_w = os.pipe()

    def command():
        os.close(ready_r)
        # the console script's imports come before main: a signal during them is Python's start-up
        # (docs/reliability.md, "Left undone"), not the command's, so they are done before "ready"
        import motions_runtime.cli  # noqa: F401
        import motions_runtime.stylize  # noqa: F401

        if "hook" in plan:
            _signal_hook(plan)
        os.write(ready_w, b"1")  # the command starts: what came before is this harness's, not the product's
        return _cli_stylize(argv, motion)

    pid = _spawn(folder, "cmd", command)
    os.close(ready_w)
    os.read(ready_r, 1)
    os.close(ready_r)
    if "delay" in plan:
        time.sleep(plan["delay"] * _PRE["signal_seconds"])
        os.kill(pid, sig)  # a zombie if it finished: nothing happens
    code = _reap([pid], 2 * time_cap)[pid]
    if _interrupted_before_main(folder / "cmd.err"):
        # the signal came in the few bytecodes between "ready" and main's try: the harness's
        # own frames, or main's first line (Python's start-up window of a console script, a
        # known limit: docs/reliability.md); nothing of the product ran
        if any((folder / n).exists() and (folder / n).read_bytes() != old.get(n) for n in outputs):
            raise CaseFailure("partial", "interrupted before main, yet an output changed")
        return "ok", "interrupted before the command's main (start-up)"
    err = _check_stderr(folder, "cmd")
    new = [n for n in outputs if (folder / n).exists() and (folder / n).read_bytes() != old.get(n)]
    for n in new:
        if _digest(folder / n) != _PRE["digests"][f"signal {key}"][n][0]:
            raise CaseFailure("partial", f"{n} is not the whole output (exit {code})")
    if code == 0:
        if len(new) != len(outputs):
            raise CaseFailure("contract", f"exit 0 but only {new} of {outputs} written")
        return "ok", "finished: exit 0"
    want = {signal.SIGINT: 130, signal.SIGTERM: 143}[sig]
    if code == want:
        if len(err) != 1:
            raise CaseFailure("contract", f"exit {code} with {len(err)} stderr lines: {' | '.join(err)[:200]}")
        if new and "no output written" in err[0]:
            raise CaseFailure("contract", f"exit {code} says {err[0]!r} but left {new}")
        if "before that" in err[0] and len(new) != len(outputs):
            raise CaseFailure("contract", f"exit {code} says {err[0]!r} but only {new} are new")
        return "ok", f"exit {code}, {'outputs complete' if new else 'no new output'}"
    if code == -sig:  # the signal's default action: before the CLI's handler is set or after it is restored
        if err or new not in ([], outputs):
            raise CaseFailure("contract", f"killed by {sig.name} leaving {new}, stderr {err[:2]}")
        return "ok", f"killed by {sig.name} (default action), {'outputs complete' if new else 'no new output'}"
    raise CaseFailure("contract", f"{sig.name}: exit {code}, stderr {' | '.join(err)[:200]}")


def _env_places(folder: Path) -> None:
    """The places the env kind's path values name (beside the case's inputs)."""
    (folder / "afile.txt").write_text("not a folder\n")
    if not (folder / "fifo").exists():
        os.mkfifo(folder / "fifo")
    (folder / "noperm").mkdir()
    (folder / "noperm" / "manifest.json").write_text("{}")
    os.chmod(folder / "noperm", 0)
    os.symlink("loop", folder / "loop")
    (folder / os.fsdecode(b"\xff\xfe")).mkdir()
    (folder / "new\nline").mkdir()
    bad = folder / "bad-bundles"
    for name, text in (("garbage", "{not json"), ("empty", "{}"), ("list", "[1, 2]")):
        (bad / name).mkdir(parents=True)
        (bad / name / "manifest.json").write_text(text)
    (bad / "dir-manifest" / "manifest.json").mkdir(parents=True)
    (bad / "manifest.json.d").mkdir()
    good = folder / "good-data"
    good.mkdir()
    (good / "clip.bvh").write_bytes((folder / "clip.bvh").read_bytes())
    (good / "bad.bvh").write_text("HIERARCHY\n")


def _env_command(folder: Path, plan: dict, env_vars: list[str]) -> tuple[int, list[str]]:
    """Run the env case's command in this process: (exit code, stderr lines); an API
    call's MotionsError is exit 2 with its message as the one line."""
    from motions_runtime import cli, paths
    from motions_runtime.errors import MotionsError

    cmd = plan["command"]
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="strict")  # as sys.stdout is in a UTF-8 locale
    err = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="backslashreplace", write_through=True)
    if cmd == "data" and paths.DATA_ENV not in plan["env"]:
        os.environ[paths.DATA_ENV] = str(folder / "good-data")
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            if cmd == "info":
                rc = cli.main(["info", str(BUNDLE)])
            elif cmd == "data":
                rc = cli.main(["data"])
            elif cmd == "stylize":
                rc = _cli_stylize(_stylize_argv(folder, "e", True), _writer_motion(0))
            elif cmd == "bundle":
                from motions_runtime.bundle import find_encoders, load_bundle_manifest
                from motions_runtime.stylize import find_bundle

                found = find_bundle(_PRE["wuson_skeleton"], "Testwuson.glb")
                find_encoders(load_bundle_manifest(found).encoders["sha256"])
                rc = 0
            else:
                _env_read(folder, plan["reader"])
                rc = 0
            out.flush()
    except MotionsError as e:
        return 2, [str(e)]
    err.seek(0)
    return rc, [ln for ln in err.buffer.getvalue().decode("utf-8", "replace").splitlines() if ln.strip()]


def _env_read(folder: Path, reader: str) -> None:
    from motions_runtime.formats.bvh import read_bvh, write_bvh
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.formats.gltf import add_animations, read_gltf
    from motions_runtime.prompts import load_image, load_video_frames
    from motions_runtime.style_bank import load_bank

    if reader == "glb":
        m = next(iter(read_gltf(folder / "char.glb").animations.values()))
        add_animations(folder / "char.glb", folder / "out.glb", [m.replace(name="env_added")])
    elif reader == "bvh":
        write_bvh(folder / "out.bvh", read_bvh(folder / "clip.bvh"))
    elif reader == "deepmimic":
        read_deepmimic(folder / "clip.txt", folder / "humanoid.urdf")
    elif reader == "image":
        load_image(folder / "style.png")
    elif reader == "gif":
        load_video_frames(folder / "style.gif")
    else:
        load_bank(BUNDLE / "style_bank.npz")


def _run_env(folder: Path, plan: dict) -> tuple[str, str]:
    from motions_runtime import limits

    _env_places(folder)
    for var, value in plan["env"].items():
        os.environb[var.encode()] = os.fsencode(value.replace("{f}", str(folder)))
    for name in limits._FROM_ENV:  # the limits are read from the environment on first use: forget the harness's
        limits.__dict__.pop(name, None)
    rc, err = _env_command(folder, plan, list(plan["env"]))
    left = [p.name for p in folder.iterdir() if p.name.startswith("out.")]
    if rc != 0 and left:
        raise CaseFailure("partial", f"exit {rc} left {left}")
    if rc == 0:
        return "ok", f"{plan['command']}: works"
    if rc != 2 or len(err) != 1:
        raise CaseFailure("multiline" if rc == 2 else "contract", f"exit {rc}: {' | '.join(err)[:200]}")
    if plan["command"] in ("info", "data", "stylize") and not any(var in err[0] for var in plan["env"]):
        raise CaseFailure("contract", f"the error names none of {sorted(plan['env'])}: {err[0][:200]}")
    if err[0].startswith("$") and not any(err[0].startswith(f"${var}=") for var in plan["env"]):
        raise CaseFailure("contract", f"a setting error about a variable not set: {err[0][:200]}")
    named = any(var in err[0] for var in plan["env"])
    return "ok", f"{plan['command']}: one-line error{' naming the variable' if named else ''}"


def run_command_kind(kind: str, folder: Path, plan: dict, time_cap: float = 20.0) -> tuple[str, str]:
    """Run a command kind's case in ``folder`` (its processes forked from this one)."""
    if kind == "concurrent":
        return _run_concurrent(folder, plan, time_cap)
    if kind == "signal":
        return _run_signal(folder, plan, time_cap)
    return _run_env(folder, plan)


def prepare_command_kinds(base: Path) -> None:
    """Before forking the cases (``_PRE``): the seed clip and the Wuson skeleton, the sha256
    of every output each concurrent writer and the signal command write (each made alone in
    a fresh folder by the same forked processes the cases use), and the signal command's
    wall time (the median of those runs)."""
    if _PRE:
        return
    from motions_runtime.formats.gltf import read_gltf

    hawk = DATA / "characters" / "zeroad" / "hawk.glb"
    _PRE["motion"] = next(iter(read_gltf(hawk).animations.values()))
    import logging

    quiet = logging.getLogger("motions_runtime")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # the Wuson's known note about its base node
    try:
        _PRE["wuson_skeleton"] = read_gltf(DATA / "characters" / "wuson" / "Testwuson.glb").skeleton
    finally:
        quiet.setLevel(level)
    digests: dict = {}
    times = []
    jobs = [(op, i) for op in CONCURRENT_OPS for i in range(4)] + [(op, "s") for op in ("stylize", "stylize+bvh")] * 2
    for op, i in jobs:
        folder = base / "prepare"
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        shutil.copy(hawk, folder / "char.glb")
        if i == "s":
            fn = lambda: _cli_stylize(_stylize_argv(folder, "s", op.endswith("bvh")), _writer_motion(0))  # noqa: E731
        else:
            fn = lambda: _write_op(op, folder, i)  # noqa: E731
        t0 = time.monotonic()
        code = _reap([_spawn(folder, "w", fn)], 120)
        times.append(time.monotonic() - t0) if i == "s" else None
        if list(code.values()) != [0]:
            raise RuntimeError(f"preparing {op} ({i}): exit {code}: {_lines(folder / 'w.err')[-3:]}")
        key = f"signal {op}" if i == "s" else op
        for name in _op_outputs(op):
            got = digests.setdefault(key, {}).setdefault(name, [])
            d = _digest(folder / name)
            if i != "s" or not got:
                got.append(d)
            elif got[0] != d:
                raise RuntimeError(f"the signal command's {name} differs between two runs")
    shutil.rmtree(base / "prepare", ignore_errors=True)
    _PRE["signal_seconds"] = sorted(times)[len(times) // 2]
    _PRE["digests"] = digests


# =============================================================================== targets
def run_target(kind: str, folder: Path, plan: dict | None = None) -> str | tuple[str, str]:
    """Run one case's target in ``folder``; returns "ok" (or ("ok", what was seen), for
    the command kinds) or raises (``CaseFailure`` for a broken promise of a command kind)."""
    if kind in COMMAND_KINDS:
        return run_command_kind(kind, folder, plan or {}, _TIME_CAP[0])
    from motions_runtime.formats.bvh import read_bvh, write_bvh
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.formats.egg import read_egg
    from motions_runtime.formats.gltf import add_animations, read_gltf

    if kind in ("glb", "gltf"):
        src = folder / ("char.glb" if kind == "glb" else "char.gltf")
        ch = read_gltf(src)
        if ch.animations:
            m = next(iter(ch.animations.values()))
            add_animations(src, folder / "out.glb", [m.replace(name="fuzz_added")])
        return "ok"
    if kind == "bvh":
        m = read_bvh(folder / "clip.bvh")
        write_bvh(folder / "out.bvh", m)
        return "ok"
    if kind == "deepmimic":
        read_deepmimic(folder / "clip.txt", folder / "humanoid.urdf")
        return "ok"
    if kind == "egg":
        from motions_runtime.formats.egg import read_egg_animation

        if _EGG_SKELETON and (folder / "panda-model.egg.pz").read_bytes() == _EGG_SKELETON[0]:
            # the model is the seed's: reuse its skeleton, parsed once before forking
            read_egg_animation(folder / "panda-walk4.egg.pz", _EGG_SKELETON[1])
        else:
            read_egg(folder / "panda-model.egg.pz", folder / "panda-walk4.egg.pz")
        return "ok"
    if kind == "manifest":
        from motions_runtime import cli
        from motions_runtime.bundle import load_bundle_manifest
        from motions_runtime.errors import MotionsError
        from motions_runtime.stylize import resolve_settings

        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(["info", str(folder)])
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        if rc not in (0, 2) or (rc == 2 and len(lines) != 1):
            raise AssertionError(f"info exit {rc} with stderr {err.getvalue()[:300]!r}")
        if rc == 2:
            raise MotionsError(lines[0])
        try:
            m = load_bundle_manifest(folder)
            m.build_skeleton(), m.build_layout(), m.build_norm(), m.build_style_norm(), m.build_schedule()
            resolve_settings(m, frames=None, variations=1, seed=0, alpha=None, steps=None, sampler=None, eta=None,
                             in_place=False)
        except MotionsError:
            raise
        return "ok"
    if kind == "image":
        from motions_runtime.prompts import load_image

        load_image(folder / "style.png")
        return "ok"
    if kind == "gif":
        from motions_runtime.prompts import load_video_frames

        load_video_frames(folder / "style.gif")
        return "ok"
    if kind == "bank":
        from motions_runtime.style_bank import load_bank

        load_bank(folder / "style_bank.npz")
        return "ok"
    raise ValueError(kind)


_EGG_SKELETON: list = []  # (seed model bytes, its Skeleton), set by run_cases before forking


def _innermost(tb) -> str:
    frames = traceback.extract_tb(tb)
    ours = [f for f in frames if "/runtime/" in f.filename or "motions_runtime" in f.filename] or frames
    f = ours[-1]
    return f"{Path(f.filename).name}:{f.lineno} {f.name}"


def _child(kind: str, folder: Path, wfd: int, time_cap: float, mem_cap: int, plan: dict | None = None) -> None:
    """Runs in the forked process: caps, target, one JSON line to ``wfd``, exit."""
    from motions_runtime.errors import MotionsError

    _RESULT_FD[0] = wfd
    # CPU seconds decide a hang (the machine may be shared and slow); wall time is a backstop
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.signal(signal.SIGXCPU, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.setitimer(signal.ITIMER_REAL, 10 * time_cap)
    _TIME_CAP[0] = time_cap
    cpu = int(resource.getrusage(resource.RUSAGE_SELF).ru_utime + resource.getrusage(resource.RUSAGE_SELF).ru_stime
              + time_cap + 1)
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 5))
    resource.setrlimit(resource.RLIMIT_AS, (mem_cap, mem_cap))
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    import logging

    logging.disable(logging.CRITICAL)
    res: dict
    try:
        got = run_target(kind, folder, plan)
        res = {"outcome": got} if isinstance(got, str) else {"outcome": got[0], "message": got[1][:300]}
    except CaseFailure as e:
        res = {"outcome": e.outcome, "message": str(e)[:300], "where": e.where}
    except MotionsError as e:
        msg = str(e)
        res = {"outcome": "error" if "\n" not in msg and msg.strip() else "multiline", "message": msg[:300],
               "where": _innermost(e.__traceback__) if "\n" in msg else ""}
    except MemoryError as e:
        res = {"outcome": "memory", "message": "MemoryError", "where": _innermost(e.__traceback__)}
    except BaseException as e:  # noqa: BLE001 - classifying every escape is the point
        res = {"outcome": "traceback", "message": f"{type(e).__name__}: {str(e)[:200]}",
               "where": _innermost(e.__traceback__)}
    os.write(wfd, (json.dumps(res) + "\n").encode())
    os._exit(0)


@dataclass
class Result:
    index: int
    kind: str
    what: str
    outcome: str          # ok | error | traceback | multiline | hang | crash | memory | changed | partial | leak
    #                       | contract (a command kind's promise broken: exit code, stderr, which writer won)
    message: str = ""
    where: str = ""
    seconds: float = 0.0
    peak_rss: int = 0     # bytes (ru_maxrss of the forked case)
    cpu_seconds: float = 0.0


def _tree_digest(folder: Path, names) -> dict[str, str]:
    return {n: hashlib.sha256((folder / n).read_bytes()).hexdigest() for n in names if (folder / n).is_file()
            and not (folder / n).is_symlink()}


def _setup(case: Case, base: Path) -> Path:
    folder = base / f"case{case.index:06d}"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for name, data in case.files.items():
        (folder / name).write_bytes(data)
    if case.kind == "manifest":
        for f in BUNDLE.iterdir():
            if f.name != "manifest.json":
                try:
                    os.link(f, folder / f.name)
                except OSError:
                    shutil.copy(f, folder / f.name)
    (base / "outside.bin").write_bytes(b"OUTSIDE-SECRET-" * 64)
    for name, target in case.links.items():
        os.symlink(target, folder / name)
    for name in case.fifos:
        os.mkfifo(folder / name)
    (folder / "sub").mkdir(exist_ok=True)
    return folder


def _rss_now() -> int:
    """This process's resident set size now, bytes (0 where /proc is absent)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def run_cases(cases, base: Path, *, workers: int = 1, time_cap: float = 20.0,
              mem_cap: int = 3 << 30, keep: Path | None = None, progress: bool = False,
              checkpoint=None, total: int | None = None) -> list[Result]:
    """Run every case (a list, or an iterator such as :func:`iter_cases` of ``total``
    cases, made one at a time so that the harness, which every case forks, stays small) in
    forked children, ``workers`` at a time."""
    import motions_runtime.cli  # noqa: F401 - import before forking: children start warm
    import motions_runtime.formats.bvh  # noqa: F401
    import motions_runtime.formats.deepmimic  # noqa: F401
    import motions_runtime.formats.egg  # noqa: F401
    import motions_runtime.formats.gltf  # noqa: F401
    import motions_runtime.prompts  # noqa: F401
    import motions_runtime.stylize  # noqa: F401
    import PIL.Image  # noqa: F401
    import PIL.ImageOps  # noqa: F401
    try:
        import imageio.v3  # noqa: F401
    except ImportError:
        pass

    from motions_runtime.formats.egg import read_egg_skeleton

    model = DATA / "characters" / "panda" / "panda-model.egg.pz"
    if not _EGG_SKELETON:
        _EGG_SKELETON.extend([model.read_bytes(), read_egg_skeleton(model)])
    results: list[Result] = []
    running: dict[int, tuple[Case, Path, int, float, dict]] = {}
    total = len(cases) if total is None else total
    todo = iter(cases)
    nxt = next(todo, None)
    t_start = time.time()
    while nxt is not None or running:
        while nxt is not None and len(running) < workers:
            case, nxt = nxt, next(todo, None)
            if case.kind in COMMAND_KINDS:
                prepare_command_kinds(base)
            folder = _setup(case, base)
            before = _tree_digest(folder, case.files)
            r, w = os.pipe()
            parent_rss = _rss_now()
            pid = os.fork()
            if pid == 0:
                os.close(r)
                try:
                    _child(case.kind, folder, w, time_cap, mem_cap, case.plan)
                finally:
                    os._exit(3)
            os.close(w)
            running[pid] = (case, folder, r, time.time(), before, parent_rss)
        pid, status, ru = os.wait4(-1, 0)
        if pid not in running:
            continue
        case, folder, r, t0, before, parent_rss = running.pop(pid)
        dt = time.time() - t0
        with os.fdopen(r) as fh:
            line = fh.read().strip()
        res = Result(case.index, case.kind, case.what, "crash", seconds=round(dt, 4), peak_rss=ru.ru_maxrss * 1024,
                     cpu_seconds=round(ru.ru_utime + ru.ru_stime, 4))
        if os.WIFSIGNALED(status):
            sig = os.WTERMSIG(status)
            res.outcome = "hang" if sig in (signal.SIGALRM, signal.SIGXCPU, signal.SIGKILL) else "crash"
            res.message = f"signal {signal.Signals(sig).name}"
        elif line:
            d = json.loads(line.splitlines()[-1])
            res.outcome, res.message, res.where = d["outcome"], d.get("message", ""), d.get("where", "")
        if res.outcome in ("ok", "error"):
            if _tree_digest(folder, case.files) != before:
                res.outcome, res.message = "changed", "an input file changed"
            leftovers = [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
            outs = [p.name for p in folder.iterdir() if p.name.startswith("out.")]
            if leftovers or (res.outcome == "error" and outs):
                res.outcome, res.message = "partial", f"left {leftovers + outs}"
            if outs and b"OUTSIDE-SECRET" in b"".join((folder / o).read_bytes() for o in outs):
                res.outcome, res.message = "leak", "bytes from outside the folder in the output"
        # a forked child's RSS starts with the parent's resident pages (a pytest process that
        # has loaded torch holds ~1 GB): the case is judged on what it added
        if res.peak_rss - parent_rss > MEMORY_OK and res.outcome in ("ok", "error"):
            res.outcome, res.message = "memory", (f"peak RSS {res.peak_rss / 2 ** 20:.0f} MiB "
                                                  f"({parent_rss / 2 ** 20:.0f} MiB inherited)")
        if res.outcome not in ("ok", "error") and keep is not None:
            dst = keep / f"{case.kind}-{case.index:06d}"
            shutil.rmtree(dst, ignore_errors=True)
            shutil.copytree(folder, dst, symlinks=True,
                            ignore=lambda d, names: [n for n in names if n.endswith(".onnx") or n in ("fifo.bin", "fifo")])
            if case.plan:
                (dst / "plan.json").write_text(json.dumps({"what": case.what, **case.plan}, indent=1))
        shutil.rmtree(folder, ignore_errors=True)
        results.append(res)
        if checkpoint is not None and len(results) % 250 == 0:
            checkpoint(results)
        if progress and len(results) % 200 == 0:
            el = time.time() - t_start
            bad = sum(x.outcome not in ("ok", "error") for x in results)
            print(f"  {len(results)}/{total} cases, {bad} failures, {el:.0f} s "
                  f"(ETA {el / len(results) * (total - len(results)):.0f} s)", file=sys.stderr)
    return sorted(results, key=lambda x: x.index)


def iter_cases(n: int, seed: int, seeds: dict):
    """The ``n`` cases of ``seed``, made one at a time (kinds in turn)."""
    rng = random.Random(seed)
    for i in range(n):
        yield make_case(i, KINDS[i % len(KINDS)], seeds, rng)


def generate(n: int, seed: int, seeds: dict) -> list[Case]:
    return list(iter_cases(n, seed, seeds))


def summarize(results: list[Result]) -> dict:
    rows = {}
    for kind in KINDS + ("all",):
        rs = [r for r in results if kind in ("all", r.kind)]
        if not rs:
            continue
        c = Counter(r.outcome for r in rs)
        rows[kind] = {
            "cases": len(rs), "accepted": c["ok"], "one_line_error": c["error"],
            "traceback": c["traceback"] + c["multiline"] + c["crash"], "hang": c["hang"], "memory": c["memory"],
            "changed_input": c["changed"], "partial_output": c["partial"], "leak": c["leak"],
            "contract": c["contract"],
            "peak_rss_max_mib": round(max(r.peak_rss for r in rs) / 2 ** 20, 1),
            "cpu_max": round(max(r.cpu_seconds for r in rs), 3),
            "cpu_median": round(sorted(r.cpu_seconds for r in rs)[len(rs) // 2], 4),
        }
    distinct: dict[str, dict] = {}
    for r in results:
        if r.outcome not in ("ok", "error"):
            key = f"{r.kind} {r.outcome} {r.message.split(':')[0]} @ {r.where}"
            d = distinct.setdefault(key, {"count": 0, "first": r.index, "what": r.what, "message": r.message})
            d["count"] += 1
    seen: dict[str, dict[str, int]] = {}  # the command kinds: what the passing cases did (exit codes, winners)
    for r in results:
        if r.kind in COMMAND_KINDS and r.outcome == "ok" and r.message:
            d = seen.setdefault(r.kind, {})
            d[r.message] = d.get(r.message, 0) + 1
    examples: dict[str, list[str]] = {}
    for r in results:
        if r.outcome == "error":
            ex = examples.setdefault(r.kind, [])
            if len(ex) < 8 and r.message not in ex:
                ex.append(r.message[:200])
    return {"rows": rows, "distinct_failures": distinct, "error_examples": examples,
            "seen": {k: dict(sorted(v.items(), key=lambda kv: -kv[1])) for k, v in seen.items()}}


def markdown(summary: dict) -> str:
    cols = ["cases", "accepted", "one_line_error", "traceback", "hang", "memory", "changed_input", "partial_output",
            "leak", "contract", "peak_rss_max_mib", "cpu_median", "cpu_max"]
    head = ["kind", "cases", "accepted", "one-line error", "traceback", "hang", "> 1 GB", "input changed",
            "partial output", "leak", "broken promise", "peak RSS max (MiB)", "median CPU s", "max CPU s"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for kind, row in summary["rows"].items():
        out.append("| " + " | ".join([f"**{kind}**" if kind == "all" else kind] + [str(row[c]) for c in cols]) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--time-cap", type=float, default=20.0, help="CPU seconds per case before it counts as a hang "
                                                                 "(wall clock: 10x)")
    ap.add_argument("--mem-cap-gb", type=float, default=3.0, help="RLIMIT_AS per case (GB)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "fuzz_inputs.json")
    ap.add_argument("--keep", type=Path, default=None, help="copy failing cases here")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so the temporary folder is removed
    with tempfile.TemporaryDirectory(prefix="motions-fuzz-", dir=os.environ.get("FUZZ_TMP")) as tmp:
        base = Path(tmp)
        seeds = build_seeds(base)
        cases = iter_cases(args.cases, args.seed, seeds)  # the same cases as generate(), one at a time
        t0 = time.time()
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
        def write(results: list[Result], done: bool = False) -> dict:
            summary = summarize(results)
            summary.update({"command": " ".join(["benchmarks/fuzz_inputs.py"]
                                                + (argv if argv is not None else sys.argv[1:])),
                            "cases": args.cases, "completed": len(results), "finished": done, "seed": args.seed,
                            "workers": args.workers, "wall_seconds": round(time.time() - t0, 1),
                            "time_cap_cpu_s": args.time_cap, "mem_cap_gb": args.mem_cap_gb})
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps({**summary, "failures": [asdict(r) for r in results
                                                                    if r.outcome not in ("ok", "error")]}, indent=1))
            return summary

        results = run_cases(cases, base / "work", workers=args.workers, time_cap=args.time_cap, total=args.cases,
                            mem_cap=int(args.mem_cap_gb * 2 ** 30), keep=args.keep, progress=True,
                            checkpoint=write)
        wall = time.time() - t0
        summary = write(results, done=True)
    print(markdown(summary))
    print(f"\n{args.cases} cases in {wall:.0f} s; distinct failures: {len(summary['distinct_failures'])}")
    for k, d in summary["distinct_failures"].items():
        print(f"  {d['count']:>4} x {k}  (case {d['first']}: {d['what']}; {d['message'][:120]})")
    return 0 if not summary["distinct_failures"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
