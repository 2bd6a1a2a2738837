"""train_character's training crops (inside the clip, or wrapping across a loop's seam) and its
swing-amplitude term."""

import numpy as np
import pytest

from motions_runtime import rotations as rot
from motions_runtime.canonical import canonical_skeleton
from motions_runtime.motion import Motion

from motions_training.train_character import CharacterTrainConfig, ClipSampler, clip_loops


def _swing(period: float, frames: int) -> Motion:
    sk = canonical_skeleton()
    ang = 0.4 * np.sin(2 * np.pi * np.arange(frames) / period)
    q = rot.a_to_q(np.stack([ang, 0 * ang, 0 * ang], -1))
    local = rot.q_mul(np.broadcast_to(sk.rest_rot[None], (frames, sk.num_joints, 4)), q[:, None])
    return Motion(sk, local, np.zeros((frames, 3)), 30.0)


def _crops(cyclic: bool, n: int = 40, t: int = 24, draws: int = 200) -> np.ndarray:
    cfg = CharacterTrainConfig(crop=t, resize_min=1.0, resize_max=1.0)       # no resize: whole-frame steps
    x = np.arange(n, dtype=np.float32)[:, None]                                 # feature = frame index
    s = ClipSampler(x, cfg, np.random.default_rng(0), cyclic)
    return np.stack([s.crop(x, s.crop_length())[:, 0] for _ in range(draws)])  # (draws, t)


def test_crops_inside_the_clip_never_hold_the_seam():
    c = _crops(False, t=24)
    assert c.shape[1] == int(40 * 0.75) or c.shape[1] == 24
    assert np.all(np.diff(c, axis=1) > 0)                                       # frame after frame, no wrap
    assert c[:, 0].max() <= 40 - 24                                            # so every crop starts early


def test_cyclic_crops_start_anywhere_and_run_across_the_seam():
    c = _crops(True, t=24)
    wrapped = np.any(np.diff(c, axis=1) < 0, axis=1)
    assert 0.3 < wrapped.mean() < 0.9                                           # many crops hold the seam
    assert c[:, 0].max() > 30 and c[:, 0].min() < 5                            # any phase


def test_a_cyclic_crop_of_a_periodic_clip_is_that_cycle_continued():
    n, t = 40, 64                                                               # longer than the clip
    cfg = CharacterTrainConfig(crop=t, resize_min=0.75, resize_max=1.25)
    x = np.stack([np.sin(2 * np.pi * np.arange(n) / n), np.cos(2 * np.pi * np.arange(n) / n)], 1)
    s = ClipSampler(x.astype(np.float32), cfg, np.random.default_rng(1), cyclic=True)
    for _ in range(20):
        c = s.crop(x, t)                                                        # (t, 2)
        assert c.shape == (t, 2)
        phase = np.unwrap(np.arctan2(c[:, 0], c[:, 1]))                         # the cycle's phase per frame
        step = np.diff(phase)
        # one constant speed (the resize) all along, across the seam too: no jump back
        assert np.all(step > 0) and np.ptp(step) < 0.02 * step.mean() + 1e-3
        assert 2 * np.pi / n / 1.25 - 1e-3 < step.mean() < 2 * np.pi / n / 0.75 + 1e-3       # frames x 1/scale


def test_a_whole_cycle_loops_and_half_a_cycle_does_not():
    assert clip_loops(_swing(40, 40))             # frame 40 would be frame 0 again
    assert not clip_loops(_swing(40 / 0.75, 40))  # three quarters of a cycle: its ends are far apart


def test_amplitude_loss_asks_for_the_targets_swing_size_and_speed():
    import torch

    from motions_training.train_character import amplitude_loss

    t = torch.linspace(0, 2 * np.pi, 48)
    x0 = torch.stack([torch.sin(t), 2 * torch.cos(t)], -1)[None]                # (1, T, 2)
    assert float(amplitude_loss(x0, x0)) == 0.0
    assert float(amplitude_loss(x0 + 3.0, x0)) < 1e-10                           # blind to an offset
    still = x0.mean(1, keepdim=True).expand_as(x0)                               # the crop's mean pose
    dx = x0[:, 1:] - x0[:, :-1]
    r = x0.std(1).mean() / dx.std(1).mean()
    want = float((x0.std(1) ** 2).mean() + ((r * dx.std(1)) ** 2).mean())         # no swing, no speed
    assert float(amplitude_loss(still, x0)) == pytest.approx(want, rel=1e-5)
    assert float(amplitude_loss(0.5 * x0, x0)) < float(amplitude_loss(still, x0))
    # the same swing twice as fast has the target's size but not its speed
    fast = torch.stack([torch.sin(2 * t), 2 * torch.cos(2 * t)], -1)[None]
    assert float(amplitude_loss(fast, x0)) > 0.5 * float(((r * dx.std(1)) ** 2).mean())
