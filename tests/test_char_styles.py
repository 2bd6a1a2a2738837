"""Style targets in a character's own body parts (training/char_styles.py): known answers on
a generated biped and on real characters (a quadruped and a 0 A.D. human)."""

import numpy as np
import pytest

from motions_runtime.formats import load_motion
from motions_training import char_styles as cs
from motions_training import probe as pr
from conftest import REPO

DATA = REPO / "data"


@pytest.fixture(scope="module")
def wuson():
    return load_motion(DATA / "characters/wuson/Testwuson.glb", animation="Wuson_Walk").resample(30.0)


@pytest.fixture(scope="module")
def horse():
    return load_motion(DATA / "characters/zeroad/horse.glb", animation="walk").resample(30.0)


@pytest.fixture(scope="module")
def chicken():
    return load_motion(DATA / "characters/zeroad/chicken.glb", animation="walk").resample(38.0)


@pytest.fixture(scope="module")
def spearman():
    return load_motion(DATA / "characters/zeroad/human_male_spearman.glb", animation="walk").resample(30.0)


def _head_offset(m, fr):
    p = m.positions()
    return (p[:, fr.spine[-1]] - p[:, 0]).mean(0)


def test_every_style_op_has_a_profile():
    from motions_training.style_ops import STYLES

    assert set(STYLES) == set(cs.PROFILES)


def test_neutral_and_zero_intensity_are_the_identity(wuson):
    assert cs.stylize_character(wuson, "neutral") is wuson
    assert cs.stylize_character(wuson, "old", 0.0) is wuson


def test_tempo_changes_the_length(wuson):
    old = cs.stylize_character(wuson, "old")
    fast = cs.stylize_character(wuson, "energetic")
    assert old.num_frames == pytest.approx(wuson.num_frames * cs.PROFILES["old"].tempo, abs=2)
    assert fast.num_frames == pytest.approx(wuson.num_frames * cs.PROFILES["energetic"].tempo, abs=2)
    assert old.num_frames > wuson.num_frames + 10 > fast.num_frames + 20


@pytest.mark.parametrize("which", ["wuson", "spearman", "horse", "chicken"])
def test_every_style_still_moves(which, request):
    # the promise of the module docstring: within 0.7-1.4x the source's speed and spread
    src = request.getfixturevalue(which)
    frame = cs.character_frame(src.skeleton)
    for name in cs.PROFILES:
        m = cs.stylize_character(src, name, 1.0, frame)
        assert 0.7 <= pr.angular_speed(m) / pr.angular_speed(src) <= 1.4, name
        assert 0.7 <= pr.pose_spread(m) / pr.pose_spread(src) <= 1.4, name


@pytest.mark.parametrize("which", ["wuson", "spearman"])
def test_hunch_lowers_and_pride_raises_the_head(which, request):
    m = request.getfixturevalue(which)
    fr = cs.character_frame(m.skeleton)
    base = _head_offset(m, fr)
    down = lambda st: float((_head_offset(cs.stylize_character(m, st), fr) - base) @ (fr.forward - fr.up))  # noqa: E731
    assert down("old") > 0.02 * fr.length
    assert down("sad") > 0.02 * fr.length
    assert down("proud") < 0


def test_amplitude_scales_the_spread(spearman):
    sad = cs.stylize_character(spearman, "sad")
    # every part at 0.8 amplitude (joint 0 kept): the spread shrinks, the clip still moves
    assert 0.6 < pr.pose_spread(sad) / pr.pose_spread(spearman) < 0.95
    assert pr.angular_speed(sad) > 0


def test_zombie_raises_the_arms_forward(spearman):
    fr = cs.character_frame(spearman.skeleton)
    z = cs.stylize_character(spearman, "zombie")
    hands = list(fr.parts.hands)
    before = (spearman.positions()[:, hands] - spearman.positions()[:, :1]).mean((0, 1))
    after = (z.positions()[:, hands] - z.positions()[:, :1]).mean((0, 1))
    assert float((after - before) @ fr.forward) > 0.05 * fr.length


@pytest.mark.parametrize("which", ["horse", "wuson"])
def test_zombie_keeps_a_quadrupeds_forefeet_on_the_ground(which, request):
    """A quadruped's forelegs are its arms but carry the body: zombie's arm raise reaches
    them forward a little (``STANDING_ARM_POSTURE``) and leaves them on the ground (it
    lifted the horse's forefeet 0.41 character lengths, a walk on the hind legs)."""
    from motions_runtime.contacts import ground_joints

    m = request.getfixturevalue(which)
    fr = cs.character_frame(m.skeleton)
    assert len(fr.standing_arms) == 2
    feet = list(ground_joints(m.skeleton))
    front = [j for j in feet if any(j in fr.parts.groups[a] for a in ("left_arm", "right_arm"))]
    assert len(front) == 2

    def lift(x):  # mean height of the forefeet above the lowest foot, character lengths
        p = x.positions()
        return float((p[:, front, 1] - p[:, feet, 1].min(axis=1, keepdims=True)).mean()) / fr.length

    assert lift(cs.stylize_character(m, "zombie")) < max(2 * lift(m), 0.03)


def test_gait_period_of_a_looped_clip(spearman):
    m = spearman.without_joint_translations()
    twice = m.replace(local_rot=np.concatenate([m.local_rot] * 3), root_pos=np.concatenate([m.root_pos] * 3))
    assert cs.gait_period(twice) == pytest.approx(spearman.num_frames, abs=2)


def test_unknown_style_is_a_clear_error(wuson):
    with pytest.raises(Exception, match="no character style profile"):
        cs.stylize_character(wuson, "moonwalk")
