"""Known answers of the motion probe (training/probe.py)."""

import numpy as np
import pytest

from motions_runtime import rotations as rot
from motions_runtime.errors import MotionsError
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton
from motions_training import probe as pr


def _skeleton(j: int = 3) -> Skeleton:
    offs = np.array([[0, 0, 0]] + [[0, 1, 0]] * (j - 1), float)
    return Skeleton(tuple(f"j{i}" for i in range(j)), tuple([-1] + list(range(j - 1))), offs)


def _swing(frames: int = 60, amp: float = 0.5, phase: float = 0.0, fps: float = 30.0) -> Motion:
    ang = amp * np.sin(2 * np.pi * np.arange(frames) / frames + phase)   # one cycle per clip
    q = rot.axis_angle_q(np.array([1.0, 0, 0]), ang[:, None] * np.ones((1, 3)))
    return Motion(_skeleton(), q, np.zeros((frames, 3)), fps)


def test_static_clip_has_speed_and_spread_zero():
    src = _swing()
    static = Motion(src.skeleton, np.repeat(src.local_rot[:1], 60, 0), np.zeros((60, 3)), 30.0)
    f = pr.probe(src, [static, static])
    assert f.speed_ratio == pytest.approx(0.0, abs=1e-9)
    assert f.spread_ratio == pytest.approx(0.0, abs=1e-6)
    assert f.seed_distance == pytest.approx(0.0, abs=1e-9)


def test_copy_of_source_has_ratios_one_and_seed_distance_zero():
    src = _swing()
    f = pr.probe(src, [src, src])
    assert f.speed_ratio == pytest.approx(1.0)
    assert f.spread_ratio == pytest.approx(1.0)
    assert f.seed_distance == pytest.approx(0.0, abs=1e-9)


def test_half_cycle_shift_has_seed_distance_one():
    src = _swing(frames=60)
    shifted = Motion(src.skeleton, np.roll(src.local_rot, 30, axis=0), np.zeros((60, 3)), 30.0)
    # a copy against itself rolled by half the clip is exactly the self-distance scale
    assert pr.probe(src, [src, shifted]).seed_distance == pytest.approx(1.0)


def test_time_shift_distance_known_answer():
    # angle between two 1-joint rotations about x: |a sin(w t) - a sin(w t + phi)| averaged
    src = _swing(frames=300, amp=0.4)
    shifted = _swing(frames=300, amp=0.4, phase=np.pi)             # opposite phase: 2a|sin|
    d = pr.clip_distance(src, shifted)
    ref = np.mean(np.abs(2 * 0.4 * np.sin(2 * np.pi * np.arange(300) / 300)))   # angle between ±a sin = 2a|sin|
    assert d == pytest.approx(ref, rel=1e-6)


def test_speed_doubles_with_frequency_and_spread_scales_with_amplitude():
    slow = _swing(amp=0.2)
    fast = Motion(slow.skeleton, slow.local_rot, np.zeros((60, 3)), 60.0)   # the same frames played twice as fast
    assert pr.angular_speed(fast) == pytest.approx(2 * pr.angular_speed(slow))
    big = _swing(amp=0.4)
    assert pr.pose_spread(big) == pytest.approx(2 * pr.pose_spread(slow), rel=0.02)


def test_style_separation():
    a = [_swing(amp=0.3, phase=p) for p in (0.0, 0.1)]
    b = [_swing(amp=0.8, phase=p) for p in (0.0, 0.1)]
    assert pr.style_separation({"a": a, "b": b}) > 1.5
    assert pr.style_separation({"a": a, "b": a[::-1]}) == pytest.approx(1.0)


def test_posture_separation_ignores_phase():
    # same posture, other phase: far apart frame by frame, identical in posture
    a = [_swing(amp=0.3, phase=p) for p in (0.0, np.pi)]
    lean = rot.axis_angle_q(np.array([0.0, 0, 1.0]), 0.5)
    b = [Motion(m.skeleton, rot.q_mul(lean, m.local_rot), m.root_pos, m.fps) for m in a]
    assert pr.posture_distance(a[0], a[1]) == pytest.approx(0.0, abs=1e-6)
    assert pr.posture_distance(a[0], b[0]) == pytest.approx(0.5, abs=0.05)
    assert pr.style_separation({"a": a, "b": b}, distance="posture") > 10
    with pytest.raises(Exception):
        pr.style_separation({"a": a, "b": b}, distance="euclid")


def _turning(steps: np.ndarray) -> Motion:
    """A root turning about +Y by the per-frame angles ``steps`` (F-1,), one child 1 unit away."""
    sk = Skeleton(("root", "arm"), (-1, 0), np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    ang = np.concatenate([[0.0], np.cumsum(steps)])
    q = np.tile(rot.q_identity((1, 2)), (len(ang), 1, 1))
    q[:, 0] = rot.axis_angle_q(np.array([0.0, 1.0, 0.0]), ang)
    return Motion(sk, q, np.zeros((len(ang), 3)), 30.0)


def test_unevenness_known_answers():
    assert pr.unevenness(_turning(np.full(40, 0.05))) == pytest.approx(0.0, abs=1e-9)  # one pace
    still = _turning(np.zeros(40))
    assert pr.unevenness(still) == 0.0
    d1, d2 = 0.02, 0.06  # alternating paces: the chords 2 sin(d / 2), half of the steps each
    c1, c2 = 2 * np.sin(d1 / 2), 2 * np.sin(d2 / 2)
    assert pr.unevenness(_turning(np.tile([d1, d2], 20))) == pytest.approx(abs(c1 - c2) / (c1 + c2), rel=1e-9)


def test_root_travel_ratio_known_answers():
    """A copy of a travelling source travels ×1, a clip whose root stands still ×0, one
    at twice the pace ×2; an in-place source has no travel ratio (None)."""
    src = _swing()
    walk = np.zeros((60, 3))
    walk[:, 0] = np.arange(60) * 0.1                     # 0.1 per frame along x: 3 units/s at 30 fps
    mover = Motion(src.skeleton, src.local_rot, walk, 30.0)
    assert pr.root_travel(mover) == pytest.approx(3.0)
    assert pr.probe(mover, [mover, mover]).travel_ratio == pytest.approx(1.0)
    assert pr.probe(mover, [src, src]).travel_ratio == pytest.approx(0.0)
    fast = Motion(src.skeleton, src.local_rot, 2 * walk, 30.0)
    assert pr.probe(mover, [fast, mover]).travel_ratio == pytest.approx(1.5)
    assert pr.probe(src, [mover, mover]).travel_ratio is None       # the source is in place
    assert pr.probe(src, [src]).to_dict()["travel_ratio"] is None


def _spinning(frames: int, offset: float = 0.0) -> np.ndarray:
    """Joint 1 turns once about z over the clip; joint 2 holds ``offset`` about x; joint 0 still."""
    q = np.tile(np.array([0, 0, 0, 1.0]), (frames, 3, 1))   # (x, y, z, w) identity
    q[:, 1] = rot.axis_angle_q(np.array([0, 0, 1.0]), 2 * np.pi * np.arange(frames) / frames)
    q[:, 2] = rot.axis_angle_q(np.array([1.0, 0, 0]), np.full(frames, offset))
    return q


def test_phase_clips_start_at_evenly_spaced_phases_and_loop():
    q = _spinning(8)
    clips = pr.phase_clips(q, 4, 12)
    assert [c.shape for c in clips] == [(12, 3, 4)] * 4
    for k, c in enumerate(clips):
        np.testing.assert_array_equal(c, q[(np.arange(12) + 2 * k) % 8])
    with pytest.raises(MotionsError):
        pr.phase_clips(q, 1, 12)


def test_target_separation_known_answer():
    # seeds k at phases k/4: joint 1 of two seeds differs by the wrapped 2π(l-k)/4, so the
    # mean within-prompt distance is (4·π/2 + 2·π)/6/3 joints = (2π/3)/3; the two prompts'
    # seed k differ only in joint 2's constant π/3: (π/3)/3. Ratio 0.5, whatever the length.
    a, b = _spinning(40), _spinning(40, offset=np.pi / 3)
    assert pr.target_separation({"a": a, "b": b}, frames=80, n=4) == pytest.approx(0.5, rel=1e-6)
    assert pr.target_separation({"a": a, "b": a}, frames=80, n=4) == pytest.approx(0.0, abs=1e-6)
