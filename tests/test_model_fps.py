"""train_character.model_fps: the training frame rate fitted to the clip's cycle."""

import numpy as np
import pytest

from motions_runtime.canonical import canonical_skeleton
from motions_runtime.motion import Motion
from motions_runtime import rotations as rot

from motions_runtime.spec import CANONICAL_FPS

from motions_training.train_character import CYCLE_FRAMES, CharacterTrainError, model_fps


def _swing(period: float, frames: int, fps: float = 30.0) -> Motion:
    """Every joint swings about x with the given period (frames at ``fps``)."""
    sk = canonical_skeleton()
    t = np.arange(frames)
    ang = 0.4 * np.sin(2 * np.pi * t / period)
    q = rot.a_to_q(np.stack([ang, 0 * ang, 0 * ang], -1))                       # (F, 4)
    local = rot.q_mul(np.broadcast_to(sk.rest_rot[None], (frames, sk.num_joints, 4)), q[:, None])
    return Motion(sk, local, np.zeros((frames, 3)), fps)


def test_a_cycle_inside_the_range_keeps_30_fps():
    assert model_fps(_swing(40, 120)) == CANONICAL_FPS


def test_a_long_cycle_is_trained_at_a_lower_rate_that_brings_it_inside():
    fps = model_fps(_swing(100, 110))            # one 100-frame cycle: no repeat, the clip length counts
    assert fps == np.floor(30 * CYCLE_FRAMES[1] / 110)
    assert 110 * fps / 30 <= CYCLE_FRAMES[1]


def test_a_short_cycle_is_trained_at_a_higher_rate():
    fps = model_fps(_swing(12, 90))
    assert fps == np.ceil(30 * CYCLE_FRAMES[0] / 12) and 12 * fps / 30 >= CYCLE_FRAMES[0]


def test_an_explicit_rate_wins_and_is_checked():
    assert model_fps(_swing(100, 110), 30.0) == 30.0
    with pytest.raises(CharacterTrainError):
        model_fps(_swing(40, 120), -1.0)
