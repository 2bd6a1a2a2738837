"""Loops made in the sampler: circular denoising, numpy only.

A clip that loops must have its last frame flow into its first. Cross-fading the ends
afterwards smears the motion; instead the sampler makes the clip circular while it
denoises. ``circular(denoise, frames)`` wraps the denoise callable of
``diffusion.sample``: before every call the noisy clip is rolled along the frame axis by a
shift, and the prediction is rolled back. The QnA denoiser sees a window of about 17
frames around each frame, and after the roll the seam (last frame -> first frame) lies
inside the clip, so the frames on both sides of it are denoised with each other as
context; which frames lie at the (rolled) ends changes from step to step, so no place of
the clip is always at an edge. The shifts follow the golden-ratio sequence
``round(F * frac(t * phi))`` of the timestep ``t`` (deterministic, no random numbers
drawn, spread evenly over the clip), and the last step (``t = 0``) puts the seam in the
middle (shift F / 2).

The features are per-frame rotations plus the root's per-frame displacement and height, so
rolling them is exact: the root's velocity is continuous across the seam like everywhere
else, and frame 0's displacement (which ``features.features_to_motion`` ignores) becomes
the displacement from the last frame back to the first. ``close_loop`` appends frame 0
again at the end so that engines, which play a clip from its first to its last key, get
the seam step as an ordinary step (with root motion, the closing frame is displaced by
that step).

Where to cut the circle. A circle has no first frame: the sampler's clip starts wherever
the last roll left it, and foot planting (``footplant.finish_clip``) works on the loop
played three times, so any n consecutive frames of its middle make the loop. The seam
should not be the one step of the clip where the motion jerks: ``smoothest_start`` picks
the window whose seam (``seam_ratios``: the pose step and the velocity change there, each
over the window's own mean) is smallest. The figures are the loop-seam metric's
(``motions_training.metrics.loop_seam``), computed by the same function.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from motions_runtime.errors import MotionsError
from motions_runtime.features import character_length
from motions_runtime.motion import Motion

__all__ = ["GOLDEN", "loop_shift", "circular", "close_loop", "loop_poses", "jump_ratio", "seam_ratios", "seam_costs", "smoothest_start"]

GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0

Denoise = Callable[[np.ndarray, int], np.ndarray]


def loop_shift(t: int, frames: int) -> int:
    """The roll (frames, in [0, frames)) used at timestep ``t``: ``frames // 2`` at t = 0,
    else ``round(frames * frac(t * GOLDEN)) % frames``."""
    if frames < 1:
        raise MotionsError(f"frames must be >= 1, got {frames}")
    if t <= 0:
        return frames // 2
    return int(round(frames * ((t * GOLDEN) % 1.0))) % frames


def circular(denoise: Denoise, frames: int, axis: int = 1) -> Denoise:
    """``denoise`` made circular in time: ``x`` rolled by ``loop_shift(t)`` along ``axis``
    before the call, the prediction rolled back (module docstring)."""

    def wrapped(x_t: np.ndarray, t: int) -> np.ndarray:
        if x_t.shape[axis] != frames:
            raise MotionsError(f"the loop was set up for {frames} frames, the sampler passed {x_t.shape[axis]}")
        k = loop_shift(int(t), frames)
        if k == 0:
            return denoise(x_t, t)
        out = denoise(np.roll(x_t, -k, axis=axis), t)
        return np.roll(out, k, axis=axis)

    return wrapped


def close_loop(feats: np.ndarray) -> np.ndarray:
    """Features (..., F, D) -> (..., F + 1, D) with frame 0 appended: decoding them
    (``features_to_motion``) gives a clip whose last frame is its first, moved on by the
    seam's root displacement."""
    feats = np.asarray(feats)
    return np.concatenate([feats, feats[..., :1, :]], axis=-2)


def loop_poses(motion: Motion, positions: np.ndarray | None = None) -> np.ndarray:
    """The poses a loop seam is measured on: (F, J', 3) world positions of joint 0 and the
    joints below it (other roots, such as the detached IK targets of the 0 A.D. rigs, do not
    move with the character), in character lengths, with joint 0's horizontal position
    taken out (so a clip with root motion can loop). ``positions``: the clip's (F, J, 3)
    world positions if already computed."""
    parents = motion.skeleton.parents
    tree = [0]
    for j in range(1, len(parents)):
        if parents[j] >= 0 and parents[j] in tree:
            tree.append(j)
    pos = (motion.positions() if positions is None else positions)[:, tree] / character_length(motion.skeleton)
    pos[..., 0] -= pos[:, :1, 0]
    pos[..., 2] -= pos[:, :1, 2]
    return pos


def jump_ratio(a: float, b: float) -> float:
    """A jump ``a`` over a mean change ``b``: inf when nothing changes but the jump, 0 when
    neither does."""
    return float(a / b) if b > 1e-12 else (0.0 if a <= 1e-12 else float("inf"))


def seam_ratios(pos: np.ndarray) -> dict[str, float]:
    """The seam of ``pos`` (F, J, 3) played as a loop (frame F-1 -> frame 0), F >= 4.

    With the steps ``u_f = p_{f+1} - p_f`` (``u_{F-1} = p_0 - p_{F-1}`` the seam):
    ``pose_jump`` = mean over joints of ``|u_{F-1}|``, ``mean_step`` the same over the F - 1
    steps inside, ``pose_ratio`` their ratio; ``velocity_jump`` = mean over joints of the
    two velocity changes at the seam (``|u_{F-1} - u_{F-2}|``, ``|u_0 - u_{F-1}|``),
    averaged, ``mean_velocity_change`` the mean ``|u_{f+1} - u_f|`` inside (f = 0 .. F-3),
    ``velocity_ratio`` their ratio. Ratios are inf when nothing moves but the seam jumps."""
    pos = np.asarray(pos, np.float64)
    if pos.ndim != 3 or pos.shape[0] < 4:
        raise MotionsError(f"a loop needs (F >= 4, J, 3) poses, got {pos.shape}")
    u = np.roll(pos, -1, axis=0) - pos  # (F, J, 3)
    step = np.linalg.norm(u, axis=-1).mean(axis=1)  # (F,)
    acc = np.linalg.norm(np.roll(u, -1, axis=0) - u, axis=-1).mean(axis=1)  # acc[f] = |u[f+1] - u[f]|
    pose_jump, mean_step = float(step[-1]), float(step[:-1].mean())
    vel_jump, mean_vel = float(0.5 * (acc[-2] + acc[-1])), float(acc[:-2].mean())
    return {"pose_jump": pose_jump, "mean_step": mean_step, "pose_ratio": jump_ratio(pose_jump, mean_step),
            "velocity_jump": vel_jump, "mean_velocity_change": mean_vel, "velocity_ratio": jump_ratio(vel_jump, mean_vel)}


def seam_costs(pos: np.ndarray, n: int) -> np.ndarray:
    """The seam of every loop of ``n`` frames in ``pos`` (>= 2n - 1 frames, J, 3): poses of
    the loop played repeatedly (``loop_poses`` of a tiled clip). Entry ``c`` (n,) is
    max(pose ratio, velocity ratio) of ``seam_ratios(pos[c : c + n])``, computed for all
    windows at once (O(n J))."""
    pos = np.asarray(pos, np.float64)
    if n < 4 or pos.ndim != 3 or pos.shape[0] < 2 * n - 1:
        raise MotionsError(f"need (>= {2 * n - 1}, J, 3) poses to cut a loop of n >= 4 frames, got n = {n}, "
                           f"poses {pos.shape}")
    pos = pos[: 2 * n - 1]
    u = np.diff(pos, axis=0)  # (2n-2, J, 3): u[f] = p[f+1] - p[f]
    step = np.linalg.norm(u, axis=-1).mean(axis=1)  # (2n-2,)
    acc = np.linalg.norm(np.diff(u, axis=0), axis=-1).mean(axis=1)  # (2n-3,): |u[f+1] - u[f]|
    c = np.arange(n)
    seam = pos[c] - pos[c + n - 1]  # (n, J, 3): the closing step of each window
    cs = np.concatenate([[0.0], np.cumsum(step)])
    ca = np.concatenate([[0.0], np.cumsum(acc)])
    mean_step = (cs[c + n - 1] - cs[c]) / (n - 1)  # steps c .. c+n-2 inside the window
    mean_vel = (ca[c + n - 2] - ca[c]) / (n - 2)  # velocity changes c .. c+n-3 inside it
    before = np.linalg.norm(seam - u[c + n - 2], axis=-1).mean(axis=1)  # |u_{F-1} - u_{F-2}|
    after = np.linalg.norm(u[c] - seam, axis=-1).mean(axis=1)  # |u_0 - u_{F-1}|
    ratio = np.vectorize(jump_ratio)
    return np.maximum(ratio(np.linalg.norm(seam, axis=-1).mean(axis=1), mean_step),
                      ratio(0.5 * (before + after), mean_vel))


def smoothest_start(pos: np.ndarray, n: int) -> int:
    """Where to cut a loop of ``n`` frames out of ``pos`` (``seam_costs``' input): the offset
    ``c`` in [0, n) whose window ``pos[c : c + n]``, played as a loop, has the smallest seam
    (``seam_costs``). Ties (to rounding) go to the smallest offset."""
    costs = seam_costs(pos, n)
    best = float(costs.min())
    return int(np.flatnonzero(costs <= best * (1 + 1e-9) + 1e-12)[0])  # ties: the first
