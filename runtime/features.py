"""Network features of a motion and their normalisation (DESIGN §2 "Network features").

A frame's feature vector is, in this order (:class:`FeatureLayout`):

- ``rot``  (J * 6): per joint the 6-D rotation (Zhou et al. 2019; ``rotations.q_to_r6``) of
  its **local** rotation, as stored in ``Motion.local_rot`` (rest rotation included).
  Joint 0's local rotation is its rotation relative to ``skeleton.base`` (the global
  rotation when the base is the identity); it is kept local, like every other joint.
- ``root`` (3): ``vx, vz, y`` -- the per-frame horizontal displacement (x, z) of joint 0
  and its height y, in world space (``skeleton.base`` applied; Y-up, DESIGN §2), divided
  by a character length (:func:`character_length`) so every character's root lives on
  one scale whatever its file units. Frame ``f > 0`` holds ``p[f] - p[f-1]``; frame 0
  holds a copy of frame 1's displacement (0 for a one-frame clip) so that the channel has
  no artificial zero; :func:`features_to_motion` ignores frame 0's displacement.
- ``trans`` (3 * K, only when the layout has ``translated`` joints): per animated joint
  other than 0 (``Motion.translated``), its local translation divided by the character
  length: in its parent's frame for a joint with a parent, and relative to joint 0
  (``t_j - root_pos``, the roots' space) for an extra root, so that an extra root that
  travels with the body is not a world position. Layouts without ``translated`` (every
  bundle and checkpoint before it existed) have none of these channels: dim = J * 6 + 3.

Because the root is a velocity, a generated clip of any length can be re-integrated in
place or with root motion.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.errors import MotionsError, SkeletonError
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

ROOT_CHANNELS = ("vx", "vz", "y")
ROT_REPR = "r6"


@dataclass(frozen=True)
class FeatureLayout:
    """Where each quantity lives in a frame's feature vector.

    Attributes:
        num_joints: J.
        root_channels: names of the root channels (only ``("vx", "vz", "y")`` exists).
        rot_repr: rotation representation (only ``"r6"`` exists).
        translated: joints (sorted, distinct, in ``1 .. J-1``) whose local translation has
            3 channels each after the root channels (module docstring); ``()`` by default.
    """

    num_joints: int
    root_channels: tuple[str, ...] = ROOT_CHANNELS
    rot_repr: str = ROT_REPR
    translated: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "root_channels", tuple(self.root_channels))
        try:
            tr = tuple(int(i) for i in self.translated)
        except (TypeError, ValueError):
            raise MotionsError(f"feature layout: translated must be joint indices, got {self.translated!r}") from None
        j = self.num_joints if isinstance(self.num_joints, (int, np.integer)) else 0
        if list(tr) != sorted(set(tr)) or any(not 1 <= i < j for i in tr):
            raise MotionsError(f"feature layout: translated must be sorted distinct joint indices in 1..{j - 1}, "
                               f"got {tr}")
        object.__setattr__(self, "translated", tr)
        if isinstance(self.num_joints, bool) or not isinstance(self.num_joints, (int, np.integer)) or self.num_joints < 1:
            raise MotionsError(f"feature layout: num_joints must be a positive integer, got {self.num_joints!r}")
        object.__setattr__(self, "num_joints", int(self.num_joints))
        if self.root_channels != ROOT_CHANNELS:
            raise MotionsError(f"feature layout: root_channels must be {ROOT_CHANNELS}, got {self.root_channels}")
        if self.rot_repr != ROT_REPR:
            raise MotionsError(f"feature layout: rot_repr must be {ROT_REPR!r}, got {self.rot_repr!r}")

    @classmethod
    def for_motion(cls, motion: Motion) -> "FeatureLayout":
        """The layout that holds every channel ``motion`` animates (its ``translated`` joints)."""
        return cls(motion.skeleton.num_joints, translated=motion.translated)

    @property
    def dim(self) -> int:
        """Channels per frame: J * 6 + 3 + 3 * len(translated)."""
        return self.num_joints * 6 + len(self.root_channels) + 3 * len(self.translated)

    @property
    def rot(self) -> slice:
        """The J * 6 rotation channels (joint j at ``6j .. 6j+6``)."""
        return slice(0, self.num_joints * 6)

    @property
    def root(self) -> slice:
        """The root channels ``vx, vz, y``."""
        start = self.num_joints * 6
        return slice(start, start + len(self.root_channels))

    @property
    def trans(self) -> slice:
        """The 3 * K joint-translation channels (``translated[k]`` at ``start + 3k .. + 3``)."""
        return slice(self.root.stop, self.dim)

    @property
    def root_net_dim(self) -> int:
        """Channels after the rotations (root + joint translations): what the root net predicts."""
        return self.dim - self.rot.stop

    def to_dict(self) -> dict:
        return {"num_joints": self.num_joints, "root_channels": list(self.root_channels),
                "rot_repr": self.rot_repr, "translated": list(self.translated), "dim": self.dim}

    @classmethod
    def from_dict(cls, d: dict) -> "FeatureLayout":
        """Inverse of :meth:`to_dict`; a dict without ``translated`` (manifests and
        checkpoints written before it existed) reads as ``()``."""
        if not isinstance(d, dict):
            raise MotionsError(f"feature layout must be a dict, got {type(d).__name__}")
        try:
            out = cls(d["num_joints"], tuple(d.get("root_channels", ROOT_CHANNELS)), d.get("rot_repr", ROT_REPR),
                      tuple(d.get("translated", ())))
        except KeyError as e:
            raise MotionsError(f"feature layout lacks field {e}") from None
        except TypeError:
            raise MotionsError(f"feature layout: bad field types in {d}") from None
        if "dim" in d and int(d["dim"]) != out.dim:
            raise MotionsError(f"feature layout: dim {d['dim']} does not match {out.num_joints} joints ({out.dim})")
        return out


def character_length(skeleton: Skeleton) -> float:
    """A character's size in file units: the largest extent (max over x, y, z of the
    max - min) of its rest-pose joint positions, ``base`` applied.

    The largest extent rather than the height, because flat creatures (the shark, a
    gliding hawk) have almost no height; for a T-posed human it is the height or the arm
    span (about equal), for a quadruped its body length.

    Raises:
        SkeletonError: all joints coincide (e.g. a one-joint skeleton).
    """
    pos, _ = skeleton.rest_global()
    ext = float(np.max(np.ptp(pos, axis=0))) if len(pos) > 1 else 0.0
    if not ext > 1e-9:
        raise SkeletonError(f"cannot measure a character length: the rest pose of {len(pos)} joint(s) has no extent")
    return ext


def helper_joints(skeleton: Skeleton) -> frozenset[int]:
    """Joints that are not bones to draw or follow: left at the world origin in the rest
    pose while their parent is more than a tenth of the character's length from it (0 A.D.
    helper bones without a rest pose, such as the horse's ``r_ear_2`` and ``tail8``), and
    the joints below such a joint that sit at the origin too."""
    pos, _ = skeleton.rest_global()
    length = character_length(skeleton)
    at_origin = np.linalg.norm(pos, axis=-1) < 1e-6 * length
    out: set[int] = set()
    for j, p in enumerate(skeleton.parents):             # parents[j] < j: one pass
        if p >= 0 and at_origin[j] and (p in out or np.linalg.norm(pos[p]) > 0.1 * length):
            out.add(j)
    return frozenset(out)


def _check_length(length_unit: float) -> float:
    length_unit = float(length_unit)
    if not (np.isfinite(length_unit) and length_unit > 0):
        raise MotionsError(f"length_unit must be a positive number, got {length_unit}")
    return length_unit


def motion_to_features(motion: Motion, length_unit: float, layout: FeatureLayout | None = None) -> np.ndarray:
    """The network features of a clip (layout in the module docstring).

    Args:
        motion: the clip (F frames, J joints).
        length_unit: a character length in file units (e.g. :func:`character_length`);
            root displacements, height and joint translations are divided by it.
        layout: which joint translations to encode: ``layout.translated`` joints take the
            motion's animated translation, or their rest offset when the motion does not
            animate them (e.g. a clip retargeted onto the character). ``None``: the
            rotation + root layout (``FeatureLayout(J)``); use
            ``FeatureLayout.for_motion(motion)`` for every channel the clip animates.
            Animated translations of joints the layout lacks are dropped (debug log).

    Returns:
        (F, layout.dim) float32 (J * 6 + 3 without translated joints).
    """
    length_unit = _check_length(length_unit)
    sk = motion.skeleton
    f, j = motion.local_rot.shape[:2]
    layout = FeatureLayout(j) if layout is None else layout
    if layout.num_joints != j:
        raise MotionsError(f"feature layout has {layout.num_joints} joints, the motion {j}")
    r6 = rot.q_to_r6(motion.local_rot).reshape(f, j * 6)
    world = motion.root_pos @ sk.base[:3, :3].T + sk.base[:3, 3]  # (F, 3), joint 0 in world
    vel = np.zeros((f, 2))
    if f > 1:
        vel[1:] = np.diff(world[:, [0, 2]], axis=0)
        vel[0] = vel[1]
    root = np.concatenate([vel, world[:, 1:2]], axis=1) / length_unit
    parts = [r6, root]
    dropped = sorted(set(motion.translated) - set(layout.translated))
    if dropped:
        log.debug("motion %r: animated translations of joints %s are not in the feature layout (dropped)",
                  motion.name, [sk.names[i] for i in dropped[:8]])
    if layout.translated:
        tr = list(layout.translated)
        t = motion.local_translations()[:, tr]                                   # (F, K, 3)
        extra_root = sk.parents[tr] < 0
        t[:, extra_root] -= motion.root_pos[:, None]                             # root-relative
        parts.append(t.reshape(f, 3 * len(tr)) / length_unit)
    return np.concatenate(parts, axis=1).astype(np.float32)


def features_to_motion(
    feats: np.ndarray,
    skeleton: Skeleton,
    fps: float,
    length_unit: float,
    *,
    start_xz: Sequence[float] = (0.0, 0.0),
    root_motion: bool = True,
    name: str = "",
    layout: FeatureLayout | None = None,
) -> Motion:
    """Invert :func:`motion_to_features`.

    6-D rotations become quaternions by Gram-Schmidt (``rotations.r6_to_q``, any 6-vector
    with non-parallel halves is valid), made hemisphere-continuous over time. The root's
    horizontal position starts at ``start_xz`` (world x, z in file units) and integrates
    the displacements of frames 1..F-1 (frame 0's is ignored); with ``root_motion=False``
    it stays at ``start_xz`` (in-place). The height is ``y * length_unit``. The world root
    is mapped back through ``skeleton.base`` to ``Motion.root_pos``. The joint translations
    of ``layout.translated`` (times ``length_unit``; an extra root's plus the decoded
    ``root_pos``) become ``Motion.translated`` / ``joint_pos``.

    Args:
        feats: (F, layout.dim) features (any float dtype).
        layout: the features' layout; ``None`` = ``FeatureLayout(skeleton.num_joints)``
            (J * 6 + 3 channels, no joint translations).

    Returns:
        a ``Motion`` of F frames at ``fps``.
    """
    length_unit = _check_length(length_unit)
    layout = FeatureLayout(skeleton.num_joints) if layout is None else layout
    if layout.num_joints != skeleton.num_joints:
        raise MotionsError(f"feature layout has {layout.num_joints} joints, the skeleton {skeleton.num_joints}")
    x = np.asarray(feats, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != layout.dim or x.shape[0] < 1:
        raise MotionsError(f"features must be (F, {layout.dim}) for {skeleton.num_joints} joints"
                           f"{f' and {len(layout.translated)} translated' if layout.translated else ''}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise MotionsError("features contain NaN or inf")
    start = np.asarray(start_xz, dtype=np.float64)
    if start.shape != (2,):
        raise MotionsError(f"start_xz must be two numbers (x, z), got shape {start.shape}")
    f = x.shape[0]
    q = rot.r6_to_q(x[:, layout.rot].reshape(f, layout.num_joints, 6))
    q = rot.q_continuous(q, axis=0)
    root = x[:, layout.root] * length_unit
    xz = np.broadcast_to(start, (f, 2)).copy()
    if root_motion and f > 1:
        xz[1:] += np.cumsum(root[1:, :2], axis=0)
    world = np.stack([xz[:, 0], root[:, 2], xz[:, 1]], axis=1)
    base = skeleton.base
    try:
        local = np.linalg.solve(base[:3, :3], (world - base[:3, 3]).T).T
    except np.linalg.LinAlgError:
        raise SkeletonError("skeleton.base is singular: cannot map the root back to its local space") from None
    if not layout.translated:
        return Motion(skeleton, q, local, fps, name)
    tr = list(layout.translated)
    t = x[:, layout.trans].reshape(f, len(tr), 3) * length_unit
    extra_root = skeleton.parents[tr] < 0
    t[:, extra_root] += local[:, None]
    return Motion(skeleton, q, local, fps, name, layout.translated, t)


@dataclass(frozen=True, eq=False)
class NormStats:
    """Per-channel mean and standard deviation of training features (DESIGN §2); they
    travel in the manifest.

    Attributes:
        mean: (dim,) float64.
        std: (dim,) float64, every entry >= the floor used by :meth:`fit` (> 0).
    """

    mean: np.ndarray
    std: np.ndarray

    #: Default std floor of :meth:`fit`. Features are O(1) (6-D components in [-1, 1],
    #: root channels in character lengths per frame), so a channel whose std is below
    #: 1e-3 is constant for our purposes: flooring it keeps normalise from dividing by
    #: ~0 (a constant channel maps to 0, and its small wobble in another clip stays small)
    #: and keeps denormalise from amplifying noise on it.
    STD_FLOOR = 1e-3

    def __post_init__(self) -> None:
        m = np.asarray(self.mean, dtype=np.float64)
        s = np.asarray(self.std, dtype=np.float64)
        if m.ndim != 1 or s.shape != m.shape or m.size < 1:
            raise MotionsError(f"norm stats: mean and std must be equal-length 1-D arrays, got {m.shape} and {s.shape}")
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(s))):
            raise MotionsError("norm stats contain NaN or inf")
        if np.any(s <= 0):
            raise MotionsError(f"norm stats: std must be positive, smallest is {s.min()}")
        for name, a in (("mean", m), ("std", s)):
            a = np.ascontiguousarray(a)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def dim(self) -> int:
        return int(self.mean.size)

    @classmethod
    def fit(cls, features_list: Iterable[np.ndarray], eps: float = STD_FLOOR) -> "NormStats":
        """Mean and std over all frames of all clips, (F_i, dim) each; std is floored at
        ``eps`` (see ``STD_FLOOR``)."""
        arrs = [np.asarray(a, dtype=np.float64) for a in features_list]
        if not arrs:
            raise MotionsError("norm stats: no feature arrays to fit")
        dims = {a.shape[1] if a.ndim == 2 else None for a in arrs}
        if len(dims) != 1 or None in dims:
            raise MotionsError(f"norm stats: every array must be (F, dim) with one dim, got {[a.shape for a in arrs]}")
        if not eps > 0:
            raise MotionsError(f"norm stats: the std floor must be positive, got {eps}")
        x = np.concatenate(arrs, axis=0)
        if x.shape[0] < 1:
            raise MotionsError("norm stats: no frames to fit")
        if not np.all(np.isfinite(x)):
            raise MotionsError("norm stats: features contain NaN or inf")
        return cls(x.mean(axis=0), np.maximum(x.std(axis=0), eps))

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        if x.ndim < 1 or x.shape[-1] != self.dim:
            raise MotionsError(f"features must end in {self.dim} channels, got shape {x.shape}")
        return x

    def normalize(self, feats: np.ndarray) -> np.ndarray:
        """(x - mean) / std over the last axis, (..., dim) -> float32."""
        x = self._check(feats)
        return ((x - self.mean) / self.std).astype(np.float32)

    def denormalize(self, feats: np.ndarray) -> np.ndarray:
        """x * std + mean over the last axis, (..., dim) -> float32."""
        x = self._check(feats)
        return (x * self.std + self.mean).astype(np.float32)

    def to_dict(self) -> dict:
        """JSON-safe: plain lists of floats (exact round trip through ``json``)."""
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d: dict) -> "NormStats":
        try:
            return cls(np.asarray(d["mean"], dtype=np.float64), np.asarray(d["std"], dtype=np.float64))
        except KeyError as e:
            raise MotionsError(f"norm stats lack field {e}") from None
