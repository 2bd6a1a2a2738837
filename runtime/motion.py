"""A motion clip: local joint rotations, the root translation and, where the source
animates them, the translations of other joints, over time (DESIGN §2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motions_runtime import limits
from motions_runtime import rotations as rot
from motions_runtime.errors import SkeletonError
from motions_runtime.kinematics import fk
from motions_runtime.skeleton import Skeleton, _frozen


@dataclass(frozen=True, eq=False)
class Motion:
    """One clip on one skeleton.

    Attributes:
        skeleton: the ``Skeleton`` it animates.
        local_rot: (F, J, 4) local rotations, xyzw, as in the file (they include the rest
            rotation: a frame equal to ``skeleton.rest_rot`` is the rest pose).
        root_pos: (F, 3) local translation of joint 0, in the skeleton's units.
        fps: frames per second (> 0).
        name: the clip's name (the glTF animation name, the file stem, ...).
        translated: indices (sorted, distinct, in ``1 .. J-1``) of the joints other than
            joint 0 whose local translation the clip animates (0 A.D. pelvis, leg and ear
            bones, the wolf's extra roots, BVH joints with position channels); ``()`` for
            most clips: every other joint keeps its rest offset.
        joint_pos: (F, len(translated), 3) local translation of those joints, in the
            skeleton's units and in the same space as ``skeleton.offsets`` (the parent's
            frame; for an extra root, the roots' space like ``root_pos``). ``None`` when
            ``translated`` is empty.
    """

    skeleton: Skeleton
    local_rot: np.ndarray
    root_pos: np.ndarray
    fps: float
    name: str = ""
    translated: tuple[int, ...] = ()
    joint_pos: np.ndarray | None = None

    def __post_init__(self) -> None:
        j = self.skeleton.num_joints
        q = np.asarray(self.local_rot, dtype=np.float64)
        if q.ndim != 3 or q.shape[1:] != (j, 4):
            raise SkeletonError(f"local_rot must be (F, {j}, 4), got {q.shape}")
        f = q.shape[0]
        if f < 1:
            raise SkeletonError("a motion needs at least one frame")
        p = np.asarray(self.root_pos, dtype=np.float64)
        if p.shape != (f, 3):
            raise SkeletonError(f"root_pos must be ({f}, 3), got {p.shape}")
        if not np.all(np.isfinite(q)):
            raise SkeletonError("local_rot contains NaN or inf")
        if not np.all(np.isfinite(p)):
            raise SkeletonError("root_pos contains NaN or inf")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise SkeletonError(f"fps must be a positive number, got {self.fps}")
        tr = tuple(int(i) for i in self.translated)
        if list(tr) != sorted(set(tr)) or any(not 1 <= i < j for i in tr):
            raise SkeletonError(f"translated must be sorted distinct joint indices in 1..{j - 1}, got {tr}")
        jp = None
        if tr:
            if self.joint_pos is None:
                raise SkeletonError(f"translated names {len(tr)} joints but joint_pos is None")
            jp = np.asarray(self.joint_pos, dtype=np.float64)
            if jp.shape != (f, len(tr), 3):
                raise SkeletonError(f"joint_pos must be ({f}, {len(tr)}, 3), got {jp.shape}")
            if not np.all(np.isfinite(jp)):
                raise SkeletonError("joint_pos contains NaN or inf")
            jp = _frozen(jp.copy())
        elif self.joint_pos is not None and np.asarray(self.joint_pos).size:
            raise SkeletonError(f"joint_pos {np.asarray(self.joint_pos).shape} given without translated joints")
        object.__setattr__(self, "local_rot", _frozen(rot.q_normalize(q)))
        object.__setattr__(self, "root_pos", _frozen(p.copy()))  # never freeze the caller's array
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "translated", tr)
        object.__setattr__(self, "joint_pos", jp)

    # ------------------------------------------------------------------ basics
    @property
    def num_frames(self) -> int:
        return self.local_rot.shape[0]

    def __len__(self) -> int:
        return self.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame: (F - 1) / fps."""
        return (self.num_frames - 1) / self.fps

    def replace(self, **kw) -> "Motion":
        d = dict(skeleton=self.skeleton, local_rot=self.local_rot, root_pos=self.root_pos, fps=self.fps, name=self.name,
                 translated=self.translated, joint_pos=self.joint_pos)
        d.update(kw)
        return Motion(**d)

    def local_translations(self) -> np.ndarray:
        """(F, J, 3) local translation of every joint: ``root_pos`` for joint 0,
        ``joint_pos`` for the ``translated`` joints, the rest offset for the others."""
        out = np.array(np.broadcast_to(self.skeleton.offsets, (self.num_frames,) + self.skeleton.offsets.shape))
        out[:, 0] = self.root_pos
        if self.translated:
            out[:, list(self.translated)] = self.joint_pos
        return out

    def without_joint_translations(self) -> "Motion":
        """The clip with every joint but 0 at its rest offset (today's ``Motion``)."""
        return self.replace(translated=(), joint_pos=None) if self.translated else self

    def fk(self, world: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Global positions (F, J, 3) and rotations (F, J, 4) (the animated joint
        translations included)."""
        local_pos = self.local_translations() if self.translated else None
        return fk(self.skeleton, self.local_rot, self.root_pos, world=world, local_pos=local_pos)

    def positions(self, world: bool = True) -> np.ndarray:
        return self.fk(world)[0]

    # ------------------------------------------------------------------ time
    def resample(self, fps: float) -> "Motion":
        """The same clip sampled at ``fps``: slerp for rotations, linear for the root.
        The duration is kept (the last output frame is at or before the last input)."""
        if not (np.isfinite(fps) and fps > 0):
            raise SkeletonError(f"fps must be positive, got {fps}")
        if abs(fps - self.fps) < 1e-9:
            return self
        n = self.duration * fps + 1
        self._check_length(n, f"resampled to {fps:g} fps")
        return self.sample_at(np.arange(int(np.floor(n - 1 + 1e-6)) + 1) / fps, fps)

    def _check_length(self, frames: float, what: str) -> None:
        """``SkeletonError`` before allocating a clip of ``frames`` frames over the limits
        of ``motions_runtime.limits`` (MAX_FRAMES, MAX_FRAME_VALUES)."""
        j = self.skeleton.num_joints
        if not (frames <= limits.MAX_FRAMES and frames * j <= limits.MAX_FRAME_VALUES):
            raise SkeletonError(f"the clip {what} would have {frames:.4g} frames x {j} joints, over the limit of "
                                f"{limits.MAX_FRAMES} frames and {limits.MAX_FRAME_VALUES} frame-joints "
                                f"(docs/reliability.md)")

    def sample_at(self, times: np.ndarray, fps: float | None = None) -> "Motion":
        """Interpolate the clip at ``times`` (seconds, clamped to the clip): slerp for
        rotations, linear for the root and the joint translations."""
        src = np.clip(np.asarray(times, np.float64) * self.fps, 0, self.num_frames - 1)
        i0 = np.floor(src).astype(np.int64)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = src - i0
        q = rot.q_slerp(self.local_rot[i0], self.local_rot[i1], w[:, None, None])
        p = self.root_pos[i0] * (1 - w[:, None]) + self.root_pos[i1] * w[:, None]
        jp = None
        if self.translated:
            jp = self.joint_pos[i0] * (1 - w[:, None, None]) + self.joint_pos[i1] * w[:, None, None]
        return self.replace(local_rot=q, root_pos=p, joint_pos=jp, fps=fps if fps is not None else self.fps)

    def time_scaled(self, factor: float) -> "Motion":
        """Play ``factor`` times slower (factor > 1 lengthens the clip), same fps."""
        if factor <= 0:
            raise SkeletonError(f"time scale must be positive, got {factor}")
        self._check_length((self.num_frames - 1) * factor + 1, f"time-scaled by {factor:g}")
        n = max(1, int(round((self.num_frames - 1) * factor)) + 1)
        t = np.arange(n) / factor / self.fps
        return self.sample_at(t)

    def slice(self, start: int, stop: int | None = None) -> "Motion":
        stop = self.num_frames if stop is None else stop
        if not (0 <= start < stop <= self.num_frames):
            raise SkeletonError(f"bad frame range [{start}, {stop}) for a clip of {self.num_frames} frames")
        jp = self.joint_pos[start:stop] if self.translated else None
        return self.replace(local_rot=self.local_rot[start:stop], root_pos=self.root_pos[start:stop], joint_pos=jp)

    def windows(self, length: int, stride: int) -> list["Motion"]:
        """Overlapping windows of ``length`` frames every ``stride`` frames (clips shorter
        than ``length`` give no window)."""
        if length < 1 or stride < 1:
            raise SkeletonError("window length and stride must be >= 1")
        return [self.slice(s, s + length) for s in range(0, self.num_frames - length + 1, stride)]

    # ------------------------------------------------------------------ space
    def mirrored(self) -> "Motion":
        """Left/right mirror about the skeleton's X = 0 plane (the YZ plane of the root's
        parent space), swapping joints by name (``Skeleton.mirror_map``).

        Exact for skeletons whose rest pose is itself mirror-symmetric with identity rest
        rotations (BVH, the canonical skeleton); for others it mirrors the deviation from
        the rest pose. An animated joint translation is mirrored the same way: its
        deviation from the rest offset, x negated, is put on the mirrored joint's rest
        offset (so ``translated`` becomes the mirror image of the set)."""
        sk = self.skeleton
        m = sk.mirror_map()
        rest = sk.rest_rot
        # deviation from rest in the joint's local frame, mirrored (x -> -x flips y and z
        # components of the rotation axis), then re-applied on the mirrored joint's rest.
        dev = rot.q_mul(rot.q_conj(rest[None]), self.local_rot)
        dev = dev * np.array([1.0, -1.0, -1.0, 1.0])
        q = rot.q_mul(rest[m][None], dev[:, m])
        p = self.root_pos * np.array([-1.0, 1.0, 1.0])
        if not self.translated:
            return self.replace(local_rot=q, root_pos=p)
        flip = np.array([-1.0, 1.0, 1.0])
        src = np.asarray(self.translated)
        dst = m[src]
        order = np.argsort(dst)
        dev = (self.joint_pos - sk.offsets[src][None]) * flip                 # (F, K, 3)
        jp = sk.offsets[dst][None] + dev
        return self.replace(local_rot=q, root_pos=p, translated=tuple(int(i) for i in dst[order]),
                            joint_pos=jp[:, order])
