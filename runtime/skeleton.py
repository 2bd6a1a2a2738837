"""The skeleton: joint names, parent links and the rest pose (DESIGN §2)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from motions_runtime import limits
from motions_runtime import rotations as rot
from motions_runtime.errors import SkeletonError


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy with its rest pose.

    Attributes:
        names: unique joint names, (J,).
        parents: parent index per joint, (J,) int; ``parents[i] < i``; roots are -1 (there
            may be several, e.g. the 0 A.D. wolf).
        offsets: rest local translation of each joint in its parent's frame, (J, 3), in the
            file's units (the readers report the unit in ``Skeleton.unit``).
        rest_rot: rest local rotation of each joint, (J, 4) xyzw (glTF nodes carry them; BVH
            rests are identity).
        rest_scale: rest local scale, (J, 3); ones for every format except glTF nodes that
            carry a scale.
        base: 4x4 transform of the roots' parent (e.g. the glTF nodes above the skin, or a
            Z-up to Y-up conversion); identity when the file has none.
        unit: metres per file unit (1.0 = metres, 0.01 = centimetres), a best estimate.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    rest_rot: np.ndarray = None  # type: ignore[assignment]
    rest_scale: np.ndarray = None  # type: ignore[assignment]
    base: np.ndarray = None  # type: ignore[assignment]
    unit: float = 1.0
    _index: dict = field(default=None, init=False, repr=False, compare=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        j = len(names)
        if j == 0:
            raise SkeletonError("a skeleton needs at least one joint")
        if j > limits.MAX_JOINTS:
            raise SkeletonError(f"{j} joints is over the limit of {limits.MAX_JOINTS} (docs/reliability.md)")
        if len(set(names)) != j:
            dup = sorted({n for n in names if names.count(n) > 1})
            raise SkeletonError(f"joint names must be unique, repeated: {dup}")
        parents = np.asarray(self.parents)
        if parents.shape != (j,) or not np.issubdtype(parents.dtype, np.integer):
            raise SkeletonError(f"parents must be ({j},) integers, got {parents.shape} {parents.dtype}")
        parents = parents.astype(np.int64)
        bad = [i for i in range(j) if not (-1 <= parents[i] < i)]
        if bad:
            raise SkeletonError(
                f"parents[i] must be -1 or < i (topological order); bad joints: "
                f"{[(names[i], int(parents[i])) for i in bad[:5]]}"
            )
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if offsets.shape != (j, 3):
            raise SkeletonError(f"offsets must be ({j}, 3), got {offsets.shape}")
        rest_rot = rot.q_identity((j,)) if self.rest_rot is None else np.asarray(self.rest_rot, np.float64)
        if rest_rot.shape != (j, 4):
            raise SkeletonError(f"rest_rot must be ({j}, 4), got {rest_rot.shape}")
        rest_scale = np.ones((j, 3)) if self.rest_scale is None else np.asarray(self.rest_scale, np.float64)
        if rest_scale.shape != (j, 3):
            raise SkeletonError(f"rest_scale must be ({j}, 3), got {rest_scale.shape}")
        base = np.eye(4) if self.base is None else np.asarray(self.base, np.float64)
        if base.shape != (4, 4):
            raise SkeletonError(f"base must be (4, 4), got {base.shape}")
        for nm, a in (("offsets", offsets), ("rest_rot", rest_rot), ("rest_scale", rest_scale), ("base", base)):
            if not np.all(np.isfinite(a)):
                raise SkeletonError(f"{nm} contains NaN or inf")
        zero_q = np.flatnonzero(np.linalg.norm(rest_rot, axis=1) < 1e-6)
        if zero_q.size:
            raise SkeletonError(f"rest_rot of joints {[names[i] for i in zero_q[:5]]} is a zero quaternion "
                                f"(not a rotation)")
        zero_s = np.flatnonzero(np.any(np.abs(rest_scale) < 1e-12, axis=1))
        if zero_s.size:
            raise SkeletonError(f"rest_scale of joints {[names[i] for i in zero_s[:5]]} has a zero component "
                                f"(a degenerate joint)")
        if not (np.isfinite(self.unit) and self.unit > 0):
            raise SkeletonError(f"unit must be a positive number, got {self.unit}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _frozen(parents))
        object.__setattr__(self, "offsets", _frozen(offsets))
        object.__setattr__(self, "rest_rot", _frozen(rot.q_normalize(rest_rot)))
        object.__setattr__(self, "rest_scale", _frozen(rest_scale))
        object.__setattr__(self, "base", _frozen(base))
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    # ------------------------------------------------------------------ structure
    @property
    def num_joints(self) -> int:
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of a joint by name; raises ``SkeletonError`` naming the missing joint."""
        try:
            return self._index[name]
        except KeyError:
            raise SkeletonError(f"no joint named {name!r}; joints are {list(self.names)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._index

    @property
    def roots(self) -> list[int]:
        return [i for i in range(len(self)) if self.parents[i] < 0]

    def children(self, i: int) -> list[int]:
        return [c for c in range(len(self)) if self.parents[c] == i]

    def depth(self) -> np.ndarray:
        """Number of ancestors of each joint, (J,)."""
        d = np.zeros(len(self), dtype=np.int64)
        for i in range(len(self)):
            if self.parents[i] >= 0:
                d[i] = d[self.parents[i]] + 1
        return d

    def same_topology(self, other: "Skeleton") -> bool:
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def topology_diff(self, other: "Skeleton") -> list[str]:
        """Human-readable differences of names and hierarchy between two skeletons."""
        out = []
        mine, theirs = set(self.names), set(other.names)
        if mine - theirs:
            out.append(f"only in first: {sorted(mine - theirs)}")
        if theirs - mine:
            out.append(f"only in second: {sorted(theirs - mine)}")
        for n in sorted(mine & theirs):
            pa = self.parents[self.index(n)]
            pb = other.parents[other.index(n)]
            na = self.names[pa] if pa >= 0 else None
            nb = other.names[pb] if pb >= 0 else None
            if na != nb:
                out.append(f"{n!r}: parent {na!r} vs {nb!r}")
        if not out and self.names != other.names:
            out.append("same joints in a different order")
        return out

    def adjacency(self, self_loops: bool = True) -> np.ndarray:
        """Symmetric normalised adjacency ``D^-1/2 (A + I) D^-1/2`` from parent links
        (paper Eq. 7, DESIGN §3), (J, J) float32."""
        j = len(self)
        a = np.zeros((j, j))
        for i, p in enumerate(self.parents):
            if p >= 0:
                a[i, p] = a[p, i] = 1.0
        if self_loops:
            a += np.eye(j)
        d = a.sum(axis=1)
        dinv = np.where(d > 0, 1.0 / np.sqrt(np.maximum(d, 1e-12)), 0.0)
        return (dinv[:, None] * a * dinv[None, :]).astype(np.float32)

    # ------------------------------------------------------------------ rest pose
    def rest_global(self) -> tuple[np.ndarray, np.ndarray]:
        """Global rest positions (J, 3) and rotations (J, 4), including ``base``."""
        from motions_runtime.kinematics import fk

        pos, q = fk(self, self.rest_rot[None], self.offsets[self.roots[0]][None])
        return pos[0], q[0]

    def height(self) -> float:
        """Vertical extent (Y-up) of the rest pose's joints, in file units."""
        pos, _ = self.rest_global()
        return float(np.ptp(pos[:, 1])) if len(self) > 1 else 0.0

    def mirror_map(self) -> np.ndarray:
        """Index of each joint's left/right counterpart (itself when it has none), from
        names: ``Left``/``Right``, ``L``/``R`` and ``l_``/``r_`` prefixes and suffixes."""
        out = np.arange(len(self))
        for i, n in enumerate(self.names):
            m = mirror_name(n)
            if m is not None and m in self._index:
                out[i] = self._index[m]
        return out

    def with_offsets(self, offsets: np.ndarray) -> "Skeleton":
        return Skeleton(self.names, self.parents, offsets, self.rest_rot, self.rest_scale, self.base, self.unit)

    def to_dict(self) -> dict:
        """JSON-friendly description (for manifests)."""
        return {
            "names": list(self.names),
            "parents": [int(p) for p in self.parents],
            "offsets": self.offsets.tolist(),
            "rest_rot": self.rest_rot.tolist(),
            "rest_scale": self.rest_scale.tolist(),
            "base": self.base.tolist(),
            "unit": self.unit,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Skeleton":
        try:
            return cls(
                tuple(d["names"]),
                np.asarray(d["parents"], dtype=np.int64),
                np.asarray(d["offsets"]),
                np.asarray(d["rest_rot"]) if d.get("rest_rot") is not None else None,
                np.asarray(d["rest_scale"]) if d.get("rest_scale") is not None else None,
                np.asarray(d["base"]) if d.get("base") is not None else None,
                float(d.get("unit", 1.0)),
            )
        except KeyError as e:
            raise SkeletonError(f"skeleton description lacks field {e}") from None


def mirror_name(name: str) -> str | None:
    """The left/right counterpart of a joint name, or None when the name has no side.

    Handles ``Left``/``Right`` anywhere (case kept), prefixes ``L``/``R``/``l_``/``r_``/
    ``L_``, suffixes ``_L``/``_R``/``.L``/``.R``/``_l``/``_r`` and ``l``/``r`` before an upper
    case letter (``lHand``)."""
    for pat, a, b in (("Left", "Left", "Right"), ("Right", "Right", "Left"),
                      ("left", "left", "right"), ("right", "right", "left"),
                      ("LEFT", "LEFT", "RIGHT"), ("RIGHT", "RIGHT", "LEFT")):
        if pat in name:
            return name.replace(a, b, 1)
    m = re.match(r"^([LRlr])([_.\- ])(.*)$", name)
    if m:
        s = {"L": "R", "R": "L", "l": "r", "r": "l"}[m.group(1)]
        return s + m.group(2) + m.group(3)
    m = re.match(r"^(.*)([_.\- ])([LRlr])$", name)
    if m:
        s = {"L": "R", "R": "L", "l": "r", "r": "l"}[m.group(3)]
        return m.group(1) + m.group(2) + s
    m = re.match(r"^(.*?)([_.\- ])([LRlr])([_.\- ].*)$", name)
    if m:
        s = {"L": "R", "R": "L", "l": "r", "r": "l"}[m.group(3)]
        return m.group(1) + m.group(2) + s + m.group(4)
    m = re.match(r"^([LRlr])([A-Z].*)$", name)
    if m:
        s = {"L": "R", "R": "L", "l": "r", "r": "l"}[m.group(1)]
        return s + m.group(2)
    return None


def side_of_name(name: str) -> int:
    """+1 for a left joint, -1 for a right joint, 0 when the name has no side."""
    m = mirror_name(name)
    if m is None:
        return 0
    low = name.lower()
    if "left" in low:
        return 1
    if "right" in low:
        return -1
    if re.search(r"^l[_.\- ]|[_.\- ]l$|[_.\- ]l[_.\- ]", low) or re.match(r"^[lL][A-Z]", name):
        return 1
    return -1
