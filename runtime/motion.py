"""A motion clip: local joint rotations and root translation over time (DESIGN §2)."""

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
    """

    skeleton: Skeleton
    local_rot: np.ndarray
    root_pos: np.ndarray
    fps: float
    name: str = ""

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
        object.__setattr__(self, "local_rot", _frozen(rot.q_normalize(q)))
        object.__setattr__(self, "root_pos", _frozen(p.copy()))  # never freeze the caller's array
        object.__setattr__(self, "fps", float(self.fps))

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
        d = dict(skeleton=self.skeleton, local_rot=self.local_rot, root_pos=self.root_pos, fps=self.fps, name=self.name)
        d.update(kw)
        return Motion(**d)

    def fk(self, world: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Global positions (F, J, 3) and rotations (F, J, 4)."""
        return fk(self.skeleton, self.local_rot, self.root_pos, world=world)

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
        """Interpolate the clip at ``times`` (seconds, clamped to the clip)."""
        src = np.clip(np.asarray(times, np.float64) * self.fps, 0, self.num_frames - 1)
        i0 = np.floor(src).astype(np.int64)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = src - i0
        q = rot.q_slerp(self.local_rot[i0], self.local_rot[i1], w[:, None, None])
        p = self.root_pos[i0] * (1 - w[:, None]) + self.root_pos[i1] * w[:, None]
        return self.replace(local_rot=q, root_pos=p, fps=fps if fps is not None else self.fps)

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
        return self.replace(local_rot=self.local_rot[start:stop], root_pos=self.root_pos[start:stop])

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
        the rest pose."""
        sk = self.skeleton
        m = sk.mirror_map()
        rest = sk.rest_rot
        # deviation from rest in the joint's local frame, mirrored (x -> -x flips y and z
        # components of the rotation axis), then re-applied on the mirrored joint's rest.
        dev = rot.q_mul(rot.q_conj(rest[None]), self.local_rot)
        dev = dev * np.array([1.0, -1.0, -1.0, 1.0])
        q = rot.q_mul(rest[m][None], dev[:, m])
        p = self.root_pos * np.array([-1.0, 1.0, 1.0])
        return self.replace(local_rot=q, root_pos=p)
