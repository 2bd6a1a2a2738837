"""Embedding checks of a stage-1 run (issue: cross-modality style embedding).

Measured on the held-out windows (whole source clips never seen in training):
- reconstruction error: mean per-joint position error (metres, root-relative) of
  head(AdaIN(D(E(x)))) vs x, and the same for the mean pose of the training set;
- text→motion top-1 (the issue's retrieval figure, ``top1_*``): for each style phrase, is
  the nearest held-out window (cosine of proj(f_p)) of that style; chance = 1 / #styles,
  and the class-frequency chance (a random window's style matches) is reported beside it;
- motion→text top-1: each held-out window's proj(f_p) is matched against one text
  embedding per style (the mean of that style's phrases);
- the same with paraphrases never used in training (``held_out_labels``);
- a PCA picture of f_p coloured by style.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch


from motions_training.style_model import StyleModel, load_checkpoint, style_norm
from motions_training.train_style import StyleDataset, StyleLoss, StyleTrainConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StyleEval:
    chance: float
    top1_seen: float          # text→motion, seen phrases
    top1_unseen: float        # text→motion, unseen paraphrases
    motion2text_seen: float
    motion2text_unseen: float
    chance_freq_seen: float   # expected top-1 of a random window, by class frequency
    chance_freq_unseen: float
    recon_err: float          # metres
    recon_err_mean_pose: float
    num_styles: int
    num_windows: int
    num_unseen_styles: int

    @property
    def chance_unseen(self) -> float:
        return 1.0 / self.num_unseen_styles if self.num_unseen_styles else float("nan")

    def to_json(self) -> dict:
        return {"chance": self.chance, "chance_unseen": self.chance_unseen, "top1_seen": self.top1_seen,
                "top1_unseen": self.top1_unseen, "motion2text_seen": self.motion2text_seen,
                "motion2text_unseen": self.motion2text_unseen, "chance_freq_seen": self.chance_freq_seen,
                "chance_freq_unseen": self.chance_freq_unseen,
                "recon_err": self.recon_err, "recon_err_mean_pose": self.recon_err_mean_pose,
                "num_styles": self.num_styles, "num_windows": self.num_windows,
                "num_unseen_styles": self.num_unseen_styles}


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-8)


@torch.no_grad()
def embed(model: StyleModel, xn: np.ndarray, batch: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f_p (N, C), proj(f_p) (N, 384) and reconstructions (N, T, D) of normalised windows."""
    model.eval()
    fps, proj, rec = [], [], []
    for i in range(0, len(xn), batch):
        out = model(torch.from_numpy(xn[i:i + batch]))
        fps.append(out.f_p.numpy())
        proj.append(model.encoder.project_text(out.f_p).numpy())
        rec.append(out.x_hat.numpy())
    return np.concatenate(fps), np.concatenate(proj), np.concatenate(rec)


def evaluate_style_run(model_path: Path, data: StyleDataset, picture: Path | None = None) -> StyleEval:
    model, extra = load_checkpoint(model_path)
    stats = style_norm(extra, model_path)
    # a checkpoint saved outside train_style (no "train"): the loss weights of the defaults
    cfg = StyleTrainConfig.from_dict(extra["train"], f"{model_path}: train") if "train" in extra else StyleTrainConfig()
    test = np.flatnonzero(data.split)
    if len(test) == 0:
        raise ValueError("the dataset has no held-out windows")
    xn = stats.normalize(data.x[test]).astype(np.float32)
    f_p, proj, rec = embed(model, xn)
    y = data.style[test]
    styles = data.styles
    present = sorted(set(y.tolist()))

    # reconstruction in metres
    loss = StyleLoss(stats, cfg)
    p = loss.positions(torch.from_numpy(xn)).numpy()
    ph = loss.positions(torch.from_numpy(rec.astype(np.float32))).numpy()
    recon = float(np.linalg.norm(p - ph, axis=-1).mean())
    mean_pose = np.zeros_like(xn)  # the training mean in normalised space is 0
    pm = loss.positions(torch.from_numpy(mean_pose)).numpy()
    recon_mean = float(np.linalg.norm(p - pm, axis=-1).mean())

    # one text embedding per style: the mean of its training phrases
    seen = np.zeros((len(styles), data.label_emb.shape[1]), np.float32)
    for k in range(len(styles)):
        ids = sorted({i for n in np.flatnonzero(data.style == k) for i in data.sample_labels[n]})
        seen[k] = _unit(data.label_emb[ids].mean(0))
    z = _unit(proj)
    m2t_seen = float(np.mean(np.argmax(z @ _unit(seen[present]).T, axis=1) == np.searchsorted(present, y)))

    unseen_styles = [k for k in present if styles[k] in data.held_out_emb]
    if unseen_styles:
        un = np.stack([_unit(data.held_out_emb[styles[k]].mean(0)) for k in unseen_styles])
        mask = np.isin(y, unseen_styles)
        pred = np.argmax(z[mask] @ un.T, axis=1)
        m2t_unseen = float(np.mean(np.asarray(unseen_styles)[pred] == y[mask]))
        q = [(e, k) for k in unseen_styles for e in data.held_out_emb[styles[k]]]
        t2m_unseen = float(np.mean([y[np.argmax(z @ _unit(e))] == k for e, k in q]))
        freq_unseen = float(np.mean([np.mean(y == k) for _, k in q]))
    else:
        m2t_unseen = t2m_unseen = freq_unseen = float("nan")
    q = [(data.label_emb[i], k) for k in present
         for i in sorted({i for n in np.flatnonzero(data.style == k) for i in data.sample_labels[n]})]
    t2m_seen = float(np.mean([y[np.argmax(z @ _unit(e))] == k for e, k in q]))
    freq_seen = float(np.mean([np.mean(y == k) for _, k in q]))

    if picture is not None:
        _pca_picture(f_p, y, styles, picture)
    return StyleEval(1.0 / len(present), t2m_seen, t2m_unseen, m2t_seen, m2t_unseen, freq_seen, freq_unseen,
                     recon, recon_mean, len(present), len(test), len(unseen_styles))


def _pca_picture(f_p: np.ndarray, y: np.ndarray, styles: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = f_p - f_p.mean(0)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    xy = x @ vt[:2].T
    fig, ax = plt.subplots(figsize=(7.5, 6), dpi=110)
    cmap = plt.get_cmap("tab20")
    for j, k in enumerate(sorted(set(y.tolist()))):
        m = y == k
        ax.scatter(xy[m, 0], xy[m, 1], s=9, color=cmap(j % 20), label=styles[k], alpha=0.8)
    ax.set_title("Style features f_p of held-out windows (PCA)")
    ax.legend(fontsize=7, ncol=2, markerscale=1.5, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def write_report(ev: StyleEval, md: Path, js: Path, command: str, picture: str, run_info: dict) -> None:
    md.parent.mkdir(parents=True, exist_ok=True)
    js.write_text(json.dumps(ev.to_json(), indent=2) + "\n")
    lines = [
        "# Style embedding (stage 1) — measured",
        "",
        f"Produced by `{command}` on this machine (2 CPU cores).",
        "",
        "| figure | value |",
        "|---|---|",
        f"| styles (held-out windows) | {ev.num_styles} ({ev.num_windows}) |",
        f"| chance (1 / #styles) | {ev.chance:.3f} |",
        f"| **text→motion top-1, seen phrases** | {ev.top1_seen:.3f} ({ev.top1_seen / ev.chance:.1f}× chance; "
        f"class-frequency chance {ev.chance_freq_seen:.3f}) |",
        f"| **text→motion top-1, unseen paraphrases** ({ev.num_unseen_styles} styles, chance {ev.chance_unseen:.3f}) | "
        f"{ev.top1_unseen:.3f} ({ev.top1_unseen / ev.chance_unseen:.1f}× chance; class-frequency chance "
        f"{ev.chance_freq_unseen:.3f}) |",
        f"| motion→text top-1, seen phrases | {ev.motion2text_seen:.3f} ({ev.motion2text_seen / ev.chance:.1f}× chance) |",
        f"| motion→text top-1, unseen paraphrases | {ev.motion2text_unseen:.3f} "
        f"({ev.motion2text_unseen / ev.chance_unseen:.1f}× chance) |",
        f"| reconstruction error (mean joint position, m) | {ev.recon_err:.4f} |",
        f"| mean-pose baseline error (m) | {ev.recon_err_mean_pose:.4f} |",
        "",
        f"![f_p of held-out windows, PCA]({picture})",
        "",
        "Run: " + ", ".join(f"{k} = {v}" for k, v in run_info.items()),
        "",
        "Notes: the unseen-paraphrase figures use only the styles that have held-out "
        "paraphrases (the operator styles); chance for them is 1 / #those styles. "
        "L_sim uses the text term only (DESIGN §5): there is no meaningful image encoder for "
        "rendered motion here, so the image term of Eq. 5 is zero.",
        "",
    ]
    md.write_text("\n".join(lines))
