"""DeepMimic motion clips (JSON) and their URDF skeletons (numpy + the standard library).

A DeepMimic clip is JSON ``{"Loop": ..., "Frames": [[...], ...]}``; each frame is
``[duration, root position (3), root quaternion (4), then per movable URDF joint in file
order: a quaternion (w, x, y, z) for a spherical joint or one angle (radians) for a
revolute/continuous one]``. Fixed joints take no values. The humanoid has 44 values per
frame (``humanoid.urdf``: 8 spherical + 4 revolute joints), the laikago quadruped 20
(12 continuous joints).

What the file does not say is fixed by ``DeepMimicConventions``:

* ``HUMANOID`` (the default): root quaternion ``w x y z``, Y-up world, URDF scale detected
  (pybullet loads ``humanoid.urdf`` with ``globalScaling=0.25``; the clip's root positions
  are metres).
* ``LAIKAGO`` (chosen automatically when the URDF's movable joints are pybullet's laikago
  motors): the clip stores the root quaternion in pybullet's ``x y z w`` order in a Z-up
  world, and its joint angles map to URDF angles as ``direction * angle + offset`` with
  directions ``(-1, 1, 1, 1, 1, 1, -1, 1, 1, 1, 1, 1)`` and offsets ``(0, -0.7, 0.7)`` per
  leg, as pybullet's own laikago playback example (``testLaikago.py``) applies them.
  With these the toes touch the ground (lowest toe ~5 cm, the toe link's origin).

URDF scale detection: among ``1, 0.5, 0.25, 0.1, 0.01, 0.001`` metres per URDF unit, the
one whose lowest joint rests on the ground (median over frames of the lowest joint's
height closest to 0; every sample clip has ground contact). It is logged.

The skeleton (``UrdfRobot.skeleton``): one joint per URDF link, named after the link (the
humanoid's links and joints share names), in URDF file order (topologically sorted when
needed). A root link whose single child joint is fixed (the humanoid's ``base`` -> ``root``)
is folded into that child, so the humanoid has 15 joints; the laikago has 17 (chassis, 12
leg links, 4 toes). Joint origins give the offsets (scaled to metres) and rest rotations
(URDF ``rpy``: ``R = Rz(yaw) Ry(pitch) Rx(roll)``); a joint's local rotation is its rest
rotation times the file's rotation (quaternion, or the angle about the joint axis).

Coordinates: offsets and root positions in metres (``Skeleton.unit = 1``). A Z-up clip gets
the Z-up -> Y-up rotation ``Z_UP_TO_Y_UP`` in ``Skeleton.base`` and the root's rest rotation
``base^-1``, so the rest pose is the robot standing in its URDF frame (the laikago URDF is
itself Y-up, facing +Z, left = +X) while the animated root rotations stay the file's.
"""

from __future__ import annotations

import logging
import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motions_runtime import limits
from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError, SkeletonError
from motions_runtime.formats.bvh import snap_fps
from motions_runtime.kinematics import fk
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = [
    "DeepMimicConventions", "HUMANOID", "LAIKAGO", "UrdfJoint", "UrdfRobot", "Z_UP_TO_Y_UP",
    "read_deepmimic", "read_urdf",
]

#: Rotation that takes a Z-up world to Y-up: 180 degrees about (0, 1, 1)/sqrt(2), i.e.
#: (x, y, z) -> (-x, z, y). It keeps +Y (pybullet's laikago walking direction) as +Z
#: (the canonical facing direction).
Z_UP_TO_Y_UP = np.array([[-1.0, 0, 0, 0], [0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])

_DOF = {"spherical": 4, "revolute": 1, "continuous": 1, "fixed": 0}
_SCALE_CANDIDATES = (1.0, 0.5, 0.25, 0.1, 0.01, 0.001)


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF ``<joint>``: type, parent and child link, origin and axis.

    ``xyz`` (3,) and ``rpy`` (3,) are the origin in URDF units and radians; ``axis`` (3,)
    is the unit rotation axis in the child frame (revolute/continuous joints)."""

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]

    @property
    def dof(self) -> int:
        """Values per frame in a DeepMimic clip: 4 (spherical), 1 (revolute), 0 (fixed)."""
        return _DOF[self.type]


@dataclass(frozen=True)
class UrdfRobot:
    """A URDF robot: its links, its joints in file order, and the root link."""

    name: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]
    root: str
    path: str = ""

    @property
    def movable(self) -> tuple[UrdfJoint, ...]:
        """Joints that take values in a DeepMimic frame, in file order."""
        return tuple(j for j in self.joints if j.dof > 0)

    @property
    def frame_size(self) -> int:
        """Values per DeepMimic frame: 1 + 3 + 4 + sum of joint dofs (44 for the humanoid)."""
        return 8 + sum(j.dof for j in self.joints)

    def _layout(self) -> tuple[list[str], list[int], list[UrdfJoint | None], UrdfJoint | None]:
        """Skeleton joint names, parents, the URDF joint leading to each (None for the
        root) and the fixed joint folded into the root (or None)."""
        children = [j for j in self.joints if j.parent == self.root]
        folded = children[0] if len(children) == 1 and children[0].type == "fixed" else None
        root_name = folded.child if folded is not None else self.root
        rest = [j for j in self.joints if j is not folded]
        names = [root_name]
        via: list[UrdfJoint | None] = [None]
        placed = {root_name: 0}
        parents = [-1]
        pending = list(rest)
        while pending:  # stable topological sort: file order whenever it is already valid
            for k, j in enumerate(pending):
                if j.parent in placed:
                    placed[j.child] = len(names)
                    parents.append(placed[j.parent])
                    names.append(j.child)
                    via.append(j)
                    del pending[k]
                    break
            else:
                raise FormatError(self.path, f"joint {pending[0].name!r}: parent link {pending[0].parent!r} "
                                             f"is not connected to the root link {self.root!r}")
        return names, parents, via, folded

    def skeleton(self, scale: float = 1.0) -> Skeleton:
        """The rest skeleton, offsets = origins * ``scale`` (metres when ``scale`` is the
        URDF's metres per unit), rest rotations from the origins' ``rpy``."""
        names, parents, via, folded = self._layout()
        offsets = np.zeros((len(names), 3))
        rest = rot.q_identity((len(names),))
        for i, j in enumerate(via):
            src = folded if j is None else j
            if src is not None:
                offsets[i] = np.asarray(src.xyz) * scale
                rest[i] = _rpy_to_q(src.rpy)
        return Skeleton(tuple(names), np.array(parents, dtype=np.int64), offsets, rest_rot=rest, unit=1.0)


def _rpy_to_q(rpy) -> np.ndarray:
    r, p, y = rpy
    return rot.e_to_q(np.array([y, p, r]), "ZYX")  # URDF: fixed-axis roll, pitch, yaw


def _floats(path: Path, el: ET.Element, attr: str, default: str, what: str) -> tuple[float, float, float]:
    s = el.get(attr, default) if el is not None else default
    parts = s.split()
    try:
        v = tuple(float(x) for x in parts)
    except ValueError:
        raise FormatError(path, f"{what}: {attr}={s!r} is not three numbers") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise FormatError(path, f"{what}: {attr}={s!r} must be three finite numbers")
    return v  # type: ignore[return-value]


def read_urdf(path: str | os.PathLike) -> UrdfRobot:
    """Read the kinematic tree of a URDF file (links, joints, origins, axes).

    Joint types: ``spherical``, ``revolute``, ``continuous`` (= revolute without limits)
    and ``fixed``; ``prismatic``, ``planar`` and ``floating`` raise ``FormatError``.
    Trailing NUL bytes (pybullet's ``humanoid.urdf`` ends with one) are ignored.
    """
    path = Path(path)
    raw = limits.read_bytes(path, limits.MAX_TEXT_BYTES, "URDF file")
    raw = raw.rstrip(b"\x00 \r\n\t")
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as e:
        line = e.position[0] if getattr(e, "position", None) else "?"
        raise FormatError(path, f"not valid XML: {e} (line {line})") from None
    if root.tag != "robot":
        raise FormatError(path, f"root element is <{root.tag}>, expected <robot>")
    links = tuple(el.get("name", "") for el in root.findall("link"))
    if not links or any(not n for n in links):
        raise FormatError(path, "the robot has no links, or a link without a name")
    if len(set(links)) != len(links):
        raise FormatError(path, "link names repeat")
    joints = []
    for el in root.findall("joint"):
        name = el.get("name", "")
        jtype = el.get("type", "")
        what = f"joint {name!r}"
        if jtype not in _DOF:
            raise FormatError(path, f"{what}: unsupported joint type {jtype!r} (spherical, revolute, "
                                    "continuous and fixed are supported)")
        p, c = el.find("parent"), el.find("child")
        if p is None or c is None or not p.get("link") or not c.get("link"):
            raise FormatError(path, f"{what}: needs <parent link=...> and <child link=...>")
        for ln in (p.get("link"), c.get("link")):
            if ln not in links:
                raise FormatError(path, f"{what}: unknown link {ln!r}")
        origin = el.find("origin")
        xyz = _floats(path, origin, "xyz", "0 0 0", what)
        rpy = _floats(path, origin, "rpy", "0 0 0", what)
        axis = _floats(path, el.find("axis"), "xyz", "1 0 0", what)
        n = math.sqrt(sum(a * a for a in axis))
        if jtype in ("revolute", "continuous") and n < 1e-9:
            raise FormatError(path, f"{what}: zero rotation axis")
        axis = tuple(a / n for a in axis) if n > 0 else axis
        joints.append(UrdfJoint(name, jtype, p.get("link"), c.get("link"), xyz, rpy, axis))
    kids = [j.child for j in joints]
    if len(set(kids)) != len(kids):
        raise FormatError(path, "a link is the child of two joints")
    roots = [ln for ln in links if ln not in set(kids)]
    if len(roots) != 1:
        raise FormatError(path, f"expected one root link, found {roots}")
    robot = UrdfRobot(root.get("name", path.stem), links, tuple(joints), roots[0], str(path))
    robot._layout()  # validates connectivity
    return robot


# --------------------------------------------------------------------------- clips
def _default_urdf(path: Path) -> Path:
    for folder in (path.parent, path.parent.parent):
        cand = folder / "humanoid.urdf"
        if cand.exists():
            return cand
    raise FormatError(path, "no URDF given and no humanoid.urdf next to the clip or in its parent folder")


def _frame_lines(text: str) -> list[int]:
    """1-based line of the start of every frame (the '[' at depth 2 inside "Frames")."""
    m = re.search(r'"Frames"\s*:', text)
    if not m:
        return []
    out, depth, line = [], 0, text.count("\n", 0, m.end()) + 1
    for ch in text[m.end():]:
        if ch == "\n":
            line += 1
        elif ch == "[":
            depth += 1
            if depth == 2:
                out.append(line)
        elif ch == "]":
            depth -= 1
            if depth == 0:
                break
    return out


def _load_frames(path: Path, frame_size: int) -> np.ndarray:
    try:
        text = limits.read_bytes(path, limits.MAX_TEXT_BYTES, "DeepMimic clip").decode("utf-8")
    except UnicodeDecodeError:
        raise FormatError(path, "not UTF-8 text: not a DeepMimic clip") from None
    doc = limits.parse_json(path, text, "DeepMimic clip", allow_nan=False)
    if not isinstance(doc, dict) or not isinstance(doc.get("Frames"), list):
        raise FormatError(path, 'expected a JSON object with a "Frames" list')
    frames = doc["Frames"]
    if not frames:
        raise FormatError(path, "the clip has no frames")

    def where(k: int) -> str:
        ls = _frame_lines(text)
        return f" (line {ls[k]})" if k < len(ls) else ""

    for k, fr in enumerate(frames):
        if not isinstance(fr, list):
            raise FormatError(path, f"frame {k} is not a list{where(k)}")
        if len(fr) != frame_size:
            raise FormatError(path, f"frame {k} has {len(fr)} values, the URDF needs {frame_size}{where(k)}")
        for v in fr:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise FormatError(path, f"frame {k}: {v!r} is not a number{where(k)}")
    data = np.array(frames, dtype=np.float64)
    bad = ~np.isfinite(data)
    if bad.any():
        k = int(np.argwhere(bad)[0, 0])
        raise FormatError(path, f"frame {k} contains NaN or infinity{where(k)}")
    return data


def _root_quat(q4: np.ndarray, order: str) -> np.ndarray:
    return q4[:, [1, 2, 3, 0]] if order == "wxyz" else q4.copy()


def _assemble(robot: UrdfRobot, data: np.ndarray, scale: float,
              conv: "DeepMimicConventions") -> tuple[Skeleton, np.ndarray, np.ndarray]:
    """Skeleton, local rotations (F, J, 4) and root positions (F, 3) for one URDF scale."""
    quat_order, up = conv.root_quat, conv.up
    n_mov = len(robot.movable)
    dirs = np.ones(n_mov) if conv.joint_directions is None else np.asarray(conv.joint_directions, float)
    offs = np.zeros(n_mov) if conv.joint_offsets is None else np.asarray(conv.joint_offsets, float)
    sk = robot.skeleton(scale)
    _, _, via, folded = robot._layout()
    f = data.shape[0]
    q = np.broadcast_to(sk.rest_rot, (f, sk.num_joints, 4)).copy()
    col = 8
    index = {id(j): i for i, j in enumerate(via) if j is not None}
    for m, j in enumerate(robot.movable):
        i = index[id(j)]  # movable joints are never folded (only a fixed one is)
        vals = data[:, col:col + j.dof]
        col += j.dof
        if j.type == "spherical":
            local = rot.q_normalize(vals[:, [1, 2, 3, 0]])  # file: w x y z
        else:
            local = rot.axis_angle_q(np.asarray(j.axis), dirs[m] * vals[:, 0] + offs[m])
        q[:, i] = rot.q_mul(sk.rest_rot[i], local)
    root_q = rot.q_normalize(_root_quat(data[:, 4:8], quat_order))
    root_p = data[:, 1:4].copy()
    if folded is not None:  # root transform composed with the folded fixed joint's origin
        root_p = root_p + rot.q_rotate(root_q, np.asarray(folded.xyz) * scale)
        root_q = rot.q_mul(root_q, sk.rest_rot[0])
    q[:, 0] = root_q
    if up == "z":
        base_q = rot.r_to_q(Z_UP_TO_Y_UP[:3, :3])
        rest = sk.rest_rot.copy()
        rest[0] = rot.q_mul(rot.q_conj(base_q), rest[0])
        sk = Skeleton(sk.names, sk.parents, sk.offsets, rest, sk.rest_scale, Z_UP_TO_Y_UP, 1.0)
    return sk, q, root_p


def _ground_score(sk: Skeleton, q: np.ndarray, p: np.ndarray) -> float:
    """|median over frames of the lowest joint's height| (Y-up world, metres)."""
    step = max(1, q.shape[0] // 40)
    pos, _ = fk(sk, q[::step], p[::step])
    return float(abs(np.median(pos[..., 1].min(axis=-1))))




@dataclass(frozen=True)
class DeepMimicConventions:
    """What a DeepMimic clip leaves unsaid (module docstring).

    Attributes:
        root_quat: order of the root quaternion in a frame, ``"wxyz"`` or ``"xyzw"``.
        up: the clip's world up axis, ``"y"`` or ``"z"`` (Z-up gets a ``base`` rotation).
        urdf_scale: metres per URDF unit; ``None`` detects it (ground contact).
        joint_directions: per movable joint (URDF file order), a factor on 1-dof angles.
        joint_offsets: per movable joint, radians added after the factor.
    """

    root_quat: str = "wxyz"
    up: str = "y"
    urdf_scale: float | None = None
    joint_directions: tuple[float, ...] | None = None
    joint_offsets: tuple[float, ...] | None = None

    def check(self, path: Path, n_movable: int) -> None:
        if self.root_quat not in ("wxyz", "xyzw"):
            raise FormatError(path, f"root_quat must be 'wxyz' or 'xyzw', got {self.root_quat!r}")
        if self.up not in ("y", "z"):
            raise FormatError(path, f"up must be 'y' or 'z', got {self.up!r}")
        if self.urdf_scale is not None and not (math.isfinite(self.urdf_scale) and self.urdf_scale > 0):
            raise FormatError(path, f"urdf_scale must be a positive number, got {self.urdf_scale!r}")
        for nm in ("joint_directions", "joint_offsets"):
            v = getattr(self, nm)
            if v is not None and len(v) != n_movable:
                raise FormatError(path, f"{nm} has {len(v)} values, the URDF has {n_movable} movable joints")


HUMANOID = DeepMimicConventions()
LAIKAGO = DeepMimicConventions(
    root_quat="xyzw", up="z", urdf_scale=None,
    joint_directions=(-1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
    joint_offsets=(0.0, -0.7, 0.7) * 4,
)
_LAIKAGO_MOTORS = tuple(f"{leg}_{part}" for leg in ("FR", "FL", "RR", "RL") for part in
                        ("hip_motor_2_chassis_joint", "upper_leg_2_hip_motor_joint", "lower_leg_2_upper_leg_joint"))


def read_deepmimic(path: str | os.PathLike, urdf: str | os.PathLike | UrdfRobot | None = None, *,
                   conventions: DeepMimicConventions | None = None) -> Motion:
    """Read a DeepMimic clip (module docstring) into a ``Motion``.

    Args:
        path: the clip (``humanoid3d_walk.txt``, ``laikago_walk.txt``, ...).
        urdf: the skeleton (path or ``UrdfRobot``); default ``humanoid.urdf`` next to the
            clip or in its parent folder (the ``walker/`` clips).
        conventions: ``None`` picks ``LAIKAGO`` for pybullet's laikago URDFs and
            ``HUMANOID`` otherwise.

    Returns:
        ``Motion`` with ``fps = 1 / duration of the first frame`` (snapped to an integer
        within 1e-4), metres, name = the file stem.

    Raises:
        FormatError: frames with the wrong number of values for the URDF, NaN or
        non-numeric values, invalid JSON or URDF, a missing URDF.
    """
    path = Path(path)
    if urdf is None:
        urdf = _default_urdf(path)
    robot = urdf if isinstance(urdf, UrdfRobot) else read_urdf(urdf)
    if conventions is None:
        names = tuple(j.name for j in robot.movable)
        conventions = LAIKAGO if names == _LAIKAGO_MOTORS else HUMANOID
    conventions.check(path, len(robot.movable))
    data = _load_frames(path, robot.frame_size)
    dur = data[0, 0]
    if not dur > 0:
        raise FormatError(path, f"the first frame's duration must be positive, got {dur}")
    if not limits.MIN_FRAME_TIME <= dur <= limits.MAX_FRAME_TIME:
        raise FormatError(path, f"the first frame's duration {dur:.6g} s is outside "
                                f"{limits.MIN_FRAME_TIME:g}..{limits.MAX_FRAME_TIME:g} s")
    if data.shape[0] > 2 and np.ptp(data[:-1, 0]) > 1e-6 * dur:
        log.warning("%s: frame durations vary (%.4g..%.4g s); using the first", path,
                    data[:-1, 0].min(), data[:-1, 0].max())
    try:
        if conventions.urdf_scale is not None:
            sk, q, p = _assemble(robot, data, conventions.urdf_scale, conventions)
        else:
            scored = []
            for s in _SCALE_CANDIDATES:
                sk_s, q_s, p_s = _assemble(robot, data, s, conventions)
                scored.append((_ground_score(sk_s, q_s, p_s), s, (sk_s, q_s, p_s)))
            scored.sort(key=lambda t: t[0])
            score, s, (sk, q, p) = scored[0]
            log.info("%s: URDF scale %g m per unit (lowest joint %.3f m off the ground; next best "
                     "scale %g: %.3f m)", path, s, score, scored[1][1], scored[1][0])
        return Motion(sk, q, p, snap_fps(1.0 / dur), path.stem)
    except SkeletonError as e:
        raise FormatError(path, str(e)) from None
