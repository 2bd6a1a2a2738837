"""The SinMDM baseline (Raab et al. 2023): a single-motion diffusion model on the
character's own features, with stylisation by ILVR harmonisation (paper §4.2 baselines,
DESIGN §10).

    x_s (B, T, N·6+3), s (B,) ─► QnA denoiser (the same ``QnADenoiserEncoder`` as TSD's
    diffusion encoder, its output width = N·6+3) ─► x̂0 (B, T, N·6+3)

No canonical space, no style input. Two uses in the evaluation:

- **SinMDM**: trained on the *style* motion retargeted to the character
  (``motions_runtime.retarget.retarget_from_canonical``); at sampling the source clip is
  the ILVR reference (``motions_runtime.diffusion.ilvr_guide``): the sample's low
  frequencies follow the source, its high frequencies are the style motion's.
- **SinMDM\\***: trained on the source clip only, sampled without a reference (it cannot
  express a style; paper Table 1).

Training uses the stage-2 loop's data pipeline (``ClipSampler``: random crops resized
×0.75-1.25), cosine schedule, x0 prediction and the loop toolkit
(:mod:`motions_training.loop`: noising, AdamW, LR schedule, clipping, EMA, budget, run
writer), with the same
:class:`~motions_training.train_character.CharacterTrainConfig` budget fields (steps,
batch, crop, lr, warmup, ema, seed, max_minutes), so a baseline gets the same budget as
the TSD model it is compared with.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from motions_runtime import diffusion as dif
from motions_runtime.bodyparts import body_parts
from motions_runtime.features import FeatureLayout, NormStats, features_to_motion
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton
from motions_runtime.spec import MIN_FRAMES, CharacterSpec

from motions_training import loop as L
from motions_training.qna import QnAConfig, QnADenoiserEncoder
from motions_training.train_character import (CharacterCheckpoint, CharacterTrainConfig, CharacterTrainError,
                                              ClipSampler, _check_clip, model_fps, read_safetensors,
                                              source_features)
from motions_training.tsd_model import TSD_PRESETS

log = logging.getLogger(__name__)


class SinMDMModel(nn.Module):
    """QnA denoiser predicting x0 in the character's feature space:
    forward(x_s (B, T, D), s (B,) float) → x̂0 (B, T, D)."""

    def __init__(self, qna: QnAConfig):
        super().__init__()
        self.config = qna
        self.net = QnADenoiserEncoder(qna)

    @classmethod
    def for_skeleton(cls, skeleton: Skeleton, preset: str = "cpu", layout: FeatureLayout | None = None
                     ) -> "SinMDMModel":
        """The QnA sizes of the TSD ``preset`` (same encoder as TSD), output = ``layout.dim``
        (default ``FeatureLayout(N)``: N·6+3)."""
        d = (layout or FeatureLayout(skeleton.num_joints)).dim
        q = dict(TSD_PRESETS[preset]["qna"])
        return cls(QnAConfig(in_dim=d, out_dim=d, **q))

    def forward(self, x_s: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return self.net(x_s, s)


#: the checkpoint format this module writes; ``/1`` (flat metadata, before the spec) is read too
SINMDM_FORMAT = "motions-sinmdm/2"
_SINMDM_LEGACY_FORMAT = "motions-sinmdm/1"


def load_sinmdm(path: Path) -> tuple[SinMDMModel, CharacterCheckpoint]:
    """A trained SinMDM model (EMA weights) and its :class:`CharacterCheckpoint`."""
    fmt, config, extra, state = read_safetensors(path, (SINMDM_FORMAT, _SINMDM_LEGACY_FORMAT))
    model = SinMDMModel(QnAConfig(**config))
    model.load_state_dict(state)
    return model, CharacterCheckpoint.from_header(path, fmt, extra, _SINMDM_LEGACY_FORMAT)


def train_sinmdm(run: Path, motion: Motion, cfg: CharacterTrainConfig, *, source: dict | None = None,
                 progress: Callable[[int, int, dict], None] | None = None) -> Path:
    """Train SinMDM on ``motion`` (the character's skeleton) in ``run``; returns
    ``model.safetensors`` (EMA weights). Loss: ‖x0 − x̂0‖² (SinMDM's x0 objective).
    Runs under ``torchrun`` as :func:`~motions_training.train_character.train_character`."""
    dist = L.Dist.from_env()
    run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    fps = model_fps(motion, cfg.fps)
    feats, unit = source_features(motion, fps)
    _check_clip(feats.shape[0], fps)
    stats = NormStats.fit([feats])
    xn = stats.normalize(feats).astype(np.float32)
    sk = motion.skeleton
    layout = FeatureLayout.for_motion(motion)                    # every channel, as source_features
    model = SinMDMModel.for_skeleton(sk, cfg.model, layout)
    stepper = L.Stepper(model, model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, warmup=cfg.warmup,
                        steps=cfg.steps, ema=cfg.ema)
    net = dist.wrap(model)
    sched = dif.cosine_schedule(dif.DEFAULT_SCHEDULE_STEPS)
    noiser = L.Noiser(sched)
    sampler = ClipSampler(xn, cfg, rng)
    spec = CharacterSpec(sk, layout, stats, sched, fps, unit, dif.Prediction.X0, int(feats.shape[0]),
                         body_parts(sk).named(sk))
    writer = L.RunWriter(run, dist)
    budget = L.TimeBudget(cfg.max_minutes, dist)
    sl = dist.share(cfg.batch)
    model.train()
    step = 0
    try:
        while step < cfg.steps:
            x0 = torch.from_numpy(sampler.batch(cfg.batch))                      # (B, T, D), the global batch
            t = noiser.timesteps(rng, cfg.batch)
            x_t = noiser(x0, t, torch.randn_like(x0))
            loss = F.mse_loss(net(x_t[sl], t[sl].float()), x0[sl])
            stepper.update(loss, step)
            step += 1
            vals = dist.mean({"loss": loss.item()})
            if step % cfg.log_every == 0 or step == cfg.steps:
                writer.log(step, vals)
            if progress:
                progress(step, cfg.steps, vals)
            if budget.spent():
                log.warning("SinMDM: stopping at step %d of %d: the %.1f-minute budget is spent", step, cfg.steps,
                            cfg.max_minutes)
                break
    finally:
        writer.close()
    ck = CharacterCheckpoint(spec, step, cfg.to_dict(), None, source or {})
    writer.save_tensors("model.safetensors", stepper.ema,
                        L.checkpoint_meta(SINMDM_FORMAT, vars(model.config), ck.to_extra(ema=cfg.ema)))
    return run / "model.safetensors"


def sample_sinmdm(model: SinMDMModel, ck: CharacterCheckpoint, *, frames: int, variations: int = 1, seed: int = 0,
                  steps: int = dif.DEFAULT_DDIM_STEPS, reference: Motion | None = None, ilvr_factor: int = 4,
                  ilvr_stop_below: int = 0) -> list[Motion]:
    """``variations`` clips of ``frames`` frames (DDIM, the runtime sampler). With a
    ``reference`` motion on the same skeleton (resampled to the model's fps, looped to
    ``frames``), ILVR harmonisation makes the samples follow its low frequencies."""
    from motions_runtime.features import motion_to_features

    if frames < MIN_FRAMES:
        raise CharacterTrainError(f"frames must be >= {MIN_FRAMES}, got {frames}")
    model.eval()
    spec = ck.spec
    sched, sk, stats, layout = spec.schedule, spec.skeleton, spec.norm, spec.layout
    d = layout.dim

    @torch.no_grad()
    def denoise(x_t: np.ndarray, t: int) -> np.ndarray:
        return model(torch.from_numpy(x_t), torch.full((x_t.shape[0],), float(t))).numpy()

    guide = None
    if reference is not None:
        if reference.skeleton.num_joints != sk.num_joints:
            raise CharacterTrainError(f"ILVR reference has {reference.skeleton.num_joints} joints, the model "
                                      f"{sk.num_joints}")
        ref = motion_to_features(reference.resample(spec.fps), spec.length_unit, layout)
        ref = np.concatenate([ref] * (-(-frames // ref.shape[0])))[:frames]
        guide = dif.ilvr_guide(stats.normalize(ref)[None], sched, ilvr_factor, np.random.default_rng([seed, 1]),
                               ilvr_stop_below)
    x = dif.sample(denoise, sched, (variations, frames, d), sampler=dif.Sampler.DDIM, steps=steps,
                   rng=np.random.default_rng(seed), guide=guide)
    feats = stats.denormalize(x)
    return [features_to_motion(feats[i], sk, spec.fps, spec.length_unit, layout=layout)
            for i in range(variations)]
