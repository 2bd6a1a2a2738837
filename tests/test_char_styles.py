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


def test_a_given_profile_replaces_the_styles_own(horse):
    # a neutral profile under the name "old" changes nothing; the old profile with its
    # posture angles doubled bends the neck twice as far (benchmarks/target_separation.py)
    fr = cs.character_frame(horse.skeleton)
    same = cs.stylize_character(horse, "old", 1.0, fr, profile=cs.StyleProfile())
    np.testing.assert_allclose(same.local_rot, horse.local_rot, atol=1e-9)
    p = cs.PROFILES["old"]
    doubled = cs.dataclasses.replace(p, head_pitch=2 * p.head_pitch,
                                     standing={**p.standing, "torso_pitch": 2 * p.standing["torso_pitch"]})
    neck = list(fr.bend)
    one, two = (pr.posture_distance(cs.stylize_character(horse, "old", 1.0, fr, profile=q).local_rot[:, neck],
                                    horse.local_rot[:, neck]) for q in (None, doubled))
    assert two == pytest.approx(2 * one, rel=0.05)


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


@pytest.fixture(scope="module")
def wolf():
    return load_motion(DATA / "characters/zeroad/wolf.glb", animation="walk").resample(30.0)


@pytest.mark.parametrize("which, head, bend", [
    ("horse", "head", "neck"),               # not its ear (off the midline)
    ("wuson", "Neck", "Spine_Front04"),      # not its ear
    ("wolf", "Neck3", "Bone_005"),           # not its jaw (a leaf beside the head's leaf)
    ("spearman", "head", "spine"),
])
def test_the_head_and_the_joints_that_bend(which, head, bend, request):
    """The spine path ends at the head, not at an ear or a jaw; a quadruped bends only
    beyond its forelegs' attachment (the neck), a biped its whole spine."""
    m = request.getfixturevalue(which)
    fr = cs.character_frame(m.skeleton)
    assert m.skeleton.names[fr.spine[-1]] == head
    assert m.skeleton.names[fr.bend[0]] == bend and fr.bend == fr.spine[fr.spine.index(fr.bend[0]):]


@pytest.mark.parametrize("which", ["wuson", "spearman", "horse"])
def test_hunch_lowers_and_pride_raises_the_head(which, request):
    m = request.getfixturevalue(which)
    fr = cs.character_frame(m.skeleton)
    base = _head_offset(m, fr)
    # a biped's hunch takes the head forward and down, a quadruped's lower neck takes it down
    way = -fr.up if fr.standing_arms else fr.forward - fr.up
    down = lambda st: float((_head_offset(cs.stylize_character(m, st), fr) - base) @ way)  # noqa: E731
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


@pytest.mark.parametrize("which", ["horse", "wuson"])
def test_a_quadrupeds_zombie_lowers_and_cocks_its_head(which, request):
    """A quadruped cannot raise its forelegs, so its zombie (``StyleProfile.standing``)
    carries a low head tilted sideways: the head's lateral offset grows and the head goes
    down, a posture the biped's zombie does not have."""
    m = request.getfixturevalue(which)
    fr = cs.character_frame(m.skeleton)
    assert cs.PROFILES["zombie"].standing and fr.standing_arms
    z = cs.stylize_character(m, "zombie", 1.0, fr)
    side = float(abs((_head_offset(z, fr) - _head_offset(m, fr)) @ fr.left))
    down = float((_head_offset(z, fr) - _head_offset(m, fr)) @ -fr.up)
    assert side > 0.02 * fr.length and down > 0.02 * fr.length


@pytest.mark.parametrize("which, first, count", [("horse", "tail_base", 8), ("wuson", "Tail02", 5),
                                                 ("wolf", "Tail1", 4), ("spearman", None, 0)])
def test_the_tail_and_what_sad_and_proud_do_to_it(which, first, count, request):
    """The tail is the torso behind the hips (the horse's helper bones left at the origin
    are not in it); sad tucks it down, proud raises it, a human has none."""
    m = request.getfixturevalue(which)
    fr = cs.character_frame(m.skeleton)
    assert len(fr.tail) == count
    if not count:
        return
    assert m.skeleton.names[fr.tail[0]] == first
    end = max(fr.tail, key=lambda j: -float(m.skeleton.rest_global()[0][j] @ fr.forward))

    def lift(x):  # mean angle (degrees) of the tail's root-to-end line above "straight back"
        p = x.positions()
        d = p[:, end] - p[:, fr.tail[0]]
        return float(np.degrees(np.arctan2(d @ fr.up, -(d @ fr.forward))).mean())

    base = lift(m)                    # a hanging tail is near -90: "down" tucks it forward
    assert lift(cs.stylize_character(m, "sad", 1.0, fr)) < base - 10
    assert lift(cs.stylize_character(m, "proud", 1.0, fr)) > base + 10


def test_gait_period_of_a_looped_clip(spearman):
    m = spearman.without_joint_translations()
    twice = m.replace(local_rot=np.concatenate([m.local_rot] * 3), root_pos=np.concatenate([m.root_pos] * 3))
    assert cs.gait_period(twice) == pytest.approx(spearman.num_frames, abs=2)


def test_unknown_style_is_a_clear_error(wuson):
    with pytest.raises(Exception, match="no character style profile"):
        cs.stylize_character(wuson, "moonwalk")


@pytest.mark.parametrize("which", ["horse", "wuson"])
def test_a_quadrupeds_old_lowers_its_head_and_tucks_its_tail_further(which, request, monkeypatch):
    """On four legs the neck and the tail are all the posture a style has: a quadruped's old
    (``StyleProfile.standing``) lowers the head and tucks the tail further than the biped's
    hunch would, and moves apart from zombie's posture (docs/training.md, "Quadruped
    postures, stronger")."""
    import dataclasses

    m = request.getfixturevalue(which)
    fr = cs.character_frame(m.skeleton)
    full = cs.stylize_character(m, "old", 1.0, fr)
    zombie = cs.stylize_character(m, "zombie", 1.0, fr)
    monkeypatch.setitem(cs.PROFILES, "old", dataclasses.replace(cs.PROFILES["old"], standing={}))
    plain = cs.stylize_character(m, "old", 1.0, fr)
    down = lambda x: float((_head_offset(x, fr) - _head_offset(m, fr)) @ -fr.up)  # noqa: E731
    assert down(full) > down(plain) + 0.005 * fr.length
    tail = list(fr.tail)
    assert pr.posture_distance(full.local_rot[:, tail], m.local_rot[:, tail]) > \
        pr.posture_distance(plain.local_rot[:, tail], m.local_rot[:, tail])
    assert pr.posture_distance(full, zombie) > pr.posture_distance(plain, zombie)


@pytest.fixture(scope="module")
def tiger():
    return load_motion(DATA / "characters/zeroad/tiger.glb", animation="walk").resample(30.0)


def test_a_head_under_the_root_is_carried_by_the_neck_beside_it(tiger):
    """0 A.D.'s tiger hangs its head (and jaw) off the root and its neck off the chest: the
    neck bends and carries the head rigidly (``CharacterFrame.carried``), so old lowers the
    head with the neck instead of nodding it in place, and the head stays where the neck
    ends (its distance to the neck's last joint is kept in every frame)."""
    n = tiger.skeleton.names
    fr = cs.character_frame(tiger.skeleton)
    assert [n[j] for j in fr.bend] == ["neck_1", "neck_2", "head"] and n[fr.neck_end] == "neck_2"
    assert sorted(n[j] for j in fr.carried) == ["head", "jaw"]
    head, end = n.index("head"), fr.neck_end
    old = cs.stylize_character(tiger, "old", 1.0, fr)
    f = min(old.num_frames, tiger.num_frames)
    p0, p1 = tiger.positions()[:f], old.positions()[:f]
    np.testing.assert_allclose(np.linalg.norm(p1[:, head] - p1[:, end], axis=-1),
                               np.linalg.norm(p0[:, head] - p0[:, end], axis=-1)[0], rtol=0.02)
    drop = float(((p0[:, head] - p0[:, 0]) - (p1[:, head] - p1[:, 0])).mean(0) @ fr.up)
    assert drop > 0.08 * fr.length
    assert old.translated == tiger.translated           # the same channels: the feature layout holds
    # only the carried joints' translations change (the tempo aside)
    same = tiger.time_scaled(cs.PROFILES["old"].tempo)
    keep = [k for k, j in enumerate(tiger.translated) if n[j] not in ("head", "jaw")]
    moved = [k for k, j in enumerate(tiger.translated) if n[j] in ("head", "jaw")]
    np.testing.assert_allclose(old.joint_pos[:, keep], same.joint_pos[:, keep], atol=1e-9)
    assert np.abs(old.joint_pos[:, moved] - same.joint_pos[:, moved]).max() > 0.05 * fr.length


@pytest.mark.parametrize("which, ears", [("horse", ["r_ear", "l_ear"]), ("wuson", ["Ear_L", "Ear_R"]),
                                         ("tiger", ["ear_L", "ear_R"]), ("wolf", []), ("spearman", [])])
def test_the_ears_and_what_zombie_and_old_do_to_them(which, ears, request):
    """The ears are the head's children named so (the wolf's rig has none, the spearman's
    helmet is not one). Each ear turns by the profile's angle exactly (a constant turn of its
    local rotation), and the right way: zombie moves the ear's tip back, old makes it fall
    outwards. The tip is taken along the bone from the head: the horse's second ear bones
    (``r_ear_2``) are helpers left at the world origin, and following them once turned the
    horse's ears the wrong way."""
    from motions_runtime import rotations as rot

    m = request.getfixturevalue(which)
    sk = m.skeleton
    fr = cs.character_frame(sk)
    assert [sk.names[j] for j in fr.ears] == ears
    pos, grot = sk.rest_global()
    P = cs.PROFILES
    for style, angle in (("zombie", P["zombie"].ear_pitch), ("old", P["old"].ear_droop)):
        out = cs.stylize_character(m, style, 1.0, fr)
        same = m.time_scaled(P[style].tempo)
        for j in fr.ears:
            assert np.degrees(pr.posture_distance(out.local_rot[:, [j]], same.local_rot[:, [j]])) == \
                pytest.approx(angle, abs=0.5)
            bone = pos[j] - pos[sk.parents[j]]
            turn = rot.q_mul(rot.q_conj(same.local_rot[:, j]), out.local_rot[:, j])[0]   # the same in every frame
            moved = rot.q_rotate(grot[j], rot.q_rotate(turn, rot.q_rotate(rot.q_conj(grot[j]), bone))) - bone
            moved /= np.linalg.norm(bone)
            if style == "zombie":
                assert moved @ -fr.forward > 0.15
            else:
                out_dir = fr.left * np.sign((pos[j] - pos[0]) @ fr.left)
                assert moved @ (out_dir - fr.up) > 0.15


def test_bounce_falls_in_step_with_the_clips_own_bob():
    """The 0 A.D. spearman's walk bobs (its hip rises and falls twice a stride): a bounce added
    at an arbitrary phase cancelled part of it (hip bounce -0.3 SD with the exhausted profile's
    2.3 % of a character length); in step it adds to it. A root that does not bob (the horse)
    gets the bob as before."""
    import dataclasses

    from motions_runtime.char_styles import StyleProfile, _bob, gait_period, stylize_character
    from motions_runtime.features import character_length
    from motions_runtime.formats import load_motion

    def bob(m):   # the root's peak-to-peak height at the step rate, in character lengths
        h = m.positions()[:, 0, 1] / character_length(m.skeleton)
        ph = 2 * np.pi * np.arange(m.num_frames) / gait_period(m)
        return 4 * abs(np.sum((h - h.mean()) * np.exp(-2j * ph))) / len(h)

    walk = load_motion(REPO / "data/characters/zeroad/human_male_spearman.glb", "walk").resample(30.0)
    p = dataclasses.replace(StyleProfile(), bounce=0.02)
    assert bob(stylize_character(walk, "bouncing", profile=p)) > bob(walk) + 0.015
    horse = load_motion(REPO / "data/characters/zeroad/horse.glb", "walk")
    ph = 2 * np.pi * np.arange(horse.num_frames) / gait_period(horse)
    np.testing.assert_allclose(_bob(horse, ph, np.array([0.0, 1.0, 0.0])), 0.5 - 0.5 * np.cos(2 * ph), atol=1e-9)
