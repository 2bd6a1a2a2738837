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

Usage (from the repository root)::

    nice -n 15 .venv/bin/python benchmarks/fuzz_inputs.py --cases 10000 --workers 1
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
KINDS = ("glb", "gltf", "bvh", "deepmimic", "egg", "manifest", "image", "gif", "bank")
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


def make_case(index: int, kind: str, seeds: dict, rng: random.Random) -> Case:
    files = dict(seeds[kind])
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


# =============================================================================== targets
def run_target(kind: str, folder: Path) -> str:
    """Run one case's target in ``folder``; returns "ok" or raises."""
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


def _child(kind: str, folder: Path, wfd: int, time_cap: float, mem_cap: int) -> None:
    """Runs in the forked process: caps, target, one JSON line to ``wfd``, exit."""
    from motions_runtime.errors import MotionsError

    # CPU seconds decide a hang (the machine may be shared and slow); wall time is a backstop
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.signal(signal.SIGXCPU, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.setitimer(signal.ITIMER_REAL, 10 * time_cap)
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
        res = {"outcome": run_target(kind, folder)}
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
    outcome: str          # ok | error | traceback | multiline | hang | crash | memory | changed | partial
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


def run_cases(cases: list[Case], base: Path, *, workers: int = 1, time_cap: float = 20.0,
              mem_cap: int = 3 << 30, keep: Path | None = None, progress: bool = False,
              checkpoint=None) -> list[Result]:
    """Run every case in forked children, ``workers`` at a time."""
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
    todo = list(cases)
    t_start = time.time()
    while todo or running:
        while todo and len(running) < workers:
            case = todo.pop(0)
            folder = _setup(case, base)
            before = _tree_digest(folder, case.files)
            r, w = os.pipe()
            parent_rss = _rss_now()
            pid = os.fork()
            if pid == 0:
                os.close(r)
                try:
                    _child(case.kind, folder, w, time_cap, mem_cap)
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
                            ignore=lambda d, names: [n for n in names if n.endswith(".onnx") or n == "fifo.bin"])
        shutil.rmtree(folder, ignore_errors=True)
        results.append(res)
        if checkpoint is not None and len(results) % 250 == 0:
            checkpoint(results)
        if progress and len(results) % 200 == 0:
            el = time.time() - t_start
            bad = sum(x.outcome not in ("ok", "error") for x in results)
            print(f"  {len(results)}/{len(cases)} cases, {bad} failures, {el:.0f} s "
                  f"(ETA {el / len(results) * (len(cases) - len(results)):.0f} s)", file=sys.stderr)
    return sorted(results, key=lambda x: x.index)


def generate(n: int, seed: int, seeds: dict) -> list[Case]:
    rng = random.Random(seed)
    return [make_case(i, KINDS[i % len(KINDS)], seeds, rng) for i in range(n)]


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
    examples: dict[str, list[str]] = {}
    for r in results:
        if r.outcome == "error":
            ex = examples.setdefault(r.kind, [])
            if len(ex) < 8 and r.message not in ex:
                ex.append(r.message[:200])
    return {"rows": rows, "distinct_failures": distinct, "error_examples": examples}


def markdown(summary: dict) -> str:
    cols = ["cases", "accepted", "one_line_error", "traceback", "hang", "memory", "changed_input", "partial_output",
            "leak", "peak_rss_max_mib", "cpu_median", "cpu_max"]
    head = ["kind", "cases", "accepted", "one-line error", "traceback", "hang", "> 1 GB", "input changed",
            "partial output", "leak", "peak RSS max (MiB)", "median CPU s", "max CPU s"]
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
        cases = generate(args.cases, args.seed, seeds)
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

        results = run_cases(cases, base / "work", workers=args.workers, time_cap=args.time_cap,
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
