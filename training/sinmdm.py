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
×0.75-1.25), cosine schedule, x0 prediction, AdamW, EMA and the same
:class:`~motions_training.train_character.CharacterTrainConfig` budget fields (steps,
batch, crop, lr, warmup, ema, seed, max_minutes), so a baseline gets the same budget as
the TSD model it is compared with.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from motions_runtime import diffusion as dif
from motions_runtime.features import FeatureLayout, NormStats, features_to_motion
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

from motions_training.qna import QnAConfig, QnADenoiserEncoder
from motions_training.train_character import (CharacterTrainConfig, CharacterTrainError, ClipSampler, _lr,
                                              ema_update, model_fps, source_features)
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


def _save(path: Path, model: SinMDMModel, extra: dict, state: dict | None = None) -> None:
    from safetensors.torch import save_file

    tensors = {k: v.detach().contiguous() for k, v in (state or model.state_dict()).items()}
    meta = {"format": "motions-sinmdm/1", "config": json.dumps(model.config.__dict__), "extra": json.dumps(extra)}
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    os.replace(tmp, path)


def load_sinmdm(path: Path) -> tuple[SinMDMModel, dict]:
    """A trained SinMDM model (EMA weights) and its metadata."""
    from safetensors import safe_open

    path = Path(path)
    if not path.exists():
        raise CharacterTrainError(f"{path}: no such checkpoint")
    with safe_open(str(path), "pt") as f:
        meta = f.metadata() or {}
        if meta.get("format") != "motions-sinmdm/1":
            raise CharacterTrainError(f"{path}: not a SinMDM checkpoint")
        state = {k: f.get_tensor(k) for k in f.keys()}
    model = SinMDMModel(QnAConfig(**json.loads(meta["config"])))
    model.load_state_dict(state)
    return model, json.loads(meta["extra"])


def train_sinmdm(run: Path, motion: Motion, cfg: CharacterTrainConfig, *, source: dict | None = None,
                 progress: Callable[[int, int, dict], None] | None = None) -> Path:
    """Train SinMDM on ``motion`` (the character's skeleton) in ``run``; returns
    ``model.safetensors`` (EMA weights). Loss: ‖x0 − x̂0‖² (SinMDM's x0 objective)."""
    run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    fps = model_fps(motion, cfg.fps)
    feats, unit = source_features(motion, fps)
    if feats.shape[0] < 8:
        raise CharacterTrainError(f"the clip has {feats.shape[0]} frames at {fps:g} fps; at least 8 are needed")
    stats = NormStats.fit([feats])
    xn = stats.normalize(feats).astype(np.float32)
    sk = motion.skeleton
    layout = FeatureLayout.for_motion(motion)                    # every channel, as source_features
    model = SinMDMModel.for_skeleton(sk, cfg.model, layout)
    ema = {k: v.detach().clone() for k, v in model.state_dict().items()}
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = dif.cosine_schedule(1000)
    sqrt_ab = torch.tensor(np.sqrt(sched.alphas_cumprod), dtype=torch.float32)
    sqrt_1m = torch.tensor(np.sqrt(1 - sched.alphas_cumprod), dtype=torch.float32)
    sampler = ClipSampler(xn, cfg, rng)
    extra = {"skeleton": sk.to_dict(), "layout": layout.to_dict(), "length_unit": unit, "fps": fps, "norm_mean": stats.mean.tolist(),
             "norm_std": stats.std.tolist(), "train": cfg.to_dict(), "schedule": sched.to_dict(),
             "source": source or {}, "source_frames": int(feats.shape[0])}
    model.train()
    t0 = time.perf_counter()
    step = 0
    with open(run / "log.jsonl", "a", encoding="utf-8") as logf:
        while step < cfg.steps:
            x0 = torch.from_numpy(sampler.batch(cfg.batch))
            t = torch.from_numpy(rng.integers(0, sched.num_steps, size=cfg.batch))
            x_t = sqrt_ab[t][:, None, None] * x0 + sqrt_1m[t][:, None, None] * torch.randn_like(x0)
            for g in opt.param_groups:
                g["lr"] = _lr(step, cfg)
            loss = F.mse_loss(model(x_t, t.float()), x0)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            step += 1
            ema_update(ema, model, cfg.ema)
            if step % cfg.log_every == 0 or step == cfg.steps:
                logf.write(json.dumps({"step": step, "time": round(time.perf_counter() - t0, 2),
                                       "loss": round(loss.item(), 6)}) + "\n")
            if progress:
                progress(step, cfg.steps, {"loss": loss.item()})
            if cfg.max_minutes is not None and time.perf_counter() - t0 > 60 * cfg.max_minutes:
                log.warning("SinMDM: stopping at step %d of %d: the %.1f-minute budget is spent", step, cfg.steps,
                            cfg.max_minutes)
                break
    _save(run / "model.safetensors", model, extra | {"step": step, "ema": cfg.ema}, state=ema)
    return run / "model.safetensors"


def sample_sinmdm(model: SinMDMModel, extra: dict, *, frames: int, variations: int = 1, seed: int = 0,
                  steps: int = 50, reference: Motion | None = None, ilvr_factor: int = 4,
                  ilvr_stop_below: int = 0) -> list[Motion]:
    """``variations`` clips of ``frames`` frames (DDIM, the runtime sampler). With a
    ``reference`` motion on the same skeleton (resampled to the model's fps, looped to
    ``frames``), ILVR harmonisation makes the samples follow its low frequencies."""
    from motions_runtime.features import motion_to_features

    if frames < 8:
        raise CharacterTrainError(f"frames must be >= 8, got {frames}")
    model.eval()
    sched = dif.Schedule.from_dict(extra["schedule"])
    sk = Skeleton.from_dict(extra["skeleton"])
    stats = NormStats(np.asarray(extra["norm_mean"]), np.asarray(extra["norm_std"]))
    layout = FeatureLayout.from_dict(extra.get("layout", {"num_joints": sk.num_joints}))
    d = layout.dim

    @torch.no_grad()
    def denoise(x_t: np.ndarray, t: int) -> np.ndarray:
        return model(torch.from_numpy(x_t), torch.full((x_t.shape[0],), float(t))).numpy()

    guide = None
    if reference is not None:
        if reference.skeleton.num_joints != sk.num_joints:
            raise CharacterTrainError(f"ILVR reference has {reference.skeleton.num_joints} joints, the model "
                                      f"{sk.num_joints}")
        ref = motion_to_features(reference.resample(extra["fps"]), extra["length_unit"], layout)
        ref = np.concatenate([ref] * (-(-frames // ref.shape[0])))[:frames]
        guide = dif.ilvr_guide(stats.normalize(ref)[None], sched, ilvr_factor, np.random.default_rng([seed, 1]),
                               ilvr_stop_below)
    x = dif.sample(denoise, sched, (variations, frames, d), sampler=dif.Sampler.DDIM, steps=steps,
                   rng=np.random.default_rng(seed), guide=guide)
    feats = stats.denormalize(x)
    return [features_to_motion(feats[i], sk, extra["fps"], extra["length_unit"], layout=layout)
            for i in range(variations)]
