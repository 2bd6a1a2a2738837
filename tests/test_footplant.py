"""Foot contacts, planted feet and root-motion modes."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO
from motions_runtime import contacts as ct
from motions_runtime import rotations as rot
from motions_runtime.footplant import RootMotion, add_travel, plant_feet, source_ground, with_root_motion
from motions_runtime.features import character_length
from motions_runtime.formats import load_motion
from motions_runtime.kinematics import chain_ik, fk, two_bone_ik
from motions_training import metrics
from synthetic import synthetic_walk

HORSE = REPO / "data" / "characters" / "zeroad" / "horse.glb"
SPEARMAN = REPO / "data" / "characters" / "zeroad" / "human_male_spearman.glb"
WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"


@pytest.fixture(scope="module")
def walk():
    return synthetic_walk(frames=90)


def _in_place(m):
    return with_root_motion(m, RootMotion.IN_PLACE)


def test_ground_joints_quadruped_forefeet_human_no_hands():
    horse = load_motion(HORSE, "walk").skeleton
    spear = load_motion(SPEARMAN, "walk").skeleton
    assert [horse.names[i] for i in ct.ground_joints(horse)] == ["l_hoof_back", "r_hoof_back", "l_hoof", "r_hoof"]
    assert [spear.names[i] for i in ct.ground_joints(spear)] == ["foot_L", "foot_R"]


def test_metrics_use_the_runtime_definition(walk):
    for kw in ({}, {"speed_tol": 0.3}, {"height_tol": 0.02}):
        np.testing.assert_array_equal(metrics.foot_contacts(walk, **kw), ct.foot_contacts(walk, **kw))


def test_contacts_known_answer_and_cleaning():
    c = np.array([1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 0, 0, 0, 0], bool)[:, None]
    out = ct.clean_contacts(c, min_frames=3, max_gap=2)[:, 0].astype(int).tolist()
    assert out == [1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0]  # gap of 1 filled, a lone frame dropped


def test_two_bone_ik_reaches_keeps_lengths():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 3))
    b = a + rng.normal(size=(50, 3))
    c = b + rng.normal(size=(50, 3))
    l1, l2 = np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1)
    direction = rng.normal(size=(50, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    lo, hi = np.abs(l1 - l2), l1 + l2
    reach = lo + (0.1 + 0.8 * rng.random(50)) * (hi - lo)  # strictly inside the reachable shell
    target = a + direction * reach[:, None]
    d1, d2 = two_bone_ik(a, b, c, target, b - a)
    b2 = a + rot.q_rotate(d1, b - a)
    c2 = b2 + rot.q_rotate(rot.q_mul(d2, d1), c - b)
    np.testing.assert_allclose(c2, target, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(b2 - a, axis=1), l1, atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(c2 - b2, axis=1), l2, atol=1e-10)


def _leg(walk, side="l"):
    sk = walk.skeleton
    return sk, [sk.names.index(f"{side}_{j}") for j in ("hip", "knee", "ankle")]


def test_chain_ik_reaches_keeps_lengths_and_foot_rotation(walk):
    """Known answer: reachable targets are met, bone lengths (the skeleton's offsets) and
    the end joint's world rotation are kept, joints off the chain keep their locals, and a
    batch equals its frames one by one."""
    sk, chain = _leg(walk)
    pos, qg = walk.fk()
    rng = np.random.default_rng(1)
    top, end = pos[:, chain[0]], pos[:, chain[-1]]
    target = top + 0.9 * (end - top) + rng.normal(scale=0.02, size=(walk.num_frames, 3))  # within reach
    q = chain_ik(sk, walk.local_rot, walk.root_pos, chain, target)
    pos2, qg2 = fk(sk, q, walk.root_pos)
    np.testing.assert_allclose(pos2[:, chain[-1]], target, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pos2[:, chain], axis=1), axis=-1),
                               np.linalg.norm(np.diff(pos[:, chain], axis=1), axis=-1), atol=1e-10)
    np.testing.assert_allclose(np.abs(np.sum(qg2[:, chain[-1]] * qg[:, chain[-1]], axis=-1)), 1.0, atol=1e-9)
    off = [j for j in range(sk.num_joints) if j not in chain]
    np.testing.assert_array_equal(q[:, off], walk.local_rot[:, off])
    one = chain_ik(sk, walk.local_rot[7:8], walk.root_pos[7:8], chain, target[7:8])
    np.testing.assert_allclose(one[0], q[7], atol=1e-6)


def test_chain_ik_spreads_a_move_over_a_long_leg():
    """On the Wuson's four- and five-joint legs (at 0.98-1.0 of their two-bone reach), a
    foot lifted by 3 % of its leg turns the limb's joints about half as far with the whole
    chain as the two-bone solution on the top joint and the knee (what plant_feet did
    before), which turned the knee by ~20 degrees."""
    from motions_runtime.footplant import _chains

    m = load_motion(WUSON, "Wuson_Walk")
    sk = m.skeleton
    pos, _ = m.fk()
    rest, _ = sk.rest_global()
    ratios = []
    for chain in _chains(m, ct.ground_joints(sk)):
        chain = list(chain)
        leg = np.linalg.norm(np.diff(rest[chain], axis=0), axis=-1).sum()
        target = pos[:, chain[-1]] + np.array([0.0, 0.03 * leg, 0.0])
        q = chain_ik(sk, m.local_rot, m.root_pos, chain, target)
        np.testing.assert_allclose(fk(sk, q, m.root_pos)[0][:, chain[-1]], target, atol=1e-4 * leg)
        turn = _angle(rot.q_mul(rot.q_conj(m.local_rot[:, chain]), q[:, chain])).max(axis=1)
        line = (rest[chain[-1]] - rest[chain[0]]) / np.linalg.norm(rest[chain[-1]] - rest[chain[0]])
        off = [np.linalg.norm(np.cross(rest[i] - rest[chain[0]], line)) for i in chain[1:-1]]
        a, b, c = chain[0], chain[1:-1][int(np.argmax(off))], chain[-1]  # the knee: farthest from the line
        d1, d2 = two_bone_ik(pos[:, a], pos[:, b], pos[:, c], target, pos[:, b] - pos[:, a])
        ratios.append(np.median(turn) / np.median(np.maximum(_angle(d1), _angle(d2))))
    assert len(ratios) == 4 and max(ratios) < 0.9 and np.mean(ratios) < 0.7


def _angle(q):
    return np.degrees(2 * np.arccos(np.clip(np.abs(q[..., 3]), 0, 1)))


def test_chain_ik_rejects_a_broken_chain(walk):
    sk, chain = _leg(walk)
    with pytest.raises(Exception, match="parent-to-child chain"):
        chain_ik(sk, walk.local_rot, walk.root_pos, [chain[0], chain[2]], walk.positions()[:, chain[2]])


def test_in_place_then_bake_recovers_the_travel(walk):
    """The synthetic walk's stance feet do not slide; in place they slide back at the
    walking speed; baking the travel from the feet puts the root back on its path."""
    still = _in_place(walk)
    xz = still.positions()[:, 0][:, [0, 2]]
    np.testing.assert_allclose(xz - xz[0], 0.0, atol=1e-9)
    baked = with_root_motion(still, RootMotion.BAKE)
    p0, p1 = walk.positions()[:, 0], baked.positions()[:, 0]
    travel0 = np.linalg.norm(p0[-1, [0, 2]] - p0[0, [0, 2]])
    travel1 = np.linalg.norm(p1[-1, [0, 2]] - p1[0, [0, 2]])
    assert travel1 == pytest.approx(travel0, rel=0.1)
    assert metrics.foot_skating(baked) < 0.5 * metrics.foot_skating(still)



def _wobbled_legs(walk, seed: int, amplitude: float, rate: float):
    """The walk with its hips and knees wobbling (a sine of ``amplitude`` rad, random
    phases), so that its stance feet slide."""
    rng = np.random.default_rng(seed)
    sk = walk.skeleton
    legs = [sk.index(n) for n in ("l_hip", "r_hip", "l_knee", "r_knee")]
    q = np.array(walk.local_rot)
    wobble = rot.a_to_q(amplitude * np.sin(np.arange(walk.num_frames)[:, None, None] * rate
                                           + rng.random((1, 4, 1)) * 6) * np.array([1.0, 0.0, 0.3]))
    q[:, legs] = rot.q_mul(wobble, q[:, legs])
    return walk.replace(local_rot=q)


def test_plant_feet_removes_added_sliding(walk):
    """Jitter the legs of a clean walk so the stance feet slide; planting takes the sliding
    out again and leaves the upper body and the root alone."""
    noisy = _wobbled_legs(walk, seed=1, amplitude=0.04, rate=0.2)
    r = plant_feet(noisy, root_motion=RootMotion.BAKE)
    assert r.planted and r.contacts.any()
    baked = with_root_motion(noisy, RootMotion.BAKE)
    # a tight height rule: with the evaluation's 5 % the swinging foot of this walk counts
    # as in contact too (the clean walk scores 0.29 there)
    for kw in ({"height_tol": 0.01}, {"speed_tol": 0.2}):
        assert metrics.foot_skating(r.motion, **kw) < 0.5 * metrics.foot_skating(baked, **kw)
    spine = [walk.skeleton.index(n) for n in ("spine1", "spine2", "neck", "head", "l_shoulder")]
    np.testing.assert_allclose(r.motion.local_rot[:, spine], noisy.local_rot[:, spine], atol=1e-12)


def test_keep_mode_keeps_the_root_path(walk):
    r = plant_feet(walk, root_motion=RootMotion.KEEP)
    np.testing.assert_allclose(r.motion.root_pos, walk.root_pos, atol=1e-9)
    assert metrics.foot_skating(r.motion) <= metrics.foot_skating(walk) + 1e-3


def test_no_feet_no_change():
    from motions_runtime.skeleton import Skeleton
    from motions_runtime.motion import Motion

    sk = Skeleton(("a", "b"), np.array([-1, 0]), np.array([[0, 0, 0], [0, 1.0, 0]]))
    m = Motion(sk, np.tile(rot.q_identity((1, 2)), (5, 1, 1)), np.zeros((5, 3)), 30.0)
    r = plant_feet(m)
    assert not r.planted and r.motion is m


def test_source_ground_and_add_travel(walk):
    g = source_ground(walk)
    assert set(g) == set(ct.ground_joints(walk.skeleton))
    moved = add_travel(walk, np.tile([0.01, 0.0], (walk.num_frames, 1)))
    d = moved.positions()[:, 0] - walk.positions()[:, 0]
    np.testing.assert_allclose(d[:, 0], 0.01 * np.arange(1, walk.num_frames + 1), atol=1e-9)


def _hop_clip(frames: int = 40, lift: float = 0.04):
    """Both feet of the canonical T-pose, moved as one by the root: a stance of ``frames //
    2`` frames standing still, then a low hop forward (peak ``lift`` character lengths, so
    below the 5 % height bound everywhere)."""
    from motions_runtime.canonical import canonical_skeleton
    from motions_runtime.features import character_length
    from motions_runtime.motion import Motion

    sk = canonical_skeleton()
    unit = character_length(sk)
    half = frames // 2
    w = np.linspace(0.0, 1.0, frames - half + 2)[1:-1]  # strictly inside the hop
    root = np.tile(sk.offsets[0], (frames, 1)).astype(np.float64)
    root[half:, 1] += lift * unit * np.sin(np.pi * w)
    root[half:, 2] += 0.3 * unit * (0.5 - 0.5 * np.cos(np.pi * w))
    return Motion(sk, np.tile(sk.rest_rot, (frames, 1, 1)), root, 30.0, "hop"), half


def test_low_swing_is_not_a_contact():
    """A foot swinging forward below 5 % of the character length is in the air: only the
    standing frames (and the hop's first and last frames, in its bottom quarter) are
    contacts, so the still stance scores no skating; the height bound alone counted the
    swing."""
    m, half = _hop_clip()
    c = ct.foot_contacts(m)
    assert c[:half].all()
    assert c[half:].mean() < 0.25
    old = ct.foot_contacts(m, lift_frac=None)
    assert old.all()  # the swing was "in contact"
    assert metrics.foot_skating(m) < 0.1 * metrics.foot_skating(m, lift_frac=None)


def test_synthetic_walk_stance_does_not_skate(walk):
    """The synthetic walk's stance feet stand still: its skating figure is near 0 (0.29
    lengths/s by the height bound alone, which counted the low swing)."""
    assert metrics.foot_skating(walk, lift_frac=None) > 0.2
    assert metrics.foot_skating(walk) < 0.06


def test_foot_that_never_lifts_is_always_in_contact():
    """A shuffle: feet that never leave the ground (lift below MIN_HEIGHT_TOL) are in
    contact at every frame, so their sliding counts in full."""
    m, _ = _hop_clip(lift=0.005)
    assert ct.foot_contacts(m).all()


def test_planted_steps_do_not_slide(walk):
    """Known answer on the walk with wobbling legs: wherever a foot is
    locked and fully weighted its world x, z stay at the lock (zero slide)."""
    noisy = _wobbled_legs(walk, seed=2, amplitude=0.05, rate=0.3)
    r = plant_feet(noisy, root_motion=RootMotion.BAKE)
    xz = r.motion.positions()[:, list(r.feet)][..., [0, 2]]
    runs = 0
    for k in range(len(r.feet)):
        col = r.contacts[:, k]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], col.astype(np.int8), [0]])))
        for s, e in zip(edges[::2], edges[1::2]):
            np.testing.assert_allclose(xz[s:e, k], np.broadcast_to(xz[s:e, k].mean(axis=0), (e - s, 2)), atol=1e-6)
            runs += 1
    assert runs >= 4
    assert metrics.foot_skating(r.motion) < 0.02


def test_bake_puts_the_travel_on_the_horses_root_bone():
    """The horse's joint 0 is a root bone under the body (its child ``spine`` carries the
    body's bob as an animated translation): baking the in-place walk moves the root bone
    along the ground and leaves the spine's local motion as it was."""
    m = load_motion(HORSE, "walk")
    baked = with_root_motion(m, RootMotion.BAKE)
    sk = m.skeleton
    assert sk.names[0] == "root" and sk.names[sk.parents.tolist().index(0)] == "spine"
    travel = np.linalg.norm(baked.root_pos[-1, [0, 2]] - baked.root_pos[0, [0, 2]])
    assert travel > 0.3 * character_length(sk)  # a stride or more in 1.6 s
    np.testing.assert_allclose(baked.root_pos[:, 1], m.root_pos[:, 1])
    spine = sk.names.index("spine")
    np.testing.assert_array_equal(baked.local_translations()[:, spine], m.local_translations()[:, spine])
    assert np.ptp(m.local_translations()[:, spine], axis=0).max() > 0  # the body moves on its own


def test_a_second_round_locks_the_contacts_the_first_one_made():
    """A loop the committed spearman bundle sampled (``motions-runtime stylize ... --loop``,
    the DeepMimic walk as the prompt, seed 0, clip 1; the bundle of commit 7de8605): one round of contacts and IK
    leaves 0.135 lengths/s of skating, because the IK brings a foot into the bottom of its
    lift next to a locked run; the default two rounds leave less than the source's own
    0.055 (docs/game-ready.md, "the cheaper layout, two planting rounds, 6000 steps")."""
    import motions_runtime.footplant as fp
    from motions_runtime.motion import Motion

    char = REPO / "data" / "characters" / "zeroad" / "human_male_spearman.glb"
    sk = load_motion(char, animation="walk").skeleton
    d = np.load(REPO / "tests" / "data" / "spearman_sampled_loop.npz")
    m = Motion(sk, d["local_rot"], d["root_pos"], float(d["fps"]), "sampled",
               tuple(int(j) for j in d["translated"]), d["joint_pos"])
    one = fp.plant_feet(fp._tile_loop(m, 3), root_motion=RootMotion.BAKE, passes=1).motion
    two = fp.plant_feet(fp._tile_loop(m, 3), root_motion=RootMotion.BAKE).motion
    n = m.num_frames - 1
    assert metrics.foot_skating(one.slice(n, 2 * n + 1)) > 0.1
    assert metrics.foot_skating(two.slice(n, 2 * n + 1)) < 0.055
    assert metrics.foot_skating(fp.finish_clip(m, root_motion=RootMotion.BAKE, loop=True)) < 0.055


def test_feet_that_hover_under_a_character_in_place_do_not_make_it_glide(walk):
    """An in-place walk that stops: its last 30 frames hold one pose with the root raised so
    that both feet hover above the contact bound (but within the 5 % height bound). Baking
    gives that stretch no travel (the feet stand under the body); carrying the last
    contact's pace across it, as before commit ceb196d, moved the root on at the walking pace."""
    still = _in_place(walk)
    n, hold = still.num_frames, 30
    unit = character_length(still.skeleton)
    c = ct.foot_contacts(still)
    q = np.concatenate([still.local_rot, np.repeat(still.local_rot[-1:], hold, 0)])
    p = np.concatenate([still.root_pos, np.repeat(still.root_pos[-1:], hold, 0)])
    feet = ct.foot_indices(still, None)
    low = still.positions()[:, feet, 1].min()
    p[n:, 1] += (0.035 * unit) - (still.positions()[-1, feet, 1].min() - low)  # both feet 3.5 % up
    m = still.replace(local_rot=q, root_pos=p)
    assert not ct.foot_contacts(m)[n + 1:].any() and c.any()
    travel = ct.contact_travel(m, feet, ct.foot_contacts(m, feet))
    pace = np.linalg.norm(travel[1:n], axis=1).mean()
    assert pace > 0.01 * unit                                            # the walk still travels
    assert np.linalg.norm(travel[n + 8:], axis=1).max() < 0.05 * pace    # the stop does not
