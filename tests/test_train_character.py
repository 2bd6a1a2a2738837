"""A CI-sized smoke run of stage 2 on Wuson: train a few steps (tiny config), sample two
variations twice the source length, and write a validator-clean glb that keeps the
original animations."""

import json

import numpy as np
import pytest
import torch

from conftest import REPO
from gltf_validator import validate

pytestmark = pytest.mark.slow

WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"


@pytest.fixture(scope="module")
def style_model(tiny_style_model):
    """A randomly initialised tiny style model with real canonical feature statistics."""
    return tiny_style_model


def test_character_smoke_run_trains_samples_and_writes_glb(tmp_path, style_model):
    from motions_runtime.formats.gltf import read_gltf
    from motions_training.cli import main

    torch.set_num_threads(2)
    run = tmp_path / "wuson"
    assert main(["character", str(WUSON), "--animation", "Wuson_Walk", "--out", str(run), "--style-model",
                 str(style_model), "--config", "tiny", "--steps", "3", "--batch", "2"]) == 0
    for f in ("config.json", "checkpoint.safetensors", "model.safetensors", "prompts.npz", "log.jsonl"):
        assert (run / f).exists(), f
    logs = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    assert logs[-1]["step"] == 3 and all(np.isfinite(v) for v in logs[-1].values())
    # the default objective (style_target="body_parts") is Eq. 8's x0-MSE on both branches only
    assert logs[-1]["con"] > 0 and logs[-1]["eng"] == 0 and logs[-1]["sty"] == 0 and logs[-1]["cpu"] > 0
    assert json.loads((run / "config.json").read_text())["train"]["style_target"] == "body_parts"

    out = tmp_path / "wuson_old.glb"
    before = WUSON.read_bytes()
    assert main(["sample", str(run), "--style", "an old man walking", "-o", str(out), "--variations", "2",
                 "--steps", "4", "--seed", "3"]) == 0
    assert WUSON.read_bytes() == before
    ch = read_gltf(out)
    src = read_gltf(WUSON)
    assert set(src.animations) < set(ch.animations)
    new = [ch.animations[n] for n in ("stylized_0", "stylized_1")]
    walk_frames = src.animations["Wuson_Walk"].num_frames
    assert all(m.num_frames == 2 * walk_frames for m in new)
    assert ch.skeleton.same_topology(src.skeleton)
    assert not np.allclose(new[0].local_rot, new[1].local_rot)  # seeds differ between variations
    report = validate(out)
    assert report["numErrors"] == 0, report["errors"][:5]
    # never onto the input
    assert main(["sample", str(run), "--style", "sad", "-o", str(WUSON)]) == 2


def test_losses_vanish_on_their_targets_and_are_positive_otherwise():
    from motions_runtime.bodyparts import body_parts
    from motions_runtime.features import FeatureLayout
    from motions_runtime.formats.gltf import read_gltf
    from motions_training.style_model import CONFIGS, StyleModel
    from motions_training.train_character import part_deviation, tsd_losses
    from motions_training.tsd_model import TSDOutput

    torch.manual_seed(0)
    sk = read_gltf(WUSON).skeleton
    lay = FeatureLayout(sk.num_joints)
    sm = StyleModel(CONFIGS["tiny"]).eval()
    pm = torch.tensor(body_parts(sk).matrix(), dtype=torch.float32)
    mean, std = torch.zeros(lay.dim), torch.ones(lay.dim)
    x0 = torch.randn(2, 12, lay.dim)
    f_om = torch.randn(2, 12, 23, sm.config.dim)
    with torch.no_grad():
        f_p = sm.encoder(sm.decoder.head(f_om))[0]
    r6 = x0[..., lay.rot].unflatten(-1, (lay.num_joints, 6))
    target = part_deviation(r6, pm)
    with torch.no_grad():
        zero = tsd_losses(TSDOutput(x0, x0, f_om), x0, target, f_p, sm, lay, mean, std, pm)
        assert all(float(v) < 1e-10 for v in zero)
        other = tsd_losses(TSDOutput(x0 + 0.1, -x0, f_om * 2), x0, target, f_p, sm, lay, mean, std, pm)
        assert all(float(v) > 0 for v in other)


def _armless_biped():
    """A nine-joint biped with no arms: pelvis, spine, head and two three-joint legs."""
    from motions_runtime.skeleton import Skeleton

    names = ("pelvis", "spine", "head", "thigh_L", "shin_L", "foot_L", "thigh_R", "shin_R", "foot_R")
    offsets = np.array([[0, 1, 0], [0, .3, 0], [0, .3, 0], [.1, 0, 0], [0, -.45, 0], [0, -.45, 0],
                        [-.1, 0, 0], [0, -.45, 0], [0, -.45, 0]], dtype=np.float64)
    return Skeleton(names, np.array([-1, 0, 1, 0, 3, 4, 0, 6, 7]), offsets)


def test_transfer_loss_asks_for_the_styles_posture_shift():
    """L_tr is 0 when the stylised branch shifts the body parts exactly by the style's Δ,
    positive otherwise, reaches the stylised branch only, and ignores the parts a character
    lacks (arms here); the canonical axes are a rotation (identity for SMPL)."""
    from motions_runtime.canonical import canonical_skeleton
    from motions_runtime.features import FeatureLayout, motion_to_features
    from motions_runtime.formats import load_motion
    from motions_runtime.motion import Motion
    from motions_training.train_character import TransferLoss, canonical_axes
    from motions_training.tsd_model import TSDOutput

    chicken = load_motion(WUSON.parents[1] / "zeroad" / "chicken.glb", "walk").skeleton
    axes = canonical_axes(chicken)
    assert np.allclose(axes @ axes.T, np.eye(3), atol=1e-6) and np.linalg.det(axes) > 0
    assert np.allclose(canonical_axes(canonical_skeleton()), np.eye(3))

    sk = _armless_biped()
    loss = TransferLoss(sk, 1.0)
    assert loss.mask[:, 0].tolist() == [1.0, 0.0, 0.0, 1.0, 1.0]        # torso, no arms, legs
    lay = FeatureLayout(sk.num_joints)
    still = Motion(sk, np.tile([0, 0, 0, 1.0], (12, sk.num_joints, 1)), np.zeros((12, 3)), 30.0)
    x0 = torch.from_numpy(motion_to_features(still, 1.0).astype(np.float32))[None]
    mean, std = torch.zeros(lay.dim), torch.ones(lay.dim)
    zero = torch.zeros(1, 5, 3)
    assert float(loss(TSDOutput(x0, x0, None), mean, std, zero)) < 1e-12

    # bend every joint a little in the stylised branch: the parts move, the loss sees it
    styled = x0.clone()
    bend = 0.2 * torch.randn(lay.num_joints * 6, generator=torch.Generator().manual_seed(0))
    styled[..., lay.rot] = styled[..., lay.rot] + bend
    shift = loss.parts(styled) - loss.parts(x0)
    assert float(shift[:, 3:].abs().sum()) > 0                            # the legs moved
    assert float(shift[:, 1:3].abs().sum()) == 0                          # no arms, no arm shift
    assert float(loss(TSDOutput(x0, styled, None), mean, std, shift)) < 1e-10
    arms = shift.clone()
    arms[:, 1:3] += 5.0                                                    # a Δ on parts it lacks
    assert float(loss(TSDOutput(x0, styled, None), mean, std, arms)) < 1e-10
    styled.requires_grad_(True)
    content = x0.clone().requires_grad_(True)
    moved = loss(TSDOutput(content, styled, None), mean, std, zero)
    assert float(moved.detach()) > 0
    moved.backward()
    assert float(styled.grad.abs().sum()) > 0 and content.grad is None


@pytest.mark.parametrize("character", ["horse", "wuson"])
def test_foot_loss_decodes_the_feet_as_the_runtime_does(character):
    """FootLoss's displacements are the world foot steps of ``features_to_motion``'s clip
    (root travel + FK, ``skeleton.base`` included) per second in character lengths; the
    loss is 0 on the target, positive for a root that slides, and counts only frames where
    the target's foot is planted at both ends of the step."""
    from motions_runtime.contacts import ground_joints
    from motions_runtime.features import FeatureLayout, NormStats, features_to_motion
    from motions_runtime.formats import load_motion
    from motions_runtime.motion import Motion
    from motions_training.train_character import FootLoss, clip_contacts, source_features

    path, anim = ((WUSON.parents[1] / "zeroad" / "horse.glb", "walk") if character == "horse"
                  else (WUSON, "Wuson_Walk"))
    motion = load_motion(path, anim)
    feats, unit = source_features(motion, 30.0)
    sk = motion.skeleton
    lay = FeatureLayout.for_motion(motion)
    feet = ground_joints(sk)                                 # as training: the forefeet too
    assert len(feet) == 4
    stats = NormStats.fit([feats])
    xn = stats.normalize(feats).astype(np.float32)
    loss = FootLoss(sk, unit, lay, feet, 30.0)
    mean, std = torch.tensor(stats.mean, dtype=torch.float32), torch.tensor(stats.std, dtype=torch.float32)

    m = features_to_motion(feats, sk, 30.0, unit, layout=lay)
    pos = Motion(sk, m.local_rot, m.root_pos, 30.0).positions()[:, list(feet)]        # (F, K, 3) world
    want = np.diff(pos, axis=0) * 30.0 / unit
    got = loss.displacements(torch.from_numpy(feats.astype(np.float32))[None])[0].numpy()
    assert np.allclose(got, want, atol=2e-3 * np.abs(want).max())

    contact = clip_contacts(xn, stats, sk, 30.0, unit, lay, feet)
    assert contact.shape == (feats.shape[0], len(feet)) and 0 < contact.mean() < 1
    x0 = torch.from_numpy(xn)[None]
    c = torch.from_numpy(contact)[None]
    assert float(loss(x0, x0, mean, std, c)) < 1e-10
    slide = x0.clone()
    slide[..., lay.root.start] += 0.5                        # the root travels further each frame
    assert float(loss(slide, x0, mean, std, c)) > 0
    assert float(loss(slide, x0, mean, std, torch.zeros_like(c))) == 0   # no stance, no term
    # a per-sample weight (foot_weighting "signal": ᾱ_t) scales a sample's share, without renormalising
    two, c2 = torch.cat([slide, slide]), torch.cat([c, c])
    full = float(loss(slide, x0, mean, std, c))
    half = float(loss(two, torch.cat([x0, x0]), mean, std, c2, torch.tensor([1.0, 0.0])))
    assert half == pytest.approx(full / 2, rel=1e-5)
    assert float(loss(slide, x0, mean, std, c, torch.zeros(1))) == 0
    # foot_grad "joints": the same value, and the gradient reaches the rotations, not the root
    for detached in (False, True):
        p = slide.clone().requires_grad_(True)
        v = loss(p, x0, mean, std, c, root_detached=detached)
        assert float(v) == pytest.approx(full, rel=1e-6)
        v.backward()
        assert float(p.grad[..., lay.rot].abs().sum()) > 0
        assert (float(p.grad[..., lay.root].abs().sum()) == 0) == detached


def test_foot_and_root_settings_are_checked():
    from motions_runtime.errors import MotionsError
    from motions_training.train_character import FOOT_GRADS, FOOT_WEIGHTINGS, CharacterTrainConfig

    assert CharacterTrainConfig().foot_weighting == "uniform" and set(FOOT_WEIGHTINGS) == {"signal", "uniform"}
    assert CharacterTrainConfig().foot_grad == "all" and set(FOOT_GRADS) == {"joints", "all"}
    assert CharacterTrainConfig().root_weight == 10.0
    with pytest.raises(MotionsError, match="foot_weighting must be one of"):
        CharacterTrainConfig(foot_weighting="snr")
    with pytest.raises(MotionsError, match="foot_grad must be one of"):
        CharacterTrainConfig(foot_grad="root")
    with pytest.raises(MotionsError, match="root_weight must be a positive number"):
        CharacterTrainConfig(root_weight=0.0)


def test_channel_mse_weighs_the_root_channels():
    from motions_training.train_character import channel_mse

    g = torch.Generator().manual_seed(0)
    pred, x0 = torch.randn(2, 5, 9, generator=g), torch.randn(2, 5, 9, generator=g)
    ones = torch.ones(9)
    assert float(channel_mse(pred, x0, ones)) == pytest.approx(float(torch.nn.functional.mse_loss(pred, x0)))
    w = ones.clone()
    w[6:] = 10.0                                        # a "root" of three channels, ×10
    off = x0.clone()
    off[..., 6:] += 1.0                                 # an error of 1 on the root channels only
    assert float(channel_mse(off, x0, w)) == pytest.approx(30.0 / 36.0)
    assert float(channel_mse(off, x0, ones)) == pytest.approx(3.0 / 9.0)
