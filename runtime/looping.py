"""Loops made in the sampler (issue 15): circular denoising, numpy only.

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
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from motions_runtime.errors import MotionsError

__all__ = ["GOLDEN", "loop_shift", "circular", "close_loop"]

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
