"""Loops made in the sampler and the loop-seam metric."""

from __future__ import annotations

import numpy as np
import pytest

from motions_runtime import diffusion as dif
from motions_runtime import rotations as rot
from motions_runtime.footplant import finish_clip
from motions_runtime.looping import (circular, close_loop, loop_poses, loop_shift, seam_costs, seam_ratios,
                                    smoothest_start)
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton
from motions_training.metrics import loop_seam
from synthetic import synthetic_walk


def _spinner(angles: np.ndarray) -> Motion:
    """A root turning about +Y by ``angles`` (F,) with one child one unit away."""
    sk = Skeleton(("root", "arm"), np.array([-1, 0]), np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    q = np.tile(rot.q_identity((1, 2)), (len(angles), 1, 1))
    q[:, 0] = rot.axis_angle_q(np.array([0.0, 1.0, 0.0]), angles)
    return Motion(sk, q, np.zeros((len(angles), 3)), 30.0)


def test_seam_full_turn_is_a_perfect_loop():
    f = 40
    m = _spinner(2 * np.pi * np.arange(f) / f)
    s = loop_seam(m)
    assert s["pose_ratio"] == pytest.approx(1.0, abs=1e-9)
    assert s["velocity_ratio"] == pytest.approx(1.0, abs=1e-9)


def test_seam_part_turn_known_answer():
    f, d = 30, 0.02
    s = loop_seam(_spinner(d * np.arange(f)))
    # chords of a unit circle: the seam spans (F-1) steps of angle d
    assert s["pose_ratio"] == pytest.approx(np.sin((f - 1) * d / 2) / np.sin(d / 2), rel=1e-9)
    assert s["velocity_ratio"] > 10


def test_seam_of_walk_cycles_and_closed_clips():
    walk = synthetic_walk(frames=140, cycle_seconds=1.1)
    one = walk.slice(0, 33)  # exactly one gait cycle at 30 fps
    s = loop_seam(one)
    assert s["pose_ratio"] < 1.5 and s["velocity_ratio"] < 1.5 and s["root_velocity_ratio"] < 1.5
    half = loop_seam(walk.slice(0, 50))  # 1.5 cycles: left and right swapped
    assert half["pose_ratio"] > 3
    closed = one.replace(local_rot=np.concatenate([one.local_rot, one.local_rot[:1]]),
                         root_pos=np.concatenate([one.root_pos, one.root_pos[:1]]))
    assert loop_seam(closed, closed=True) == pytest.approx(s)


def test_loop_shift_and_circular_roll_back():
    f = 24
    shifts = {loop_shift(t, f) for t in range(1, 50)}
    assert loop_shift(0, f) == f // 2 and min(shifts) >= 0 and max(shifts) < f and len(shifts) > f // 2
    ramp = np.arange(f, dtype=np.float64)[None, :, None]

    def positional(x, t):  # output depends on where a frame sits in the window
        return x + ramp

    x = np.zeros((1, f, 2))
    for t in (0, 5, 17):
        out = circular(positional, f)(x, t)
        np.testing.assert_array_equal(out, np.roll(np.broadcast_to(ramp, x.shape), loop_shift(t, f), axis=1))


def test_circular_sampling_closes_the_seam():
    """A denoiser that smooths over time with clamped (non-circular) edges: sampled plainly,
    the two ends of the clip are unrelated; made circular, the last frame meets the first."""
    f = 48
    sched = dif.cosine_schedule(100)

    def smooth(x, t):
        pad = np.pad(x, ((0, 0), (3, 3), (0, 0)), mode="edge")
        k = np.ones(7) / 7
        return np.stack([np.apply_along_axis(lambda v: np.convolve(v, k, "valid"), 1, pad[..., c])
                         for c in range(x.shape[-1])], axis=-1)

    def seam(x):
        inner = np.abs(np.diff(x, axis=1)).mean()
        return float(np.abs(x[:, -1] - x[:, 0]).mean() / inner)

    plain = dif.sample(smooth, sched, (4, f, 3), sampler=dif.Sampler.DDIM, steps=30, rng=np.random.default_rng(0))
    loop = dif.sample(circular(smooth, f), sched, (4, f, 3), sampler=dif.Sampler.DDIM, steps=30,
                      rng=np.random.default_rng(0))
    assert seam(loop) < 1.5 < 3 * 1.5 < seam(plain)


def test_close_loop_appends_the_first_frame():
    x = np.random.default_rng(0).normal(size=(2, 5, 3))
    y = close_loop(x)
    assert y.shape == (2, 6, 3)
    np.testing.assert_array_equal(y[:, -1], x[:, 0])


def _jerky_turn(f: int, jerk_at: int) -> np.ndarray:
    """Angles (F,) of one full turn in F steps, even except around ``jerk_at``: there the
    turn stops for three frames and makes up for it in the next three."""
    step = np.ones(f)
    step[jerk_at: jerk_at + 3] = 0.1
    step[jerk_at + 3: jerk_at + 6] = 1.9
    return 2 * np.pi * np.concatenate([[0.0], np.cumsum(step)[:-1]]) / step.sum()


def test_smoothest_start_avoids_the_jerk_and_keeps_an_even_circle():
    f = 40
    even = loop_poses(_spinner(2 * np.pi * np.arange(2 * f) / f))
    assert smoothest_start(even, f) == 0  # every cut is as good: the first
    pos = loop_poses(_spinner(np.tile(_jerky_turn(f, 0), 2)))  # the jerk right after the cut
    c = smoothest_start(pos, f)
    at_jerk = seam_ratios(pos[:f])
    best = seam_ratios(pos[c: c + f])
    assert max(at_jerk["pose_ratio"], at_jerk["velocity_ratio"]) > 2
    assert max(best["pose_ratio"], best["velocity_ratio"]) < 0.5  # no jump, no change of speed there
    costs = [max(r["pose_ratio"], r["velocity_ratio"]) for r in (seam_ratios(pos[k: k + f]) for k in range(f))]
    assert costs[c] == min(costs)


def test_finish_clip_cuts_a_loop_where_it_is_smooth():
    f = 40
    angles = _jerky_turn(f, f - 4)  # the sampler left the seam inside the jerk
    m = _spinner(np.concatenate([angles, [2 * np.pi]]))  # closed: the last frame is the first
    m = m.replace(root_pos=np.linspace([0.0, 0.0, 0.0], [2.0, 0.0, 0.0], f + 1))  # travels 2 units a loop
    before = loop_seam(m, closed=True)
    out = finish_clip(m, plant=False, root_motion="keep", loop=True)
    after = loop_seam(out, closed=True)
    assert out.num_frames == m.num_frames
    np.testing.assert_allclose(out.local_rot[-1], out.local_rot[0])  # closed
    np.testing.assert_allclose(out.root_pos[0], m.root_pos[0])  # starts where the clip started
    np.testing.assert_allclose(out.root_pos[-1] - out.root_pos[0], [2.0, 0.0, 0.0], atol=1e-9)  # one loop's travel
    assert max(before["pose_ratio"], before["velocity_ratio"]) > 3
    assert max(after["pose_ratio"], after["velocity_ratio"]) < 1.5


def test_smoothest_start_costs_are_the_seam_ratios_of_each_window():
    """The vectorised search picks the same cut as trying every window with ``seam_ratios``."""
    rng = np.random.default_rng(0)
    for n in (4, 9, 30):
        pos = np.cumsum(rng.normal(size=(2 * n + 3, 5, 3)), axis=0)
        costs = [max(r["pose_ratio"], r["velocity_ratio"]) for r in (seam_ratios(pos[c: c + n]) for c in range(n))]
        assert smoothest_start(pos, n) == int(np.argmin(costs))
        np.testing.assert_allclose(seam_costs(pos, n), costs, rtol=1e-12)
