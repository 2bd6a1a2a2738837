"""Biovision BVH motion files: reader and writer (numpy only).

Reading (``read_bvh``)
    * Any rotation channel order per joint (CMU ``Zrotation Yrotation Xrotation``, Boxing
      ``Zrotation Xrotation Yrotation``, ...): the channels are intrinsic Euler rotations
      applied in the listed order, ``R = R_c1 @ R_c2 @ R_c3`` (``rotations.e_to_q``), in
      degrees. Joints with fewer or repeated rotation channels are composed channel by
      channel in the same way.
    * Position channels on the (first) root give ``Motion.root_pos``; they *replace* the
      root's OFFSET (which is 0 in every common file). On any other joint **the first
      frame's values become that joint's offset** (axes without a channel keep the
      OFFSET value); when they move by more than 1e-6 of the skeleton's size over the
      clip the joint is animated (``Motion.translated`` / ``joint_pos``), otherwise they
      are ignored (debug log).
    * Several ``ROOT`` blocks are allowed; the later roots are treated like the
      non-root joints above (offset from the first frame, rotations and moving positions
      animated).
    * ``End Site`` blocks are dropped by default (CMU 01_01 has 31 joints, as the
      sample data lists it). With ``end_sites=True`` they become leaf joints named
      ``<parent>_end`` with identity rotation: they carry the toe/hand/head tips.
    * Names are made unique by appending ``_2``, ``_3``, ... (logged).
    * ``fps = 1 / Frame Time``, snapped to the nearest integer when within 1e-4 of it
      (CMU writes ``.0083333``: 120 fps).
    * Rest rotations are identity; offsets stay in file units; ``Skeleton.unit``
      (metres per file unit) is guessed from the standing height measured in the motion
      (``plausibility.unit_of_motion``, e.g. the Bandai-Namco files, whose rest pose lies
      along +X: centimetres), else from the rest height (``guess_unit``).

Writing (``write_bvh``)
    BVH rest poses have identity rotations. A skeleton with rest rotations, rest scales
    or a ``base`` transform (glTF, Panda3D egg) is *baked*: every BVH offset is the
    world-space rest vector from the parent joint to the joint, and every BVH joint's
    global rotation is ``L_world(t) @ L_world_rest^-1`` (``L`` the accumulated linear map,
    rotation times scale), so the written file reproduces the motion's world FK joint
    positions. That product is a rotation when every rest scale is uniform (mirrors, i.e.
    negative scales, included); otherwise its nearest rotation is used and a warning
    gives the position error. The file is written with ``fileio.atomic_write_text`` (a
    temporary file in the target folder, moved into place): never partially written.
"""

from __future__ import annotations

import io
import logging
import math
import os
import re
from pathlib import Path
from typing import Iterator

import numpy as np

from motions_runtime import limits
from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError, SkeletonError
from motions_runtime.fileio import atomic_write_text  # re-exported: the one atomic writer
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["read_bvh", "write_bvh", "guess_unit", "snap_fps", "atomic_write_text", "UNIT_CANDIDATES"]

#: Candidate units (metres per file unit) for ``guess_unit``, with their names.
UNIT_CANDIDATES: dict[str, float] = {
    "metres": 1.0,
    "centimetres": 0.01,
    "millimetres": 0.001,
    "inches": 0.0254,
    "feet": 0.3048,
    # CMU's ASF/AMC data are in units of 0.45 inch ("length 1/0.45" in the ASF header);
    # the BVH conversions keep those units.
    "cmu": 0.0254 / 0.45,
}

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_LOOKUP = {c.lower(): c for c in _CHANNELS}


# --------------------------------------------------------------------------- helpers
def guess_unit(height: float, *, target: float = 1.7, candidates: dict[str, float] | None = None,
               quiet: bool = False) -> float:
    """The candidate unit (metres per file unit) that makes ``height`` (file units) closest
    to ``target`` metres on a log scale.

    The default target is an adult human (1.7 m); candidates are ``UNIT_CANDIDATES``
    (metres, centimetres, millimetres, inches, feet and CMU's 0.45 inch). A warning is
    logged when even the best candidate leaves the height outside 1.0-2.5 m (a child, an
    animal, or an unusual unit: pass the unit explicitly then). A non-positive height
    gives 1.0. ``quiet`` leaves the warning to the caller.
    """
    cands = UNIT_CANDIDATES if candidates is None else candidates
    if not (np.isfinite(height) and height > 0):
        return 1.0
    name, unit = min(cands.items(), key=lambda kv: abs(math.log(height * kv[1] / target)))
    metres = height * unit
    if not (1.0 <= metres <= 2.5) and target == 1.7 and not quiet:
        log.warning("height %.4g file units is %.3g m in the most plausible unit (%s); "
                    "pass the unit explicitly if that is wrong", height, metres, name)
    return unit


def snap_fps(fps: float, tol: float = 1e-4) -> float:
    """``fps`` rounded to the nearest integer when within a relative ``tol`` of it."""
    r = round(fps)
    if r > 0 and abs(fps - r) <= tol * r:
        return float(r)
    return float(fps)


class _Tokens:
    """Whitespace tokens of the hierarchy part with their (1-based) line numbers, scanned
    lazily (one token of look-ahead): memory stays that of the joints parsed so far, so the
    joint limit stops a hostile hierarchy before its tokens are all held."""

    def __init__(self, path: Path, lines: list[str], stop: int):
        self.path = path
        self._it = self._scan(lines, stop)
        self._cur: tuple[str, int] | None = next(self._it, None)
        self.last_line = stop

    @staticmethod
    def _scan(lines: list[str], stop: int) -> Iterator[tuple[str, int]]:
        for i in range(stop):
            for t in lines[i].split():
                if "{" not in t and "}" not in t:
                    yield t, i + 1
                    continue
                # Some writers glue braces to names ("Hips{"): split them off.
                for part in re.split(r"([{}])", t):
                    if part:
                        yield part, i + 1

    def peek(self) -> str | None:
        return None if self._cur is None else self._cur[0]

    def line(self) -> int:
        return self.last_line if self._cur is None else self._cur[1]

    def next(self, what: str) -> tuple[str, int]:
        if self._cur is None:
            raise FormatError(self.path, f"unexpected end of the hierarchy, expected {what} (line {self.last_line})")
        t, self._cur = self._cur, next(self._it, None)
        return t

    def expect(self, word: str) -> int:
        t, ln = self.next(repr(word))
        if t != word:
            raise FormatError(self.path, f"expected {word!r}, found {t!r} (line {ln})")
        return ln

    def number(self, what: str) -> float:
        t, ln = self.next(what)
        try:
            v = float(t)
        except ValueError:
            raise FormatError(self.path, f"{what}: {t!r} is not a number (line {ln})") from None
        if not math.isfinite(v):
            raise FormatError(self.path, f"{what}: {t!r} is not a finite number (line {ln})")
        return v


# --------------------------------------------------------------------------- reading
def read_bvh(path: str | os.PathLike, *, unit: float | None = None, end_sites: bool = False) -> Motion:
    """Read a BVH file into a ``Motion`` (see the module docstring for the conventions).

    Args:
        path: the ``.bvh`` file.
        unit: metres per file unit for ``Skeleton.unit``; ``None`` guesses it from the
            standing height in the motion, else the rest height (``guess_unit``: CMU ->
            0.0254/0.45, centimetre files -> 0.01, ...).
        end_sites: keep ``End Site`` blocks as leaf joints named ``<parent>_end``.

    Returns:
        ``Motion`` with ``local_rot`` (F, J, 4) xyzw, ``root_pos`` (F, 3) in file units,
        ``fps`` from ``Frame Time`` and ``name`` = the file stem.

    Raises:
        FormatError: naming the file, the problem and the line (truncated data, channel
        counts that do not match the hierarchy, non-numeric or NaN values, ...).
    """
    path = Path(path)
    text = limits.read_text(path, what="BVH file", errors="replace")
    lines = text.split("\n")
    motion_line = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    if motion_line is None:
        raise FormatError(path, "no MOTION section: not a BVH file or truncated")
    joints = _parse_hierarchy(path, _Tokens(path, lines, motion_line))
    frames, frame_time, data_start = _parse_motion_header(path, lines, motion_line)
    n_channels = sum(len(j["channels"]) for j in joints)
    # before allocating: with channels the data must hold every declared value (checked
    # while parsing, bounded by the file); without channels only this bounds the clip
    limits.check_clip(path, frames, len(joints), f"Frames: {frames}")
    data = _parse_frames(path, lines, data_start, frames, n_channels)
    return _build_motion(path, joints, data, frame_time, unit, end_sites)


def _parse_hierarchy(path: Path, tk: _Tokens) -> list[dict]:
    """Joint records in file order: name, parent, offset, channels [(kind, axis, column)].
    One recursive-descent parser over the token stream (~80 lines): split, the grammar's
    states would be spread over functions that share the stack and the column counter."""
    if tk.peek() is None:
        raise FormatError(path, "empty hierarchy (line 1)")
    t, ln = tk.next("HIERARCHY")
    if t.upper() != "HIERARCHY":
        raise FormatError(path, f"expected HIERARCHY, found {t!r} (line {ln}): not a BVH file")
    joints: list[dict] = []
    col = 0
    stack: list[int] = []  # indices of open joints
    while tk.peek() is not None:
        t, ln = tk.next("ROOT, JOINT, End Site or '}'")
        key = t.upper()
        if key in ("ROOT", "JOINT", "END") and len(joints) >= limits.MAX_JOINTS:
            # checked as the parser meets each joint, before it is held
            raise FormatError(path, f"more than {limits.MAX_JOINTS} joints and End Sites (line {ln}): over the limit "
                                    f"($MOTIONS_MAX_JOINTS, docs/reliability.md)")
        if key in ("ROOT", "JOINT"):
            if key == "JOINT" and not stack:
                raise FormatError(path, f"JOINT outside of a ROOT block (line {ln})")
            if key == "ROOT" and stack:
                raise FormatError(path, f"ROOT inside another joint's block (line {ln})")
            # The name is the rest of the line (names may contain spaces).
            name_parts = []
            while tk.peek() is not None and tk.line() == ln and tk.peek() != "{":
                name_parts.append(tk.next("a name")[0])
            if not name_parts:
                raise FormatError(path, f"{t} without a name (line {ln})")
            joints.append({"name": " ".join(name_parts), "parent": stack[-1] if stack else -1,
                           "offset": None, "channels": [], "end": False, "line": ln})
            stack.append(len(joints) - 1)
            tk.expect("{")
        elif key == "END":
            t2, ln2 = tk.next("Site")
            if t2.upper() != "SITE":
                raise FormatError(path, f"expected 'End Site', found 'End {t2}' (line {ln2})")
            if not stack:
                raise FormatError(path, f"End Site outside of a joint (line {ln})")
            parent = stack[-1]
            joints.append({"name": joints[parent]["name"] + "_end", "parent": parent,
                           "offset": None, "channels": [], "end": True, "line": ln})
            stack.append(len(joints) - 1)
            tk.expect("{")
        elif key == "OFFSET":
            if not stack:
                raise FormatError(path, f"OFFSET outside of a joint (line {ln})")
            j = joints[stack[-1]]
            if j["offset"] is not None:
                raise FormatError(path, f"second OFFSET for {j['name']!r} (line {ln})")
            j["offset"] = np.array([tk.number(f"OFFSET of {j['name']!r}") for _ in range(3)])
        elif key == "CHANNELS":
            if not stack:
                raise FormatError(path, f"CHANNELS outside of a joint (line {ln})")
            j = joints[stack[-1]]
            if j["end"]:
                raise FormatError(path, f"End Site of {joints[j['parent']]['name']!r} has CHANNELS (line {ln})")
            if j["channels"]:
                raise FormatError(path, f"second CHANNELS for {j['name']!r} (line {ln})")
            n_f = tk.number(f"channel count of {j['name']!r}")
            n = int(n_f)
            if n != n_f or n < 0:
                raise FormatError(path, f"channel count of {j['name']!r} must be a whole number, got {n_f} (line {ln})")
            for k in range(n):
                nxt = tk.peek()
                if nxt is None or nxt.lower() not in _CHANNEL_LOOKUP:
                    found = "the end of the hierarchy" if nxt is None else repr(nxt)
                    raise FormatError(
                        path, f"CHANNELS of {j['name']!r} declares {n} channels but lists {k} "
                              f"(found {found}, line {tk.line()})")
                c = _CHANNEL_LOOKUP[tk.next("a channel")[0].lower()]
                j["channels"].append(("pos" if c.endswith("position") else "rot", c[0], col))
                col += 1
            if tk.peek() is not None and tk.peek().lower() in _CHANNEL_LOOKUP and tk.line() == ln:
                raise FormatError(path, f"CHANNELS of {j['name']!r} declares {n} channels but lists more (line {ln})")
        elif t == "}":
            if not stack:
                raise FormatError(path, f"unbalanced '}}' (line {ln})")
            j = joints[stack.pop()]
            if j["offset"] is None:
                raise FormatError(path, f"{j['name']!r} has no OFFSET (line {j['line']})")
        else:
            raise FormatError(path, f"unexpected {t!r} in the hierarchy (line {ln})")
    if stack:
        raise FormatError(path, f"block of {joints[stack[-1]]['name']!r} is not closed before MOTION "
                                f"(line {tk.last_line}): truncated hierarchy")
    if not joints:
        raise FormatError(path, "the hierarchy has no ROOT")
    return joints


def _parse_motion_header(path: Path, lines: list[str], motion_line: int) -> tuple[int, float, int]:
    vals: dict[str, tuple[str, int]] = {}
    i = motion_line + 1
    while i < len(lines) and len(vals) < 2:
        s = lines[i].strip()
        i += 1
        if not s:
            continue
        m = re.match(r"^(frames|frame\s+time)\s*:\s*(\S*)\s*$", s, re.IGNORECASE)
        if not m:
            raise FormatError(path, f"expected 'Frames:' and 'Frame Time:' after MOTION, found {s[:40]!r} (line {i})")
        vals["frames" if m.group(1).lower() == "frames" else "time"] = (m.group(2), i)
    if "frames" not in vals or "time" not in vals:
        raise FormatError(path, f"missing 'Frames:' or 'Frame Time:' after MOTION (line {i}): truncated file")
    s, ln = vals["frames"]
    try:
        frames = int(s)
    except ValueError:
        raise FormatError(path, f"Frames: {s!r} is not a whole number (line {ln})") from None
    if frames < 1:
        raise FormatError(path, f"Frames: {frames} (a clip needs at least one frame, line {ln})")
    s, ln = vals["time"]
    try:
        frame_time = float(s)
    except ValueError:
        raise FormatError(path, f"Frame Time: {s!r} is not a number (line {ln})") from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise FormatError(path, f"Frame Time must be a positive number, got {s!r} (line {ln})")
    if not limits.MIN_FRAME_TIME <= frame_time <= limits.MAX_FRAME_TIME:
        raise FormatError(path, f"Frame Time {s} s is outside {limits.MIN_FRAME_TIME:g}..{limits.MAX_FRAME_TIME:g} s "
                                f"(line {ln})")
    return frames, frame_time, i


def _parse_frames(path: Path, lines: list[str], start: int, frames: int, n_channels: int) -> np.ndarray:
    """(frames, n_channels) float64 from the data lines; vectorised fast path, and a
    line-by-line diagnosis when anything is off."""
    if n_channels == 0:
        return np.zeros((frames, 0))
    body = "\n".join(lines[start:])
    # at most twice the declared values are split off (a writer may add a frame or two; see
    # below): data far beyond the header is refused without holding its tokens
    cap = 2 * frames * n_channels + n_channels
    toks = body.split(None, cap)
    if len(toks) > cap:
        raise FormatError(path, f"the motion data holds more than {cap // n_channels} frames of {n_channels} values "
                                f"but the header declares Frames: {frames}")
    try:
        flat = np.array(toks, dtype=np.float64)
    except ValueError:
        flat = None
    if flat is not None and np.all(np.isfinite(flat)):
        if flat.size == frames * n_channels:
            return flat.reshape(frames, n_channels)
        if flat.size > frames * n_channels and flat.size % n_channels == 0:
            # Some exporters (e.g. the Boxing sample) write one frame more than they
            # declare; like assimp, keep the declared count.
            log.warning("%s: %d frames of data but the header declares Frames: %d; reading %d",
                        path, flat.size // n_channels, frames, frames)
            return flat[: frames * n_channels].reshape(frames, n_channels)
    _diagnose_frames(path, lines, start, frames, n_channels)
    raise FormatError(path, "motion data could not be read")  # pragma: no cover (diagnosis raises)


def _diagnose_frames(path: Path, lines: list[str], start: int, frames: int, n_channels: int) -> None:
    """Raise the FormatError that describes the first problem in the data lines."""
    rows = [(i + 1, lines[i].split()) for i in range(start, len(lines)) if lines[i].strip()]
    for k, (ln, toks) in enumerate(rows):
        for t in toks:
            try:
                v = float(t)
            except ValueError:
                raise FormatError(path, f"frame {k}: {t!r} is not a number (line {ln})") from None
            if not math.isfinite(v):
                raise FormatError(path, f"frame {k}: value {t!r} is not finite (line {ln})")
    total = sum(len(t) for _, t in rows)
    last = rows[-1][0] if rows else start
    one_per_line = all(len(t) == n_channels for _, t in rows[:-1])
    if one_per_line:
        for k, (ln, toks) in enumerate(rows[:frames]):
            if len(toks) != n_channels:
                if k == len(rows) - 1 and len(toks) < n_channels:
                    raise FormatError(path, f"truncated: frame {k} has {len(toks)} of {n_channels} values "
                                            f"(line {ln}); the header declares {frames} frames")
                raise FormatError(path, f"frame {k} has {len(toks)} values but the hierarchy declares "
                                        f"{n_channels} channels (line {ln})")
    else:
        for k, (ln, toks) in enumerate(rows):
            if len(toks) != n_channels:
                raise FormatError(path, f"frame {k} has {len(toks)} values but the hierarchy declares "
                                        f"{n_channels} channels (line {ln})")
    if total < frames * n_channels:
        raise FormatError(path, f"truncated: {len(rows)} of {frames} frames present "
                                f"({total} of {frames * n_channels} values, data ends at line {last})")
    raise FormatError(path, f"{len(rows)} frames of data but the header declares Frames: {frames} "
                            f"(extra data from line {rows[frames][0] if len(rows) > frames else last})")


def _build_motion(path: Path, joints: list[dict], data: np.ndarray, frame_time: float,
                  unit: float | None, end_sites: bool) -> Motion:
    """The ``Motion`` of parsed joint records and the (F, channels) frame data
    (``read_bvh``). One function (~85 lines): rest offsets, the unit guess, end-site
    dropping and the per-joint channel decoding index the same records in one pass."""
    f = data.shape[0]
    # Rest positions (identity rest rotations) of every record, end sites included: the
    # unit guess uses the head/toe tips even when end sites are dropped.
    offs = []
    for j in joints:
        o = j["offset"].copy()
        pos_ch = [c for c in j["channels"] if c[0] == "pos"]
        if pos_ch and j is not joints[0]:
            for _, axis, col in pos_ch:
                o["XYZ".index(axis)] = data[0, col]
        offs.append(o)
    rest = np.zeros((len(joints), 3))
    for i, j in enumerate(joints):
        rest[i] = offs[i] + (rest[j["parent"]] if j["parent"] >= 0 else 0.0)
    size = float(np.ptp(rest, axis=0).max()) if len(joints) > 1 else 1.0
    height = float(np.ptp(rest[:, 1])) if len(joints) > 1 else 0.0

    keep = [i for i, j in enumerate(joints) if end_sites or not j["end"]]
    new_index = {old: new for new, old in enumerate(keep)}
    names: list[str] = []
    seen: dict[str, int] = {}
    for old in keep:
        nm = joints[old]["name"]
        if nm in seen:
            k = seen[nm] + 1
            while f"{nm}_{k}" in seen:
                k += 1
            seen[nm] = k
            log.warning("%s: joint name %r repeats; renamed to %r", path, nm, f"{nm}_{k}")
            nm = f"{nm}_{k}"
        seen.setdefault(nm, 1)
        names.append(nm)
    parents = np.array([new_index[joints[o]["parent"]] if joints[o]["parent"] >= 0 else -1 for o in keep],
                       dtype=np.int64)
    offsets = np.array([offs[o] for o in keep])

    jn = len(keep)
    q = rot.q_identity((f, jn))
    root_pos = np.broadcast_to(offsets[0], (f, 3)).copy()
    moving: dict[int, np.ndarray] = {}  # joint (not 0) -> (F, 3) animated offset
    by_order: dict[str, list[tuple[int, list[int]]]] = {}
    for new, old in enumerate(keep):
        ch = joints[old]["channels"]
        rch = [(axis, col) for kind, axis, col in ch if kind == "rot"]
        pch = [(axis, col) for kind, axis, col in ch if kind == "pos"]
        if pch:
            if new == 0:
                for axis, col in pch:
                    root_pos[:, "XYZ".index(axis)] = data[:, col]
            else:
                cols = [col for _, col in pch]
                moved = float(np.ptp(data[:, cols], axis=0).max()) if f > 1 else 0.0
                if moved > 1e-6 * max(size, 1e-9):
                    t = np.broadcast_to(offsets[new], (f, 3)).copy()
                    for axis, col in pch:
                        t[:, "XYZ".index(axis)] = data[:, col]
                    moving[new] = t
                else:
                    log.debug("%s: position channels of %r hold their first value (used as its offset)",
                              path, names[new])
        order = "".join(a for a, _ in rch)
        if len(order) == 3 and len(set(order)) == 3:
            by_order.setdefault(order, []).append((new, [c for _, c in rch]))
        elif rch:  # fewer or repeated rotation channels: compose one by one
            qj = rot.q_identity((f,))
            for axis, col in rch:
                qj = rot.q_mul(qj, rot.axis_angle_q(np.eye(3)["XYZ".index(axis)], np.deg2rad(data[:, col])))
            q[:, new] = qj
    for order, items in by_order.items():
        idx = [n for n, _ in items]
        cols = np.array([c for _, c in items])  # (Jg, 3)
        q[:, idx] = rot.e_to_q(data[:, cols], order, degrees=True)  # (F, Jg, 4)

    guessed = unit is None
    if guessed:
        unit = guess_unit(height, quiet=True)  # the rest pose's guess, replaced below when the motion stands
    try:
        sk = Skeleton(tuple(names), parents, offsets, unit=float(unit))
        tr = tuple(sorted(moving))
        m = Motion(sk, q, root_pos, snap_fps(1.0 / frame_time), path.stem, tr,
                   np.stack([moving[i] for i in tr], axis=1) if tr else None)
    except SkeletonError as e:
        raise FormatError(path, str(e)) from None
    return _unit_from_motion(path, m, height) if guessed else m


def _unit_from_motion(path: Path, m: Motion, rest_height: float) -> Motion:
    """``m`` with ``Skeleton.unit`` from the standing height measured in the motion
    (``plausibility.unit_of_motion``: median over the upright frames of the head above the
    lowest foot), logged at INFO where it differs from the rest pose's guess; the rest
    height's guess (``guess_unit``, with its warning) when the motion is not a
    measurable human."""
    from motions_runtime.plausibility import unit_of_motion

    got = unit_of_motion(m, source=path)
    if got is None:
        guess_unit(rest_height)  # warns when even the best unit is implausible
        return m
    unit, name, metres = got
    if math.isclose(unit, m.skeleton.unit, rel_tol=1e-9):
        return m
    log.info("%s: units: %s, from a standing height of %.0f cm in the motion (the rest pose's height of %.4g "
             "units suggested %.4g m per unit)", path, name, 100 * metres, rest_height, m.skeleton.unit)
    sk = m.skeleton
    return m.replace(skeleton=Skeleton(sk.names, sk.parents, sk.offsets, unit=unit))


# --------------------------------------------------------------------------- writing
def write_bvh(path: str | os.PathLike, motion: Motion, *, order: str = "ZXY", precision: int = 6) -> None:
    """Write ``motion`` as a BVH file, atomically (``fileio.atomic_write_text``).

    Rest rotations, rest scales and ``Skeleton.base`` are baked (module docstring), so
    ``read_bvh(path).positions()`` equals ``motion.positions()`` (world space, file
    units) up to the written precision. Every joint gets three rotation channels in
    ``order`` (e.g. ``"ZXY"`` -> ``Zrotation Xrotation Yrotation``), the first root also
    ``Xposition Yposition Zposition``, and so does every joint the motion translates
    (``Motion.translated``: its position channels hold the parent-relative position in
    the parent's baked frame, so world positions are reproduced). Leaf joints named ``<parent>_end`` are written as
    ``End Site`` (their rotation moves no joint); other leaves get a zero-length End Site.
    Euler angles are unwrapped over time (no 360-degree jumps). Joints are written
    depth-first, so a skeleton whose order is not depth-first is read back reordered
    (same names and parents).

    Raises:
        FormatError: bad ``order`` or ``precision``, or the file cannot be written.
    """
    path = Path(path)
    order_u = str(order).upper()
    if len(order_u) != 3 or set(order_u) != set("XYZ"):
        raise FormatError(path, f"Euler order must be a permutation of 'XYZ', got {order!r}")
    if not (isinstance(precision, int) and 1 <= precision <= 17):
        raise FormatError(path, f"precision must be an integer in 1..17, got {precision!r}")
    text = _bvh_text(path, motion, order_u, precision)
    try:
        atomic_write_text(path, text)
    except OSError as e:
        raise FormatError(path, f"cannot write: {e.strerror or e}") from None


def _bvh_text(path: Path, motion: Motion, order: str, precision: int) -> str:
    """The BVH text of ``motion`` (``write_bvh``): bake, check the bake, write hierarchy and
    frames. One function (~85 lines): the written joint order, the channel columns and the
    baked rotations are built together and must stay in step."""
    sk = motion.skeleton
    jn = sk.num_joints
    pos_w = motion.positions(world=True)  # (F, J, 3)
    rest_pos, _ = sk.rest_global()  # (J, 3)
    parents = sk.parents
    offsets = np.where((parents >= 0)[:, None], rest_pos - rest_pos[np.maximum(parents, 0)], rest_pos)
    # BVH global rotation = world linear map now times its inverse at rest (a rotation
    # whenever rest scales are uniform, mirrors included), projected onto rotations.
    lin = _linear_maps(sk, motion.local_rot)  # (F, J, 3, 3)
    lin_rest = _linear_maps(sk, sk.rest_rot[None])[0]  # (J, 3, 3)
    g = rot.r_to_q(_nearest_rotation(lin @ np.linalg.inv(lin_rest)[None]))  # (F, J, 4)
    local = g.copy()
    nonroot = np.nonzero(parents >= 0)[0]
    local[:, nonroot] = rot.q_mul(rot.q_conj(g[:, parents[nonroot]]), g[:, nonroot])
    root_pos = pos_w[:, 0]
    # animated joint translations: the parent-relative world vector in the parent's BVH
    # frame (its global rotation g), or the world position for an extra root
    moving: dict[int, np.ndarray] = {}
    for i in motion.translated:
        p = parents[i]
        if p < 0:
            moving[int(i)] = pos_w[:, i]
        else:
            moving[int(i)] = np.einsum("fba,fb->fa", rot.q_to_r(g[:, p]), pos_w[:, i] - pos_w[:, p])

    # Check the bake (non-uniform rest scales are not exactly representable).
    err = _bake_error(sk, offsets, local, root_pos, pos_w, moving)
    if err > 1e-6 * max(float(np.ptp(rest_pos, axis=0).max()), 1e-9):
        log.warning("%s: the skeleton's rest scales cannot be baked exactly into BVH offsets; "
                    "joint positions differ by up to %.3g units", path, err)

    children: list[list[int]] = [[] for _ in range(jn)]
    for i in range(jn):
        if parents[i] >= 0:
            children[parents[i]].append(i)
    is_end = [not children[i] and parents[i] >= 0 and sk.names[i] == sk.names[parents[i]] + "_end"
              for i in range(jn)]

    def clean(name: str) -> str:
        out = re.sub(r"\s+", "_", name.strip()) or "joint"
        return out.replace("{", "_").replace("}", "_")

    fmt = f"{{:.{precision}f}}"
    rot_names = " ".join(f"{a}rotation" for a in order)
    out = io.StringIO()
    out.write("HIERARCHY\n")
    written: list[int] = []  # joints with channels, in column order

    def emit(i: int, depth: int) -> None:
        ind = "\t" * depth
        o = " ".join(fmt.format(v) for v in offsets[i])
        if is_end[i]:
            out.write(f"{ind}End Site\n{ind}{{\n{ind}\tOFFSET {o}\n{ind}}}\n")
            return
        kind = "ROOT" if parents[i] < 0 else "JOINT"
        out.write(f"{ind}{kind} {clean(sk.names[i])}\n{ind}{{\n{ind}\tOFFSET {o}\n")
        if i == 0 or i in moving:
            out.write(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot_names}\n")
        else:
            out.write(f"{ind}\tCHANNELS 3 {rot_names}\n")
        written.append(i)
        if children[i]:
            for c in children[i]:
                emit(c, depth + 1)
        else:
            z = " ".join(fmt.format(0.0) for _ in range(3))
            out.write(f"{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {z}\n{ind}\t}}\n")
        out.write(f"{ind}}}\n")

    for r in sk.roots:
        emit(r, 0)

    e = rot.q_to_e(local[:, written], order, degrees=True)  # (F, Jw, 3)
    e = np.unwrap(e, period=360.0, axis=0)
    cols = []
    for k, i in enumerate(written):
        if i == 0:
            cols.append(root_pos)
        elif i in moving:
            cols.append(moving[i])
        cols.append(e[:, k])
    data = np.concatenate(cols, axis=1)
    f = data.shape[0]
    out.write(f"MOTION\nFrames: {f}\nFrame Time: {1.0 / motion.fps:.10g}\n")
    np.savetxt(out, data, fmt=f"%.{precision}f", delimiter=" ")
    return out.getvalue()


def _linear_maps(sk: Skeleton, local_rot: np.ndarray) -> np.ndarray:
    """World linear part (rotation times scale, ``base`` included) of every joint's
    frame, (F, J, 3, 3), as ``kinematics.fk`` accumulates it."""
    r = rot.q_to_r(local_rot)  # (F, J, 3, 3)
    lin = np.empty_like(r)
    base_lin = sk.base[:3, :3]
    for i in range(sk.num_joints):
        m = r[:, i] * sk.rest_scale[i][None, None, :]
        p = sk.parents[i]
        lin[:, i] = (base_lin if p < 0 else lin[:, p]) @ m
    return lin


def _nearest_rotation(m: np.ndarray) -> np.ndarray:
    """Polar projection of (..., 3, 3) matrices onto rotations."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    neg = np.linalg.det(r) < 0
    if np.any(neg):
        u[neg, :, -1] *= -1
        r = u @ vt
    return r


def _bake_error(sk: Skeleton, offsets: np.ndarray, local: np.ndarray, root_pos: np.ndarray,
                pos_w: np.ndarray, moving: dict[int, np.ndarray] | None = None) -> float:
    """Max distance between the baked skeleton's FK and the motion's world FK."""
    from motions_runtime.kinematics import fk

    baked = Skeleton(sk.names, sk.parents, offsets)
    step = max(1, local.shape[0] // 50)
    local_pos = None
    if moving:
        local_pos = np.array(np.broadcast_to(offsets, (local.shape[0],) + offsets.shape))
        for i, t in moving.items():
            local_pos[:, i] = t
        local_pos = local_pos[::step]
    p, _ = fk(baked, local[::step], root_pos[::step], local_pos=local_pos)
    return float(np.abs(p - pos_w[::step]).max())
