"""Panda3D egg files: a character's joint hierarchy and its animation tables (numpy only).

``.egg`` is Panda3D's text format; ``.egg.pz`` is the same text compressed as a raw zlib
stream. Both are accepted everywhere.

Skeleton (``read_egg_skeleton``)
    The ``<Joint>`` tree of the first character (a ``<Group>`` with ``<Dart>``; the whole
    file when there is none). Each joint's ``<Transform>`` is its rest transform relative
    to the parent joint: ``<Matrix4>`` (row-major, *row vectors*: ``v' = v @ M``,
    translation in the last row) and/or ``<Translate>``, ``<RotX/Y/Z>``, ``<Rotate>``,
    ``<Scale>``, composed in the order written (each one applied after the previous).
    The column-vector matrix ``M.T = T R S`` gives offset, rest rotation and rest scale
    (column norms; a mirror puts the negative scale on the third axis, as Panda3D's
    tables do; shear is dropped with a warning). Several roots are allowed (the panda
    has six: ``Dummy_hips``, ``Dummy_shoulders`` and four foot IK dummies). Joint 0 is
    the main root, the only one a ``Motion`` translates: by default a root named like
    hips/pelvis/root, else the one with the most descendants (``root=`` overrides); its
    subtree comes first, then the other roots, file order kept within each subtree.
    ``<CoordinateSystem> { Z-up }`` becomes ``Skeleton.base = Z_UP_TO_Y_UP``:
    (x, y, z) -> (x, z, -y), the usual right-handed Z-up to Y-up rotation (Blender's glTF
    exporter uses the same; the panda then faces +Z with its left side at +X); Y-up files
    get the identity. Left-handed systems are refused. Egg files carry no unit:
    ``Skeleton.unit`` is a rough guess (``guess_unit(height, target=1.0)``) unless given.

Animation (``read_egg_animation``)
    A ``<Bundle>`` of nested ``<Table>`` entries named after the joints, each holding an
    ``<Xfm$Anim_S$>`` (one ``<S$Anim>`` per component letter) or an ``<Xfm$Anim>`` (a
    ``contents`` string and one ``<V>`` block). Letters: ``i j k`` scale, ``a b c`` shear,
    ``h p r`` heading/pitch/roll in degrees, ``x y z`` translation; a one-value table
    holds for every frame, a missing one is the identity. The ``order`` string (default
    ``srpht``) gives the composition, as Panda3D's ``EggXfmSAnim::compose_with_order``:
    each letter's matrix is appended in turn, row-vector style, so the first letter is
    applied first. Heading rotates about up (Z), pitch about right (X), roll about forward
    (Y), counter-clockwise, all in the file's coordinate system. For the legacy order
    ``sphrt`` (the panda's), Panda3D negates roll (``egg-support-old-anims``, on by
    default); so do we. ``fps`` comes from the table's ``<Scalar> fps`` (default 24).

    Rotations and joint 0's translation are always animated; the translation of another
    joint is animated (``Motion.translated``) when its table leaves the rest offset by
    more than 1e-4 of the skeleton's size, and otherwise ignored. Per-frame scale is
    dropped (a warning is logged when it differs from the rest scale by a relative 1e-4).
"""

from __future__ import annotations

import bisect
import logging
import math
import os
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motions_runtime import limits
from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError, SkeletonError
from motions_runtime.formats.bvh import guess_unit, snap_fps
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["EggNode", "Z_UP_TO_Y_UP", "parse_egg", "read_egg", "read_egg_animation", "read_egg_skeleton"]

#: Right-handed Z-up to Y-up: (x, y, z) -> (x, z, -y) (a -90 degree rotation about X).
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])

_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|//[^\n]*|/\*.*?\*/|<[^<>\s{}]*>|[{}]|[^\s{}"]+', re.S)


# --------------------------------------------------------------------------- parsing
@dataclass
class EggNode:
    """One egg entry ``<Keyword> name { ... }``: child entries and loose value tokens."""

    kind: str  # the keyword without brackets, lower case ("joint", "table", "s$anim", ...)
    name: str
    line: int
    children: list["EggNode"] = field(default_factory=list)
    values: list[str] = field(default_factory=list)

    def find(self, kind: str) -> list["EggNode"]:
        return [c for c in self.children if c.kind == kind]

    def first(self, kind: str) -> "EggNode | None":
        for c in self.children:
            if c.kind == kind:
                return c
        return None


_MAX_DEPTH = 256  # egg nesting (joint chains nest one level per joint); readers recurse on it


def _read_text(path: Path) -> str:
    """The egg text of ``path`` (a ``.pz`` file is inflated to at most ``MAX_TEXT_BYTES``:
    a zlib bomb is an error, not an allocation)."""
    raw = limits.read_bytes(path, limits.MAX_TEXT_BYTES, "egg file")
    if path.suffix.lower() == ".pz" or raw[:1] == b"\x78":
        try:
            d = zlib.decompressobj()
            out = d.decompress(raw, limits.MAX_TEXT_BYTES + 1)
            if len(out) > limits.MAX_TEXT_BYTES:
                raise FormatError(path, f"inflates to more than the limit of {limits.MAX_TEXT_BYTES} bytes "
                                        f"(docs/reliability.md)")
            if not d.eof:
                raise zlib.error("incomplete or truncated stream")
            raw = out
        except zlib.error as e:
            if path.suffix.lower() == ".pz":
                raise FormatError(path, f"not a zlib stream (.pz): {e}") from None
    return raw.decode("utf-8", errors="replace")


def parse_egg(path: str | os.PathLike) -> EggNode:
    """Parse an egg (or ``.egg.pz``) file into a tree of ``EggNode`` (the root's kind is
    ``"file"``). Comments are dropped; vertex data is kept as value tokens.

    Raises ``FormatError`` for unbalanced braces or a truncated file, with the line."""
    path = Path(path)
    text = _read_text(path)
    newlines = [m.start() for m in re.finditer("\n", text)]

    def line_of(pos: int) -> int:
        return bisect.bisect_right(newlines, pos) + 1

    root = EggNode("file", path.name, 1)
    stack = [root]
    pending_kind: str | None = None
    pending_name: list[str] = []
    pending_line = 0
    for m in _TOKEN.finditer(text):
        t = m.group(0)
        if t.startswith("//") or t.startswith("/*"):
            continue
        if t.startswith("<") and t.endswith(">") and len(t) > 2:
            if pending_kind is not None:
                raise FormatError(path, f"<{pending_kind}> is not followed by '{{' (line {pending_line})")
            pending_kind, pending_name, pending_line = t[1:-1].lower(), [], line_of(m.start())
        elif t == "{":
            if pending_kind is None:
                raise FormatError(path, f"'{{' without an entry keyword (line {line_of(m.start())})")
            node = EggNode(pending_kind, " ".join(pending_name), pending_line)
            stack[-1].children.append(node)
            stack.append(node)
            if len(stack) > _MAX_DEPTH:
                raise FormatError(path, f"entries nest deeper than {_MAX_DEPTH} levels (line {pending_line})")
            pending_kind = None
        elif t == "}":
            if pending_kind is not None:
                raise FormatError(path, f"<{pending_kind}> is not followed by '{{' (line {pending_line})")
            if len(stack) == 1:
                raise FormatError(path, f"unbalanced '}}' (line {line_of(m.start())})")
            stack.pop()
        else:
            if t.startswith('"'):
                t = t[1:-1]
            if pending_kind is not None:
                pending_name.append(t)
            else:
                stack[-1].values.append(t)
    if pending_kind is not None:
        raise FormatError(path, f"truncated: <{pending_kind}> has no body (line {pending_line})")
    if len(stack) > 1:
        raise FormatError(path, f"truncated: <{stack[-1].kind}> {stack[-1].name} opened at line "
                                f"{stack[-1].line} is not closed (file ends at line {len(newlines) + 1})")
    return root


def _numbers(path: Path, node: EggNode, what: str, count: int | None = None) -> np.ndarray:
    try:
        v = np.array([float(t) for t in node.values], dtype=np.float64)
    except ValueError:
        bad = next(t for t in node.values if not _is_float(t))
        raise FormatError(path, f"{what}: {bad!r} is not a number (line {node.line})") from None
    if count is not None and v.size != count:
        raise FormatError(path, f"{what} needs {count} numbers, found {v.size} (line {node.line})")
    if not np.all(np.isfinite(v)):
        raise FormatError(path, f"{what} contains NaN or infinity (line {node.line})")
    return v


def _is_float(t: str) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


def _coordinate_system(path: Path, root: EggNode) -> str:
    """'z' or 'y' (right-handed); raises for left-handed systems."""
    stack = [root]
    while stack:
        n = stack.pop()
        for c in n.children:
            if c.kind == "coordinatesystem":
                s = " ".join(c.values).strip().lower()
                if s in ("z-up", "z-up-right"):
                    return "z"
                if s in ("y-up", "y-up-right"):
                    return "y"
                raise FormatError(path, f"unsupported coordinate system {s!r} (line {c.line}); "
                                        "only right-handed Y-up and Z-up are supported")
            if c.kind in ("group", "table", "bundle", "instance"):
                stack.append(c)
    return "y"  # the egg default


# --------------------------------------------------------------------------- matrices (row-vector, Panda3D style)
def _axes(cs: str) -> dict[str, np.ndarray]:
    if cs == "z":
        return {"up": np.array([0.0, 0, 1]), "right": np.array([1.0, 0, 0]), "forward": np.array([0.0, 1, 0])}
    return {"up": np.array([0.0, 1, 0]), "right": np.array([1.0, 0, 0]), "forward": np.array([0.0, 0, -1])}


def _rot_row(axis: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """(..., 4, 4) row-vector matrices rotating counter-clockwise by ``deg`` about ``axis``."""
    r = rot.q_to_r(rot.axis_angle_q(axis, np.deg2rad(deg)))
    m = np.zeros(r.shape[:-2] + (4, 4))
    m[..., :3, :3] = np.swapaxes(r, -1, -2)
    m[..., 3, 3] = 1.0
    return m


def _scale_shear_row(scale: np.ndarray, shear: np.ndarray, cs: str) -> np.ndarray:
    """Panda3D's ``LMatrix4::scale_shear_mat`` (current ``temp-hpr-fix`` layout), (..., 4, 4)."""
    sx, sy, sz = np.moveaxis(scale, -1, 0)
    a, b, c = np.moveaxis(shear, -1, 0)
    m = np.zeros(scale.shape[:-1] + (4, 4))
    m[..., 3, 3] = 1.0
    m[..., 0, 0], m[..., 1, 1], m[..., 2, 2] = sx, sy, sz
    if cs == "z":
        m[..., 0, 1] = a * sx
        m[..., 2, 0] = b * sz
        m[..., 2, 1] = c * sz
    else:
        m[..., 0, 2] = b * sx
        m[..., 1, 0] = a * sy
        m[..., 1, 2] = c * sy
    return m


def _transform_row(path: Path, node: EggNode, cs: str) -> np.ndarray:
    """The 4x4 row-vector matrix of a ``<Transform>`` entry."""
    m = np.eye(4)
    for c in node.children:
        what = f"<{c.kind}> of the transform at line {node.line}"
        if c.kind == "matrix4":
            step = _numbers(path, c, what, 16).reshape(4, 4)
        elif c.kind == "translate":
            step = np.eye(4)
            step[3, :3] = _numbers(path, c, what, 3)
        elif c.kind in ("rotx", "roty", "rotz"):
            axis = np.eye(3)["xyz".index(c.kind[-1])]
            step = _rot_row(axis, _numbers(path, c, what, 1)[0])
        elif c.kind == "rotate":
            v = _numbers(path, c, what, 4)
            n = np.linalg.norm(v[1:])
            if n < 1e-12:
                raise FormatError(path, f"{what}: zero rotation axis (line {c.line})")
            step = _rot_row(v[1:] / n, v[0])
        elif c.kind == "scale":
            v = _numbers(path, c, what)
            if v.size not in (1, 3):
                raise FormatError(path, f"{what} needs 1 or 3 numbers, found {v.size} (line {c.line})")
            step = np.diag(np.append(np.broadcast_to(v, (3,)), 1.0))
        else:
            continue
        m = m @ step
    return m


def _row_to_trs(path: Path, m: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offset (3,), rotation (4,) xyzw and scale (3,) of a row-vector matrix."""
    if np.abs(m[:3, 3]).max() > 1e-9 or abs(m[3, 3] - 1.0) > 1e-9:
        raise FormatError(path, f"{what}: not an affine matrix (projective last column)")
    col = m.T
    t = col[:3, 3].copy()
    lin = col[:3, :3]
    s = np.linalg.norm(lin, axis=0)
    if s.min() < 1e-12:
        raise FormatError(path, f"{what}: singular matrix (zero scale)")
    if np.linalg.det(lin) < 0:  # a mirror: Panda3D puts the negative scale on the third axis
        s[2] = -s[2]
    q = rot.r_to_q(lin / s[None, :])
    recon = rot.q_to_r(q) * s[None, :]
    if np.abs(recon - lin).max() > 1e-4 * np.abs(lin).max():
        log.warning("%s: %s has shear; it is dropped (rotation and scale kept)", path, what)
    return t, q, s


# --------------------------------------------------------------------------- skeleton
def _character(root: EggNode) -> EggNode:
    stack = [root]
    while stack:
        n = stack.pop(0)
        if n.kind == "group" and any(c.kind == "dart" and c.values and c.values[0] not in ("0",) for c in n.children):
            return n
        stack.extend(c for c in n.children if c.kind in ("group", "instance"))
    return root


def _collect_joints(node: EggNode, parent: int, out: list[tuple[EggNode, int]]) -> None:
    for c in node.children:
        if c.kind == "joint":
            out.append((c, parent))
            _collect_joints(c, len(out) - 1, out)
        elif c.kind in ("group", "instance"):
            _collect_joints(c, parent, out)


def _order_roots(found: list[tuple[EggNode, int]], root: str | None, path: Path) -> list[tuple[EggNode, int]]:
    """Put the main root's subtree first (depth-first order kept), then the other roots."""
    roots = [k for k, (_, p) in enumerate(found) if p < 0]
    sub = {r: [] for r in roots}
    top = []
    for k, (_, p) in enumerate(found):
        top.append(k if p < 0 else top[p])
        sub[top[k]].append(k)
    if root is not None:
        main = next((r for r in roots if found[r][0].name == root), None)
        if main is None:
            raise FormatError(path, f"no root joint named {root!r}; roots are {[found[r][0].name for r in roots]}")
    else:
        named = [r for r in roots if re.search(r"hip|pelvis|root", found[r][0].name, re.I)]
        main = named[0] if named else max(roots, key=lambda r: len(sub[r]))
    order = sub[main] + [k for r in roots if r != main for k in sub[r]]
    new_index = {old: new for new, old in enumerate(order)}
    return [(found[k][0], new_index[found[k][1]] if found[k][1] >= 0 else -1) for k in order]


def read_egg_skeleton(path: str | os.PathLike, *, unit: float | None = None, root: str | None = None) -> Skeleton:
    """The character's joint hierarchy and rest pose (module docstring).

    Args:
        path: the model egg (``.egg`` or ``.egg.pz``).
        unit: metres per file unit; ``None`` guesses it as ``guess_unit(height,
            target=1.0)`` (egg files carry no unit: the panda comes out in millimetres,
            0.48 m tall). Normalise characters by a measured length, not by this.
        root: the root joint to put first (joint 0 is the one whose animated translation
            a ``Motion`` keeps). Default: a root named like hips/pelvis/root, else the root
            with the most descendants. The other roots follow; file order is kept within
            each root's subtree.

    Returns a ``Skeleton`` with offsets in file units, rest rotations and scales from the
    ``<Transform>`` matrices, ``base`` = Z-up -> Y-up for Z-up files, and ``unit``.
    Raises ``FormatError`` when the file has no ``<Joint>``, or on bad numbers."""
    path = Path(path)
    tree = parse_egg(path)
    cs = _coordinate_system(path, tree)
    char = _character(tree)
    found: list[tuple[EggNode, int]] = []
    _collect_joints(char, -1, found)
    if not found:
        raise FormatError(path, "no <Joint> entries: not a character model")
    found = _order_roots(found, root, path)
    names, parents, offs, rests, scales = [], [], [], [], []
    seen: set[str] = set()
    for node, parent in found:
        nm = node.name or f"joint{len(names)}"
        if nm in seen:
            k = 2
            while f"{nm}_{k}" in seen:
                k += 1
            log.warning("%s: joint name %r repeats (line %d); renamed to %r", path, nm, node.line, f"{nm}_{k}")
            nm = f"{nm}_{k}"
        seen.add(nm)
        tr = node.first("transform")
        m = _transform_row(path, tr, cs) if tr is not None else np.eye(4)
        t, q, s = _row_to_trs(path, m, f"<Joint> {nm} (line {node.line})")
        names.append(nm)
        parents.append(parent)
        offs.append(t)
        rests.append(q)
        scales.append(s)
    base = Z_UP_TO_Y_UP if cs == "z" else np.eye(4)
    try:
        sk = Skeleton(tuple(names), np.array(parents, dtype=np.int64), np.array(offs), np.array(rests),
                      np.array(scales), base, 1.0)
        if unit is None:
            unit = guess_unit(sk.height(), target=1.0)
        return Skeleton(sk.names, sk.parents, sk.offsets, sk.rest_rot, sk.rest_scale, sk.base, float(unit))
    except SkeletonError as e:
        raise FormatError(path, str(e)) from None


# --------------------------------------------------------------------------- animation
_LETTERS = "ijkabchprxyz"
_DEFAULTS = dict(zip(_LETTERS, (1.0, 1.0, 1.0) + (0.0,) * 9))


def _joint_tables(node: EggNode, out: dict[str, EggNode]) -> None:
    for c in node.children:
        if c.kind == "table":
            xf = [g for g in c.children if g.kind in ("xfm$anim_s$", "xfm$anim")]
            if xf:
                out.setdefault(c.name, xf[0])
            _joint_tables(c, out)
        elif c.kind == "bundle":
            _joint_tables(c, out)


def _columns(path: Path, xf: EggNode) -> tuple[dict[str, np.ndarray], str, float | None]:
    """Component letter -> values (n,), the order string and the fps of one joint table."""
    order, fps = "srpht", None
    cols: dict[str, np.ndarray] = {}
    contents = None
    for c in xf.children:
        if c.kind in ("scalar", "char*"):
            key = c.name.lower()
            val = " ".join(c.values)
            if key == "order":
                order = val.strip().lower()
            elif key == "fps":
                try:
                    fps = float(val)
                except ValueError:
                    raise FormatError(path, f"fps {val!r} is not a number (line {c.line})") from None
                if not (math.isfinite(fps) and fps > 0):
                    raise FormatError(path, f"fps must be positive, got {val!r} (line {c.line})")
                if not 1.0 / limits.MAX_FRAME_TIME <= fps <= 1.0 / limits.MIN_FRAME_TIME:
                    raise FormatError(path, f"fps {val} is outside {1 / limits.MAX_FRAME_TIME:g}.."
                                            f"{1 / limits.MIN_FRAME_TIME:g} (line {c.line})")
            elif key == "contents":
                contents = val.strip().lower()
        elif c.kind == "s$anim":
            letter = c.name.lower()
            if len(letter) != 1 or letter not in _LETTERS:
                raise FormatError(path, f"<S$Anim> {c.name!r}: expected one of {_LETTERS!r} (line {c.line})")
            v = c.first("v")
            if v is None:
                raise FormatError(path, f"<S$Anim> {c.name} has no <V> values (line {c.line})")
            cols[letter] = _numbers(path, v, f"<S$Anim> {c.name}")
        elif c.kind == "v" and xf.kind == "xfm$anim":
            if contents is None:
                raise FormatError(path, f"<Xfm$Anim> without a contents string (line {xf.line})")
            data = _numbers(path, c, "<Xfm$Anim> values")
            if any(ch not in _LETTERS for ch in contents) or not contents:
                raise FormatError(path, f"bad contents {contents!r} (line {xf.line})")
            if data.size % len(contents):
                raise FormatError(path, f"<Xfm$Anim> has {data.size} values, not a multiple of "
                                        f"{len(contents)} ({contents}) (line {c.line})")
            table = data.reshape(-1, len(contents))
            for k, ch in enumerate(contents):
                cols[ch] = table[:, k]
    for ch in order:
        if ch not in "sphrt":
            raise FormatError(path, f"bad order string {order!r} (line {xf.line})")
    return cols, order, fps


def _compose(cols: dict[str, np.ndarray], order: str, cs: str, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame row-vector matrices (F, 4, 4) and rotation quaternions (F, 4)."""
    def col(ch: str) -> np.ndarray:
        v = cols.get(ch)
        return np.full(frames, _DEFAULTS[ch]) if v is None else np.broadcast_to(v, (frames,)) if v.size == 1 else v

    ax = _axes(cs)
    roll_sign = -1.0 if order == "sphrt" else 1.0  # Panda3D's legacy reversed roll
    scale = np.stack([col("i"), col("j"), col("k")], -1)
    shear = np.stack([col("a"), col("b"), col("c")], -1)
    trans = np.stack([col("x"), col("y"), col("z")], -1)
    angles = {"h": (ax["up"], col("h")), "p": (ax["right"], col("p")), "r": (ax["forward"], roll_sign * col("r"))}
    m = np.broadcast_to(np.eye(4), (frames, 4, 4)).copy()
    q = rot.q_identity((frames,))
    for ch in order:
        if ch == "s":
            step = _scale_shear_row(scale, shear, cs)
        elif ch == "t":
            step = np.broadcast_to(np.eye(4), (frames, 4, 4)).copy()
            step[:, 3, :3] = trans
        else:
            axis, deg = angles[ch]
            step = _rot_row(axis, deg)
            q = rot.q_mul(rot.axis_angle_q(axis, np.deg2rad(deg)), q)  # applied after the previous
        m = m @ step
    return m, q


def read_egg_animation(path: str | os.PathLike, skeleton: Skeleton, *, name: str | None = None) -> Motion:
    """Read a Panda3D animation egg (``<Bundle>`` of joint ``<Table>`` entries) for
    ``skeleton`` (from ``read_egg_skeleton``); see the module docstring.

    Returns a ``Motion`` with ``local_rot`` (F, J, 4) from the tables' rotations (scale
    and shear, when the order applies them first, do not change the rotation),
    ``root_pos`` (F, 3) = joint 0's table translation, ``fps`` from ``<Scalar> fps`` and
    ``name`` (default: the file name without its extensions, ``panda-walk4``).

    Raises ``FormatError`` for joints of the skeleton without a table, tables of
    different lengths, bad numbers or orders, a coordinate system other than the model's
    (inferred from ``skeleton.base``), or a truncated file."""
    path = Path(path)
    root = parse_egg(path)
    cs = _coordinate_system(path, root)
    model_cs = ("z" if np.allclose(skeleton.base, Z_UP_TO_Y_UP)
                else "y" if np.allclose(skeleton.base, np.eye(4)) else None)
    if model_cs is not None and model_cs != cs:
        raise FormatError(path, f"the animation is {cs.upper()}-up but the skeleton is {model_cs.upper()}-up")
    tables: dict[str, EggNode] = {}
    _joint_tables(root, tables)
    if not tables:
        raise FormatError(path, "no joint animation tables (<Table> with <Xfm$Anim_S$>): not an animation egg")
    missing = [n for n in skeleton.names if n not in tables]
    if missing:
        raise FormatError(path, f"no animation table for joints {missing[:8]}{' ...' if len(missing) > 8 else ''}")
    extra = sorted(set(tables) - set(skeleton.names))
    if extra:
        log.warning("%s: tables for joints the skeleton lacks are ignored: %s", path, extra[:8])

    parsed = {n: _columns(path, tables[n]) for n in skeleton.names}
    lengths = {n: max([v.size for v in c.values()] + [1]) for n, (c, _, _) in parsed.items()}
    owner = max(lengths, key=lambda n: lengths[n])
    frames = lengths[owner]
    for n, (c, _, _) in parsed.items():
        for letter, v in c.items():
            if v.size not in (1, frames):
                raise FormatError(path, f"table {n!r} column {letter!r} has {v.size} values but table {owner!r} "
                                        f"has {frames} frames (line {tables[n].line})")
            if v.size == 0:
                raise FormatError(path, f"table {n!r} column {letter!r} is empty (line {tables[n].line})")
    fpss = {f for (_, _, f) in parsed.values() if f is not None}
    if len(fpss) > 1:
        log.warning("%s: tables disagree on fps %s; using the first joint's", path, sorted(fpss))
    fps = parsed[skeleton.names[0]][2] or (fpss.pop() if fpss else 24.0)

    j = skeleton.num_joints
    limits.check_clip(path, frames, j)
    q = np.zeros((frames, j, 4))
    root_pos = np.zeros((frames, 3))
    size = max(float(np.ptp(skeleton.rest_global()[0], axis=0).max()), 1e-9)
    moving: dict[int, np.ndarray] = {}
    quiet: list[str] = []
    for i, n in enumerate(skeleton.names):
        cols, order, _ = parsed[n]
        m, qi = _compose(cols, order, cs, frames)
        s_pos = order.find("s")
        if s_pos < 0 or all(order.find(ch) > s_pos for ch in "hpr" if ch in order):
            q[:, i] = qi  # scale first: the rotation is the product of h, p, r
            t = m[:, 3, :3]
            sc = None
        else:  # scale after a rotation: decompose the matrix instead
            t, q[:, i], sc = rot.matrix_to_trs(np.swapaxes(m, -1, -2))
        if i == 0:
            root_pos = t.copy()
        elif np.abs(t - skeleton.offsets[i]).max() > 1e-4 * size:
            moving[i] = np.array(np.broadcast_to(t, (frames, 3)))  # animated (Motion.translated)
        else:
            quiet.append(n)
        if sc is None:
            sc = np.stack([cols.get(ch, np.array([_DEFAULTS[ch]])) * np.ones(frames) for ch in "ijk"], -1)
        if np.abs(sc / skeleton.rest_scale[i] - 1.0).max() > 1e-4:
            log.warning("%s: joint %r scales in the animation (%.4g..%.4g vs rest %.4g); scale is not animated",
                        path, n, float(sc.min()), float(sc.max()), float(skeleton.rest_scale[i].mean()))
    if name is None:
        name = path.name.split(".")[0]
    if quiet:
        log.debug("%s: translations of %d joints hold their rest offset", path, len(quiet))
    tr = tuple(sorted(moving))
    try:
        return Motion(skeleton, q, root_pos, snap_fps(fps), name, tr,
                      np.stack([moving[i] for i in tr], axis=1) if tr else None)
    except SkeletonError as e:
        raise FormatError(path, str(e)) from None


def read_egg(model_path: str | os.PathLike, anim_path: str | os.PathLike, *, unit: float | None = None) -> Motion:
    """``read_egg_animation(anim_path, read_egg_skeleton(model_path, unit=unit))``."""
    return read_egg_animation(anim_path, read_egg_skeleton(model_path, unit=unit))
