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
