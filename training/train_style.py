"""Stage 1: pre-train the style encoder E, the canonical decoder D and τΩ (paper §3.1,
Eq. 4-6) on the style library, with the text alignment of Eq. 5.

``L = L_rec + ν_sim · L_sim`` with
- ``L_rec = ‖m − m̂‖² + ‖n − n̂‖² + ‖v − v̂‖²`` (Eq. 4): normalised features (6-D rotations
  and root channels), FK joint positions (metres, root-relative) and their velocities;
- ``L_sim = 1 − cos(proj(f_p), f_text)`` (Eq. 5, text term only: we have no meaningful image
  encoder for rendered motion, so the image term is zero; DESIGN §5).

A run directory holds ``config.json``, ``dataset.npz`` (the windows' features, labels and
text embeddings, so that resuming and evaluation do not rebuild the library),
``checkpoint.safetensors`` (latest), ``model.safetensors`` (final) and ``log.jsonl``.
The loop's machinery (optimiser step, LR schedule, clipping, run writer, torchrun) is
:mod:`motions_training.loop`.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from motions_runtime.canonical import canonical_skeleton
from motions_runtime.errors import MotionsError
from motions_runtime.features import FeatureLayout, NormStats, motion_to_features
from motions_runtime.fileio import atomic_path
from motions_runtime.spec import CANONICAL_FPS

from motions_training import loop as L
from motions_training.loop import warmup_cosine  # noqa: F401  (its home before loop.py)
from motions_training.style_model import CONFIGS, StyleModel, StyleModelConfig, load_checkpoint, save_checkpoint
from motions_training.torch_fk import SkeletonFK

log = logging.getLogger(__name__)

CANONICAL_LAYOUT = FeatureLayout(24)


@dataclass(frozen=True)
class StyleTrainConfig:
    """Optimisation settings of stage 1 (saved in the run's config.json)."""

    model: str = "cpu"            # a preset of style_model.CONFIGS
    steps: int = 4000
    batch: int = 32
    lr: float = 5e-4
    weight_decay: float = 0.01
    warmup: int = 200
    nu_sim: float = 0.1           # paper: ν_sim = 0.1
    w_pos: float = 1.0
    w_vel: float = 1.0
    window: int = 60              # frames (2 s at 30 fps)
    stride: int = 30
    fps: float = CANONICAL_FPS
    held_out: float = 0.15
    max_clips_per_action: int | None = 30  # of the 0 A.D. library (it has ~170 idles)
    seed: int = 0
    checkpoint_every: int = 500
    log_every: int = 25

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "config.json train") -> "StyleTrainConfig":
        """Every field, no other key (``loop.config_from_dict``)."""
        return L.config_from_dict(cls, d, where)


class TrainError(MotionsError):
    """A training run cannot start or continue (bad run directory, config mismatch, ...)."""


# ----------------------------------------------------------------------------- data
@dataclass
class StyleDataset:
    """The style library as arrays.

    x: (N, T, 147) canonical features (unnormalised); style: (N,) int style index;
    styles: style names; label_texts: every distinct training label phrase; label_emb:
    (L, 384) their text embeddings; sample_labels: per sample, indices into label_texts;
    held_out_texts / held_out_emb: per style, phrases never used in training (may be
    empty for styles without them); split: (N,) bool, True = held out; source: (N,) names.
    """

    x: np.ndarray
    style: np.ndarray
    styles: list[str]
    label_texts: list[str]
    label_emb: np.ndarray
    sample_labels: list[list[int]]
    held_out_texts: dict[str, list[str]]
    held_out_emb: dict[str, np.ndarray]
    split: np.ndarray
    source: list[str]

    def save(self, path: Path) -> None:
        with atomic_path(path, suffix=".tmp.npz") as tmp:
            self._savez(tmp)

    def _savez(self, tmp: Path) -> None:
        np.savez_compressed(
            tmp, x=self.x.astype(np.float32), style=self.style, split=self.split,
            label_emb=self.label_emb.astype(np.float32),
            meta=np.array(json.dumps({
                "styles": self.styles, "label_texts": self.label_texts, "sample_labels": self.sample_labels,
                "held_out_texts": self.held_out_texts, "source": self.source,
            })),
            **{f"held_out_emb/{k}": v.astype(np.float32) for k, v in self.held_out_emb.items()},
        )

    @classmethod
    def load(cls, path: Path) -> "StyleDataset":
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            held = {k.split("/", 1)[1]: z[k] for k in z.files if k.startswith("held_out_emb/")}
            return cls(z["x"], z["style"], meta["styles"], meta["label_texts"], z["label_emb"],
                       meta["sample_labels"], meta["held_out_texts"], held, z["split"], meta["source"])


def build_dataset(samples, held_out_mask: np.ndarray, text_encoder, held_out_labels: dict[str, Sequence[str]]
                  ) -> StyleDataset:
    """Arrays from a list of ``style_library.StyleSample`` (canonical motions of one length)."""
    if not samples:
        raise TrainError("the style library is empty: no source clips were found")
    styles = sorted({s.style for s in samples})
    sidx = {n: i for i, n in enumerate(styles)}
    texts: list[str] = []
    tidx: dict[str, int] = {}
    per_sample = []
    for s in samples:
        ids = []
        for lab in s.labels:
            if lab not in tidx:
                tidx[lab] = len(texts)
                texts.append(lab)
            ids.append(tidx[lab])
        per_sample.append(ids)
    x = np.stack([motion_to_features(s.motion, 1.0) for s in samples]).astype(np.float32)
    emb = np.asarray(text_encoder.encode_text(texts), np.float32)
    held = {k: list(v) for k, v in held_out_labels.items() if k in sidx and v}
    held_emb = {k: np.asarray(text_encoder.encode_text(v), np.float32) for k, v in held.items()}
    return StyleDataset(x, np.array([sidx[s.style] for s in samples]), styles, texts, emb, per_sample,
                        held, held_emb, np.asarray(held_out_mask, bool), [s.source for s in samples])


# ----------------------------------------------------------------------------- losses
class StyleLoss(torch.nn.Module):
    """Eq. 4-6 on normalised features; positions from FK of the denormalised rotations."""

    def __init__(self, stats: NormStats, cfg: StyleTrainConfig):
        super().__init__()
        self.cfg = cfg
        self.fk = SkeletonFK(canonical_skeleton())
        self.register_buffer("mean", torch.tensor(stats.mean, dtype=torch.float32), persistent=False)
        self.register_buffer("std", torch.tensor(stats.std, dtype=torch.float32), persistent=False)

    def positions(self, x_norm: torch.Tensor) -> torch.Tensor:
        x = x_norm * self.std + self.mean
        lay = CANONICAL_LAYOUT
        r6 = x[..., lay.rot].unflatten(-1, (lay.num_joints, 6))
        root = torch.zeros(x.shape[:-1] + (3,), dtype=x.dtype)
        root = torch.cat([root[..., :1], x[..., lay.root][..., 2:3], root[..., 2:]], dim=-1)  # (0, y, 0)
        return self.fk(r6, root)

    def forward(self, x: torch.Tensor, out, text: torch.Tensor) -> dict[str, torch.Tensor]:
        rec = F.mse_loss(out.x_hat, x)
        p, ph = self.positions(x), self.positions(out.x_hat)
        pos = F.mse_loss(ph, p)
        vel = F.mse_loss(ph[:, 1:] - ph[:, :-1], p[:, 1:] - p[:, :-1]) * self.cfg.fps
        return {"rec": rec, "pos": pos, "vel": vel}


def sim_loss(model: StyleModel, f_p: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
    """Eq. 5, text term: 1 − cos(proj(f_p), f_text), averaged over the batch."""
    return sim_of_projection(model.encoder.project_text(f_p), text)


def sim_of_projection(proj: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
    """Eq. 5 from the projected style features proj(f_p) (B, 384)."""
    return (1.0 - F.cosine_similarity(proj, text, dim=-1)).mean()


class _WithProjection(torch.nn.Module):
    """forward(x) → (StyleModelOutput, proj(f_p)): the whole loss graph, the text projection
    included, runs through ``forward`` (what DistributedDataParallel synchronises)."""

    def __init__(self, model: StyleModel):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor):
        out = self.model(x)
        return out, self.model.encoder.project_text(out.f_p)


# ----------------------------------------------------------------------------- loop
def train_style(run: Path, data: StyleDataset, cfg: StyleTrainConfig, *, model_config: StyleModelConfig | None = None,
                resume: bool = False, progress: Callable[[int, int, dict], None] | None = None,
                init_from: Path | None = None) -> Path:
    """Train (or resume) stage 1 in ``run``; returns the final ``model.safetensors`` path.

    ``init_from``: a stage-1 model whose weights start a new run (fine-tuning it on
    ``data``, e.g. the permissive model on a library with real styles); its config is
    the run's model config.

    Under ``torchrun`` every process trains on its share of the global batch
    ``cfg.batch`` (:class:`motions_training.loop.Dist`) and rank 0 writes the run."""
    dist = L.Dist.from_env()
    run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    train_idx = np.flatnonzero(~data.split)
    if len(train_idx) == 0:
        raise TrainError("no training windows (every window is held out)")
    stats = NormStats.fit([data.x[i] for i in train_idx])
    ckpt = run / "checkpoint.safetensors"
    step = 0
    if resume and ckpt.exists():
        model, extra = load_checkpoint(ckpt)
        step = int(extra["step"])
        rng = np.random.default_rng([cfg.seed, step])
    elif init_from is not None:
        model, _ = load_checkpoint(Path(init_from))
        log.info("stage 1 starts from the weights of %s", init_from)
    else:
        mc = model_config or CONFIGS[cfg.model]
        if mc.encoder.in_dim != CANONICAL_LAYOUT.dim:
            raise TrainError(f"model config expects {mc.encoder.in_dim} input channels, canonical features have "
                             f"{CANONICAL_LAYOUT.dim}")
        model = StyleModel(mc)
    loss_fn = StyleLoss(stats, cfg)
    stepper = L.Stepper(model, model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, warmup=cfg.warmup,
                        steps=cfg.steps)
    if resume and ckpt.exists():
        stepper.load(run / "optimizer.pt")
    net = dist.wrap(_WithProjection(model))
    xn = torch.from_numpy(stats.normalize(data.x).astype(np.float32))
    label_emb = torch.from_numpy(data.label_emb)
    extra_base = {"norm_mean": stats.mean.astype(np.float32), "norm_std": stats.std.astype(np.float32),
                  "layout": CANONICAL_LAYOUT.to_dict(), "train": cfg.to_dict(), "styles": data.styles}
    writer = L.RunWriter(run, dist)
    model.train()
    b = min(cfg.batch, len(train_idx))
    sl = dist.share(b)
    try:
        while step < cfg.steps:
            idx = rng.choice(train_idx, size=b, replace=len(train_idx) < cfg.batch)       # the global batch
            x = xn[idx]
            lab = torch.tensor([data.sample_labels[i][rng.integers(len(data.sample_labels[i]))] for i in idx])
            text = label_emb[lab]
            x, text = x[sl], text[sl]
            out, proj = net(x)
            parts = loss_fn(x, out, text)
            parts["sim"] = sim_of_projection(proj, text)
            loss = parts["rec"] + cfg.w_pos * parts["pos"] + cfg.w_vel * parts["vel"] + cfg.nu_sim * parts["sim"]
            stepper.update(loss, step)
            step += 1
            vals = dist.mean({k: v.item() for k, v in parts.items()} | {"loss": loss.item()})
            if step % cfg.log_every == 0 or step == cfg.steps:
                writer.log(step, vals, lr=stepper.lr_at(step - 1))
            if progress:
                progress(step, cfg.steps, vals)
            if step % cfg.checkpoint_every == 0 or step == cfg.steps:
                if dist.main:
                    save_checkpoint(ckpt, model, extra_base | {"step": step})
                writer.save_optimizer(stepper.opt)
    finally:
        writer.close()
    final = run / "model.safetensors"
    if dist.main:
        save_checkpoint(final, model, extra_base | {"step": step})
    return final
