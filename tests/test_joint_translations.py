"""Animated translations of joints other than 0 (``Motion.translated`` / ``joint_pos``,
``FeatureLayout.translated``): every channel a source animates is read, encoded, learned
and written back."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from conftest import REPO
from gltf_validator import validate

from motions_runtime import rotations as rot
from motions_runtime.errors import MotionsError, SkeletonError
from motions_runtime.features import FeatureLayout, character_length, features_to_motion, motion_to_features
from motions_runtime.formats.gltf import add_animations, read_gltf
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

ZEROAD = REPO / "data" / "characters" / "zeroad"


def _skeleton() -> Skeleton:
    """pelvis (root), spine, l_leg / r_leg (children of the pelvis), l_foot / r_foot, and
    'prop', a second root; under a base that turns and lifts the whole rig."""
    names = ("pelvis", "spine", "l_leg", "l_foot", "r_leg", "r_foot", "prop")
    parents = np.array([-1, 0, 0, 2, 0, 4, -1])
    offsets = np.array([[0, 1, 0], [0, .3, 0], [.1, 0, 0], [0, -.5, 0], [-.1, 0, 0], [0, -.5, 0], [.4, 1, 0]])
    base = rot.trs_to_matrix(np.array([0.5, 0.2, -1.0]), rot.axis_angle_q(np.array([0, 1.0, 0]), 0.7), np.ones(3))
    return Skeleton(names, parents, offsets, base=base)


def _motion(rng, frames: int = 20) -> Motion:
    """Random rotations, a travelling root, an animated leg translation (l_leg, 2) and a
    second root that follows the pelvis with a bob (prop, 6)."""
    sk = _skeleton()
    q = rot.q_normalize(np.tile([0, 0, 0, 1.0], (frames, sk.num_joints, 1)) + 0.2 * rng.normal(size=(frames, 7, 4)))
    t = np.arange(frames) / 30
    root = np.stack([0.8 * t, 1 + 0.05 * np.sin(6 * t), 0.1 * t], -1)
    leg = sk.offsets[2] + np.stack([0.02 * np.sin(9 * t), 0.03 * np.cos(9 * t), np.zeros(frames)], -1)
    prop = root + np.array([0.4, 0.0, 0.0]) + np.stack([np.zeros(frames), 0.1 * np.sin(5 * t), np.zeros(frames)], -1)
    return Motion(sk, q, root, 30.0, "walk", (2, 6), np.stack([leg, prop], axis=1))


# ================================================================== Motion and FK
def test_motion_validates_and_fk_uses_the_translations(rng):
    m = _motion(rng)
    sk = m.skeleton
    loc = m.local_translations()
    assert loc.shape == (20, 7, 3)
    assert np.allclose(loc[:, 0], m.root_pos) and np.allclose(loc[:, 2], m.joint_pos[:, 0])
    assert np.allclose(loc[:, 1], sk.offsets[1]) and np.allclose(loc[:, 6], m.joint_pos[:, 1])
    pos = m.positions(world=False)
    assert np.allclose(pos[:, 6], m.joint_pos[:, 1])                   # a root's translation is its position
    still = m.without_joint_translations()
    assert still.translated == () and still.joint_pos is None
    assert np.allclose(still.positions(world=False)[:, 6], sk.offsets[6])
    assert np.allclose(still.positions()[:, :2], m.positions()[:, :2])  # joints above the change agree
    for bad in (dict(translated=(0,), joint_pos=np.zeros((20, 1, 3))), dict(translated=(2, 2), joint_pos=np.zeros((20, 2, 3))),
                dict(translated=(7,), joint_pos=np.zeros((20, 1, 3))), dict(translated=(2,), joint_pos=None),
                dict(translated=(2,), joint_pos=np.zeros((19, 1, 3))), dict(translated=(), joint_pos=np.zeros((20, 1, 3)))):
        with pytest.raises(SkeletonError):
            Motion(sk, m.local_rot, m.root_pos, 30.0, **bad)


def test_time_and_space_operations_carry_the_translations(rng):
    m = _motion(rng, 31)
    half = m.resample(15.0)
    assert half.translated == m.translated and half.num_frames == 16
    assert np.allclose(half.joint_pos, m.joint_pos[::2])
    sl = m.slice(4, 10)
    assert np.allclose(sl.joint_pos, m.joint_pos[4:10]) and sl.translated == (2, 6)
    assert [w.num_frames for w in m.windows(10, 10)] == [10, 10, 10]
    # mirroring moves the leg's translation to the other leg, and twice is the identity
    mir = m.mirrored()
    assert mir.translated == (4, 6)
    np.testing.assert_allclose(mir.joint_pos[:, 0] - m.skeleton.offsets[4],
                               (m.joint_pos[:, 0] - m.skeleton.offsets[2]) * [-1, 1, 1], atol=1e-12)
    back = mir.mirrored()
    assert back.translated == m.translated
    np.testing.assert_allclose(back.joint_pos, m.joint_pos, atol=1e-12)


# ================================================================== features
def test_features_round_trip_with_translated_joints(rng):
    m = _motion(rng)
    lay = FeatureLayout.for_motion(m)
    assert lay.translated == (2, 6) and lay.dim == 7 * 6 + 3 + 6
    assert lay.trans == slice(45, 51) and lay.root == slice(42, 45) and lay.root_net_dim == 9
    L = character_length(m.skeleton)
    x = motion_to_features(m, L, lay)
    assert x.shape == (20, lay.dim)
    # the second root is encoded relative to joint 0: its constant 0.4 offset, not its path
    np.testing.assert_allclose(x[:, 48] * L, 0.4, atol=1e-6)
    w0 = m.positions()[0, 0]
    back = features_to_motion(x, m.skeleton, 30.0, L, start_xz=(w0[0], w0[2]), layout=lay)
    assert back.translated == m.translated
    np.testing.assert_allclose(back.positions(), m.positions(), atol=1e-5)
    np.testing.assert_allclose(back.joint_pos, m.joint_pos, atol=1e-5)
    # in place: the second root stays with the pelvis
    still = features_to_motion(x, m.skeleton, 30.0, L, root_motion=False, layout=lay)
    np.testing.assert_allclose(still.joint_pos[:, 1] - still.root_pos, m.joint_pos[:, 1] - m.root_pos, atol=1e-5)
    # without a layout: today's J*6+3 channels, which ignore the translations
    plain = motion_to_features(m, L)
    assert plain.shape == (20, 45)
    np.testing.assert_array_equal(plain, x[:, :45])
    assert features_to_motion(plain, m.skeleton, 30.0, L).translated == ()
    with pytest.raises(MotionsError, match="51"):
        features_to_motion(plain, m.skeleton, 30.0, L, layout=lay)
    # a layout joint the clip does not animate is encoded at its rest offset
    rest = motion_to_features(m.without_joint_translations(), L, lay)
    np.testing.assert_allclose(rest[:, 45:48] * L, np.broadcast_to(m.skeleton.offsets[2], (20, 3)), atol=1e-6)


def test_layout_dict_round_trip_and_old_manifests():
    lay = FeatureLayout(7, translated=(2, 6))
    assert FeatureLayout.from_dict(json.loads(json.dumps(lay.to_dict()))) == lay
    old = {"num_joints": 7, "root_channels": ["vx", "vz", "y"], "rot_repr": "r6", "dim": 45}   # before 'translated'
    assert FeatureLayout.from_dict(old) == FeatureLayout(7) and FeatureLayout.from_dict(old).translated == ()
    with pytest.raises(MotionsError, match="dim"):
        FeatureLayout.from_dict(lay.to_dict() | {"dim": 45})
    for bad in ((0,), (3, 2), (7,), ("x",)):
        with pytest.raises(MotionsError, match="translated"):
            FeatureLayout(7, translated=bad)


# ================================================================== glTF
def _glb_json(path) -> dict:
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n])


def test_gltf_animated_non_root_translation_reads_converts_and_writes_back(tmp_path):
    """A 0 A.D. hawk: its leg/tail translations are read, survive the features, and are
    written back as translation channels on the same nodes, validator-clean."""
    src = ZEROAD / "hawk.glb"
    ch = read_gltf(src)
    m = ch.animations["flight"]
    assert len(m.translated) >= 1 and 0 not in m.translated
    # the file's own channels for those joints
    doc = _glb_json(src)
    anim = next(a for a in doc["animations"] if a["name"] == "flight")
    targets = {(c["target"]["node"], c["target"]["path"]) for c in anim["channels"]}
    assert all((ch.joint_nodes[j], "translation") in targets for j in m.translated)
    L = character_length(m.skeleton)
    lay = FeatureLayout.for_motion(m)
    w0 = m.positions()[0, 0]
    conv = features_to_motion(motion_to_features(m, L, lay), m.skeleton, m.fps, L, start_xz=(w0[0], w0[2]),
                              layout=lay, name="flight_copy")
    np.testing.assert_allclose(conv.joint_pos, m.joint_pos, atol=1e-5 * L)
    out = add_animations(src, tmp_path / "hawk_copy.glb", [conv])
    again = read_gltf(out).animations["flight_copy"]
    assert again.translated == m.translated
    np.testing.assert_allclose(again.joint_pos, m.joint_pos, atol=1e-5 * L)
    np.testing.assert_allclose(again.positions(), m.positions(), atol=1e-4 * L)
    new = next(a for a in _glb_json(out)["animations"] if a["name"] == "flight_copy")
    written = {(c["target"]["node"], c["target"]["path"]) for c in new["channels"]}
    assert {(ch.joint_nodes[j], "translation") for j in m.translated} <= written
    assert len(written) == len(new["channels"])                        # one channel per (node, path)
    report = validate(out)
    assert report["numErrors"] == 0, report["errors"][:5]


def test_synthetic_glb_with_joint_translations_round_trips(tmp_path, rng):
    from motions_runtime.formats.glb_character import make_character_glb

    m = _motion(rng)
    out = make_character_glb(m.skeleton, [m], tmp_path / "rig.glb", to_metres=False)
    back = read_gltf(out).animations["walk"]
    assert back.translated == (2, 6)
    np.testing.assert_allclose(back.joint_pos, m.joint_pos, atol=1e-6)
    np.testing.assert_allclose(back.positions(), m.positions(), atol=1e-5)
    assert validate(out)["numErrors"] == 0


def test_constant_rest_translation_channels_are_not_animation(tmp_path, rng):
    """Channels that hold a joint's rest offset (most assimp exports key every node) add
    nothing: Wuson has none that move."""
    ch = read_gltf(REPO / "data" / "characters" / "wuson" / "Testwuson.glb")
    assert all(m.translated == () for m in ch.animations.values())


# ================================================================== training
HAWK = ZEROAD / "hawk.glb"


@pytest.fixture(scope="module")
def hawk_run(tmp_path_factory, tiny_style_model):
    """A 3-step tiny-preset run (``motions-train character``) on the 0 A.D. hawk's flight
    (4 animated joint translations)."""
    import torch

    from motions_training.cli import main as train_main
    from motions_training.train_character import PromptSet

    torch.manual_seed(0)
    run = tmp_path_factory.mktemp("hawk") / "run"
    assert train_main(["character", str(HAWK), "--animation", "flight", "--out", str(run), "--style-model",
                       str(tiny_style_model), "--config", "tiny", "--steps", "3", "--batch", "2"]) == 0
    motion = read_gltf(HAWK).animations["flight"]
    return run, run / "model.safetensors", motion, PromptSet.load(run / "prompts.npz")


def _translation_nodes(path, name: str) -> set[int]:
    anim = next(a for a in _glb_json(path)["animations"] if a["name"] == name)
    return {c["target"]["node"] for c in anim["channels"] if c["target"]["path"] == "translation"}


@pytest.mark.slow
def test_tiny_training_on_a_0ad_animal_learns_and_writes_its_translations(tmp_path, hawk_run, tiny_style_model):
    """The model's layout holds the hawk's animated translations, its samples carry them,
    and the written glb has those channels."""
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import load_character_model, sample_character
    from motions_training.tsd_model import TSDConfig

    _, path, motion, prompts = hawk_run
    sm, _ = load_checkpoint(tiny_style_model)
    model, extra = load_character_model(path, sm)
    lay = extra.spec.layout
    assert lay.translated == motion.translated and model.config.translated == motion.translated
    assert model.config.char_dim == lay.dim == motion.skeleton.num_joints * 6 + 3 + 3 * len(motion.translated)
    assert model.root_net.convs[-1].out_channels == 3 + 3 * len(motion.translated)
    assert TSDConfig.from_dict(json.loads(json.dumps(model.config.to_dict()))) == model.config
    ms = sample_character(model, extra, prompts.bank.f_p[0], prompts.bank.mu[0], prompts.bank.sigma[0],
                          frames=20, variations=2, steps=2)
    assert all(m.translated == motion.translated and np.all(np.isfinite(m.joint_pos)) for m in ms)
    out = add_animations(HAWK, tmp_path / "hawk_new.glb", ms, ["new_0", "new_1"])
    ch = read_gltf(out)
    for n in ("new_0", "new_1"):
        assert ch.animations[n].translated == motion.translated
    # the animated joints' channels, and joint 0's root motion
    assert _translation_nodes(out, "new_0") == {ch.joint_nodes[j] for j in (0,) + motion.translated}
    assert validate(out)["numErrors"] == 0


@pytest.mark.slow
def test_exported_bundle_stylizes_with_the_translations(tmp_path, hawk_run, encoders_dir):
    """motions-export bundle carries the layout into the manifest; the torch-free runtime
    decodes the translation channels and writes them."""
    from motions_export.cli import main as export_main
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.stylize import Prompt, stylize, write_outputs

    run, _, motion, _ = hawk_run
    bundle = tmp_path / "bundle"
    assert export_main(["--threads", "1", "bundle", str(run), "--out", str(bundle), "--encoders",
                        str(encoders_dir)]) == 0
    man = load_bundle_manifest(bundle)
    assert man.build_layout().translated == motion.translated
    walk = REPO / "data" / "human" / "deepmimic" / "humanoid3d_walk.txt"
    ms = stylize(HAWK, bundle, Prompt.motion(walk), frames=16, variations=2, seed=0, steps=3,
                 encoders_dir=encoders_dir)
    assert all(m.translated == motion.translated for m in ms)
    out = write_outputs(HAWK, ms, tmp_path / "hawk_styled.glb", name="styled")[0]
    ch = read_gltf(out)
    assert ch.animations["styled_0"].translated == motion.translated
    assert {ch.joint_nodes[j] for j in motion.translated} <= _translation_nodes(out, "styled_0")
    assert validate(out)["numErrors"] == 0
