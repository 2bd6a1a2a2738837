"""The fast paths of generation: batched FK, every leg's IK in one batch, foot planting on
top of them, and the warm library API (``stylizer.Stylizer``).

The post-processing is checked against the implementation of commit 4abcb52, kept as
``postprocess_reference`` (one Python step per joint, whole-skeleton FK in every IK step),
on the clips of the characters of the committed bundles (``models/bundles/*``)."""

from __future__ import annotations

import numpy as np
import pytest

import postprocess_reference as ref
from conftest import REPO
from motions_runtime import footplant, kinematics
from motions_runtime.formats.gltf import read_gltf

CHARACTERS = {  # committed bundle -> its character file
    "wuson-walk": REPO / "data" / "characters" / "wuson" / "Testwuson.glb",
    "horse-walk": REPO / "data" / "characters" / "zeroad" / "horse.glb",
    "spearman-walk": REPO / "data" / "characters" / "zeroad" / "human_male_spearman.glb",
}


@pytest.fixture(scope="module", params=sorted(CHARACTERS))
def clip(request):
    """The bundle's training clip of its character, shortened to at most 60 frames."""
    import json

    man = json.loads((REPO / "models" / "bundles" / request.param / "manifest.json").read_text())
    anims = read_gltf(CHARACTERS[request.param]).animations
    m = anims[man["character"]["animation"]]
    return m.slice(0, min(m.num_frames, 60))


def test_batched_fk_equals_the_per_joint_fk(clip):
    lp = clip.local_translations() if clip.translated else None
    for world in (True, False):
        p0, q0 = ref.fk(clip.skeleton, clip.local_rot, clip.root_pos, world=world, local_pos=lp)
        p1, q1 = kinematics.fk(clip.skeleton, clip.local_rot, clip.root_pos, world=world, local_pos=lp)
        assert np.abs(p1 - p0).max() <= 1e-9 * max(1.0, np.abs(p0).max())
        assert np.abs(q1 - q0).max() <= 1e-12


def test_fk_state_with_the_rotations_given_places_a_moved_root_exactly(clip):
    lp = clip.local_translations() if clip.translated else None
    _, qg, lin = kinematics.fk_state(clip.skeleton, clip.local_rot, clip.root_pos, local_pos=lp)
    moved = clip.root_pos + np.linspace(0.0, 3.0, clip.num_frames)[:, None] * [1.0, 0.0, -0.5]
    full = kinematics.fk_state(clip.skeleton, clip.local_rot, moved, local_pos=lp)
    again = kinematics.fk_state(clip.skeleton, clip.local_rot, moved, local_pos=lp, rotations=(qg, lin))
    for a, b in zip(full, again):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("mode", ["keep", "bake", "in-place"])
def test_planted_feet_equal_the_reference(clip, mode):
    new = footplant.plant_feet(clip, root_motion=mode)
    old = ref.plant_feet(clip, root_motion=mode)
    assert new.planted == old.planted
    if mode == "keep":
        assert new.planted, "every committed bundle's character has feet to plant"
    assert np.array_equal(new.contacts, old.contacts)
    assert np.abs(new.travel - old.travel).max(initial=0.0) <= 1e-9
    assert np.abs(new.motion.local_rot - old.motion.local_rot).max() <= 1e-5
    assert np.abs(new.motion.root_pos - old.motion.root_pos).max() <= 1e-5
    if old.planted:  # the clean-up did something, so the comparison is not between two inputs
        assert np.abs(old.motion.local_rot - clip.local_rot).max() > 1e-3


def test_looped_finish_equals_the_reference(clip):
    n = min(clip.num_frames, 40)
    loop = clip.slice(0, n)
    loop = loop.replace(local_rot=np.concatenate([loop.local_rot[:-1], loop.local_rot[:1]]))
    new = footplant.finish_clip(loop, loop=True)
    old = ref.finish_clip(loop, loop=True)
    assert new.num_frames == old.num_frames == n
    assert np.abs(new.local_rot - old.local_rot).max() <= 1e-5
    assert np.abs(new.root_pos - old.root_pos).max() <= 1e-5


def test_chains_ik_equals_chain_ik_leg_after_leg(clip):
    feet = footplant.ground_joints(clip.skeleton)
    chains = footplant._chains(clip, feet)
    pos = clip.positions()
    rng = np.random.default_rng(0)
    f = clip.num_frames
    active = rng.random((len(chains), f)) < 0.6
    targets = np.stack([pos[:, ch[-1]] + rng.normal(0, 0.02, (f, 3)) * np.abs(pos).max() for ch in chains])
    q = np.array(clip.local_rot)
    for c, ch in enumerate(chains):
        on = active[c]
        q[on] = ref.chain_ik(clip.skeleton, q[on], clip.root_pos[on], ch, targets[c, on])
    got = kinematics.chains_ik(clip.skeleton, clip.local_rot, clip.root_pos, chains, targets, active)
    assert np.abs(got - q).max() <= 1e-5
    off = ~active[0]
    assert np.array_equal(got[off][:, list(chains[0])], clip.local_rot[off][:, list(chains[0])])


def test_stylizer_is_the_stylize_path_and_caches_prompts():
    """The warm API gives the CLI path's clips, and encodes a prompt once."""
    from motions_runtime.prompt_encoding import Prompt
    from motions_runtime.stylize import stylize
    from motions_runtime.stylizer import Stylizer

    bundle = REPO / "models" / "bundles" / "wuson-walk"
    st = Stylizer(bundle, skeleton=read_gltf(CHARACTERS["wuson-walk"]).skeleton)
    calls = []
    encode = st.encoder.encode
    st.encoder.encode = lambda p: calls.append(p) or encode(p)
    prompt = Prompt.text("an old man walking")
    a = st.generate(prompt, frames=24, steps=2, seed=5, variations=2)
    b = st.generate(prompt, frames=24, steps=2, seed=5, variations=2)
    assert len(calls) == 1
    c = stylize(CHARACTERS["wuson-walk"], bundle, prompt, frames=24, steps=2, seed=5, variations=2)
    assert [m.name for m in a] == [m.name for m in c] == ["stylized_an_old_man_walking_0", "stylized_an_old_man_walking_1"]
    for x, y, z in zip(a, b, c):
        assert np.array_equal(x.local_rot, y.local_rot) and np.array_equal(x.local_rot, z.local_rot)
        assert np.array_equal(x.root_pos, z.root_pos)
    assert not np.allclose(a[0].local_rot, a[1].local_rot)
    st.generate(Prompt.text("a proud lion"), frames=24, steps=2)
    assert len(calls) == 2


def _scaled_rig(rng, frames: int = 30):
    """A generated skeleton whose chain 0-1-2-3 starts at the root, with non-unit rest
    scales on it, a rotated and scaled base, a side branch 1-4-5, and animated joint
    translations: the cases the bundles' characters do not have."""
    from motions_runtime import rotations as rot
    from motions_runtime.skeleton import Skeleton

    base = np.eye(4)
    base[:3, :3] = 1.7 * rot.q_to_r(rot.a_to_q(np.array([0.3, -0.4, 0.2])))
    base[:3, 3] = [0.5, 0.1, -0.2]
    sk = Skeleton(names=tuple(f"j{i}" for i in range(6)), parents=np.array([-1, 0, 1, 2, 1, 4]),
                  offsets=np.array([[0, 1, 0], [0, -0.4, 0.1], [0.05, -0.45, 0], [0, -0.4, 0.05], [0.3, 0, 0],
                                    [0.2, 0.1, 0]], float),
                  rest_scale=np.array([[1, 1, 1], [1.2, 0.9, 1.1], [0.8, 1.0, 1.3], [1, 1, 1], [1, 1, 1], [1, 1, 1]],
                                      float), base=base)
    q = rot.q_normalize(rng.normal(0, 0.3, (frames, 6, 3)) @ np.eye(3, 4) + [0, 0, 0, 1])
    root = rng.normal(0, 0.1, (frames, 3)) + [0, 1, 0]
    lp = np.broadcast_to(sk.offsets, (frames, 6, 3)) + rng.normal(0, 0.02, (frames, 6, 3))
    return sk, q, root, lp


def test_chain_ik_from_the_root_with_scales_equals_the_reference():
    rng = np.random.default_rng(1)
    sk, q, root, lp = _scaled_rig(rng)
    chain = (0, 1, 2, 3)
    end = kinematics.fk(sk, q, root, local_pos=lp)[0][:, 3]
    target = end + rng.normal(0, 0.15, end.shape)
    got = kinematics.chain_ik(sk, q, root, chain, target, local_pos=lp)
    want = ref.chain_ik(sk, q, root, chain, target, local_pos=lp)
    assert np.abs(got - want).max() <= 1e-9
    after = kinematics.fk(sk, got, root, local_pos=lp)[0][:, 3]
    assert np.linalg.norm(after - target, axis=-1).mean() < 0.2 * np.linalg.norm(end - target, axis=-1).mean()
    assert np.array_equal(got[:, 4:], q[:, 4:])  # the side branch keeps its locals


def test_chains_ik_on_limbs_that_share_joints_solves_them_in_turn():
    rng = np.random.default_rng(2)
    sk, q, root, lp = _scaled_rig(rng)
    chains = [(1, 2, 3), (0, 1, 4, 5)]  # both turn joint 1
    f = len(q)
    active = rng.random((2, f)) < 0.7
    pos = kinematics.fk(sk, q, root, local_pos=lp)[0]
    targets = np.stack([pos[:, ch[-1]] + rng.normal(0, 0.1, (f, 3)) for ch in chains])
    want = np.array(q)
    for c, ch in enumerate(chains):
        on = active[c]
        want[on] = ref.chain_ik(sk, want[on], root[on], ch, targets[c, on], local_pos=lp[on])
    got = kinematics.chains_ik(sk, q, root, chains, targets, active, local_pos=lp)
    assert np.abs(got - want).max() <= 1e-9
    assert np.abs(got - q).max() > 1e-2


def test_skeleton_cached_computes_once_per_skeleton_and_forgets_it():
    import gc

    from motions_runtime import contacts
    from motions_runtime.skeleton import Skeleton

    calls = []

    @contacts.skeleton_cached
    def joints_plus(sk, k):
        calls.append(k)
        return sk.num_joints + k

    sk = read_gltf(CHARACTERS["wuson-walk"]).skeleton
    assert joints_plus(sk, 1) == joints_plus(sk, 1) == sk.num_joints + 1
    assert joints_plus(sk, 2) == sk.num_joints + 2
    assert calls == [1, 2]
    twin = Skeleton(sk.names, sk.parents, sk.offsets, sk.rest_rot, sk.rest_scale, sk.base, sk.unit)
    joints_plus(twin, 1)  # another skeleton object: found again
    assert calls == [1, 2, 1]
    assert contacts.ground_joints(twin) == contacts.ground_joints.__wrapped__(twin) != ()
    held = len(contacts._PER_SKELETON)
    del twin
    gc.collect()
    assert len(contacts._PER_SKELETON) == held - 1
