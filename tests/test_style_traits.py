"""Real-style traits (runtime/style_traits.py): known answers on generated motions."""

from __future__ import annotations

import numpy as np
import pytest

from motions_runtime import rotations as rot
from motions_runtime.errors import MotionsError
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton
from motions_runtime.style_traits import TRAIT_NAMES, TRAIT_UNITS, Traits, landmarks, standing_height, traits
from synthetic import synthetic_walk

SPEED, CYCLE = 1.2, 1.1   # m/s, seconds per gait cycle (two steps)


@pytest.fixture(scope="module")
def walk() -> Motion:
    return synthetic_walk(150, speed=SPEED, cycle_seconds=CYCLE)


def _lean(m: Motion, deg: float) -> Motion:
    """The clip with its lowest spine joint bent forward by ``deg`` (canonical: +X is left,
    a positive turn about +X takes the spine's top towards +Z, forward)."""
    j = m.skeleton.index("spine1")
    q = np.array(m.local_rot)
    q[:, j] = rot.q_mul(q[:, j], rot.axis_angle_q(np.array([1.0, 0.0, 0.0]), np.deg2rad(deg)))
    return m.replace(local_rot=q)


def test_walk_known_answers(walk):
    t = traits(walk)
    h = standing_height(walk.positions(), landmarks(walk))
    assert t.cadence == pytest.approx(2 / CYCLE, rel=0.03)            # two steps per cycle
    assert t.travel_speed * h == pytest.approx(SPEED, rel=0.03)       # H/s back to m/s
    assert 1.3 < h < 1.9                                              # an adult, in metres
    assert abs(t.torso_pitch) < 5 and t.hand_height < 0 < t.arm_swing and t.hip_bounce > 0
    assert set(TRAIT_UNITS) == set(TRAIT_NAMES) and Traits.from_vector(t.vector()) == t


def test_forward_lean_is_positive_torso_pitch(walk):
    base = traits(walk).torso_pitch
    lean = traits(_lean(walk, 20.0))
    # the pelvis -> spine1 segment does not bend: the trunk line turns by a little less
    assert 12 < lean.torso_pitch - base < 20
    assert traits(_lean(walk, -20.0)).torso_pitch - base < -12
    # in place (one frame held: no travel), forward is the body's facing and the sign holds
    still = _lean(walk.slice(0, 1), 20.0)
    still = still.replace(local_rot=np.repeat(still.local_rot, 30, 0), root_pos=np.repeat(still.root_pos, 30, 0))
    t = traits(still)
    assert t.travel_speed == 0 and t.cadence == 0 and 12 < t.torso_pitch < 25


def test_twice_slower_halves_cadence_and_rates(walk):
    a, b = traits(walk), traits(walk.time_scaled(2.0))
    assert b.cadence / a.cadence == pytest.approx(0.5, rel=0.03)
    assert b.travel_speed / a.travel_speed == pytest.approx(0.5, rel=0.05)
    assert b.limb_speed / a.limb_speed == pytest.approx(0.5, rel=0.05)
    assert b.torso_pitch == pytest.approx(a.torso_pitch, abs=0.2)     # posture does not change


def test_scale_and_heading_change_nothing(walk):
    sk = walk.skeleton
    big = Motion(Skeleton(sk.names, sk.parents, sk.offsets * 100, unit=0.01), walk.local_rot,
                 walk.root_pos * 100, walk.fps)
    np.testing.assert_allclose(traits(big).vector(), traits(walk).vector(), rtol=1e-9, atol=1e-9)
    # the same walk turned 90 degrees about up: along +X instead of +Z
    yaw = rot.axis_angle_q(np.array([0.0, 1.0, 0.0]), np.pi / 2)
    q = np.array(walk.local_rot)
    q[:, 0] = rot.q_mul(yaw[None], q[:, 0])
    turned = walk.replace(local_rot=q, root_pos=rot.q_rotate(yaw, walk.root_pos))
    np.testing.assert_allclose(traits(turned).vector(), traits(walk).vector(), rtol=1e-6, atol=1e-6)


def test_bad_clips_raise_typed_errors(walk):
    with pytest.raises(MotionsError, match="1 frame"):
        traits(walk.slice(0, 1))
    chain = Skeleton(("a", "b", "c"), np.array([-1, 0, 1]), np.eye(3))
    with pytest.raises(MotionsError, match="two legs"):
        traits(Motion(chain, np.tile(rot.q_identity((3,)), (4, 1, 1)), np.zeros((4, 3)), 30.0, name="stick"))
    with pytest.raises(MotionsError, match="values"):
        Traits.from_vector(np.zeros(3))
