"""The Table-1 metrics of every (source, method, prompt): E-based FMDs, GANimator
diversity and coverage, the classifiers' accuracies, foot skating and jitter
(definitions: docs/evaluation.md "Metrics")."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from motions_runtime.errors import MotionsError
from motions_runtime.features import character_length, motion_to_features
from motions_runtime.motion import Motion

from motions_training.evaluation.classifier import Classifiers, window_descriptors
from motions_training.evaluation.data import load_samples, load_source, looped, sample_path, to_canonical
from motions_training.evaluation.protocol import SOURCES, EvalConfig, EvalError, Prompt

log = logging.getLogger(__name__)


class StyleFeatures:
    """The frozen style encoder E as the metric's feature extractor: per window of a
    canonical motion, the content feature (time mean of f_m) and the style feature f_p."""

    def __init__(self, style_model: Path, window: int = 60):
        from motions_training.style_model import load_checkpoint, style_norm

        self.model, extra = load_checkpoint(style_model)
        self.model.eval()
        self.stats = style_norm(extra, style_model)
        self.window = window

    def windows(self, canon: Motion, stride: int) -> np.ndarray:
        """(W, window, 147) normalised canonical features of every window."""
        x = self.stats.normalize(motion_to_features(canon, 1.0)).astype(np.float32)
        w = min(self.window, x.shape[0])
        starts = range(0, x.shape[0] - w + 1, max(1, stride))
        return np.stack([x[s:s + w] for s in starts])

    def encode(self, xw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(content (W, C), style f_p (W, C)) of normalised windows (W, T, 147)."""
        import torch

        with torch.no_grad():
            f_p, f_m, _, _ = self.model.encoder(torch.from_numpy(xw))
        return f_m.mean(1).numpy(), f_p.numpy()

    def features(self, canon: Motion, stride: int) -> tuple[np.ndarray, np.ndarray]:
        return self.encode(self.windows(canon, stride))


def bootstrap_fmd(gen_by_sample: list[np.ndarray], ref: np.ndarray, draws: int, rng) -> tuple[float, float]:
    """FMD of the pooled samples' features against ``ref`` and its std over ``draws``
    resamplings of the samples."""
    from motions_training.metrics import frechet_distance

    full = frechet_distance(np.concatenate(gen_by_sample), ref)
    if len(gen_by_sample) < 2:
        return full, 0.0
    vals = []
    for _ in range(draws):
        idx = rng.integers(0, len(gen_by_sample), len(gen_by_sample))
        vals.append(frechet_distance(np.concatenate([gen_by_sample[i] for i in idx]), ref))
    return full, float(np.std(vals))


@dataclass
class SourceRefs:
    """Everything a source's rows are measured against."""

    key: str
    motion: Motion
    unit: float
    features: np.ndarray                # (F, N·6+3) the character's own features (character lengths)
    content: np.ndarray                 # E content features of the looped canonical source
    style: dict[str, np.ndarray]        # per style: E f_p of the reference
    style_kind: dict[str, str]          # per style: "styled source" | "library windows"
    feet: list
    action_index: int


def library_style_refs(feat: StyleFeatures, clf: Classifiers, styles: set[str]) -> dict[str, np.ndarray]:
    """Fallback style references: E's f_p of the classifiers' library windows of each style."""
    out = {}
    for st in styles:
        wins = [s.motion for s in clf.library if s.style == st]
        if not wins:
            raise EvalError(f"the classifiers' library has no {st} windows")
        out[st] = feat.encode(np.stack([feat.stats.normalize(motion_to_features(m, 1.0)).astype(np.float32)
                                        for m in wins]))[1]
    return out


def source_refs(s_key: str, cfg: EvalConfig, feat: StyleFeatures, clf: Classifiers, styles: set[str],
                library_ref: dict[str, np.ndarray]) -> SourceRefs:
    """The references of one source. The ground truth of style fidelity is the style
    operator applied to the (canonical) source itself, so style FMD asks "is this the
    source, in that style?"; where the operator cannot act, the library's windows."""
    from motions_runtime.bodyparts import body_parts
    from motions_training.style_ops import get_style

    src = SOURCES[s_key]
    motion = load_source(src)
    unit = character_length(motion.skeleton)
    canon_src = to_canonical(motion)
    loop = looped(canon_src, canon_src.num_frames + feat.window)
    style, kind = {}, {}
    for st in styles:
        op = get_style(st)
        try:
            params = op.sample_params(np.random.default_rng(cfg.seed)) if op.sample_params is not None else {}
            style[st], kind[st] = feat.features(op(loop, 1.0, **params), stride=2)[1], "styled source"
        except MotionsError as e:
            log.warning("%s: the %s operator cannot style the canonical source (%s); style FMD uses the "
                        "library's %s windows", s_key, st, e, st)
            style[st], kind[st] = library_ref[st], "library windows"
    ai = clf.action.classes.index(src.action) if src.action in clf.action.classes else -1
    return SourceRefs(s_key, motion, unit, motion_to_features(motion, unit), feat.features(loop, stride=2)[0], style,
                      kind, body_parts(motion.skeleton).feet, ai)


def measure_row(ms: list[Motion], ref: SourceRefs, p: Prompt, meth: str, feat: StyleFeatures, clf: Classifiers,
                rng) -> dict:
    """One row: every metric's mean and std over the samples ``ms`` of (source, method, prompt)."""
    from motions_training import metrics as M

    c_feats, s_feats = [], []
    per: dict[str, list[float]] = {k: [] for k in ("glo_d", "loc_d", "style_acc", "content_acc", "foot_skating",
                                                    "jitter")}
    gen_feats = [motion_to_features(m, ref.unit) for m in ms]
    si = clf.style.classes.index(p.style)
    for m, g in zip(ms, gen_feats):
        c = to_canonical(m)
        cf, sf = feat.features(c, stride=10)
        c_feats.append(cf)
        s_feats.append(sf)
        per["glo_d"].append(M.global_diversity(g, ref.features))
        per["loc_d"].append(M.local_diversity(g, ref.features))
        d = window_descriptors(c)
        per["style_acc"].append(float(np.mean(clf.style.predict(d) == si)))
        per["content_acc"].append(float(np.mean(clf.action.predict(d) == ref.action_index)))
        per["foot_skating"].append(M.foot_skating(m, ref.feet))
        per["jitter"].append(M.jitter(m))
    row = {"method": meth, "source": ref.key, "human": SOURCES[ref.key].human, "prompt": p.key, "style": p.style,
           "prompt_kind": p.kind, "samples": len(ms), "frames": ms[0].num_frames,
           "style_reference": ref.style_kind[p.style]}
    row["content_fmd"], row["content_fmd_std"] = bootstrap_fmd(c_feats, ref.content, 10, rng)
    row["style_fmd"], row["style_fmd_std"] = bootstrap_fmd(s_feats, ref.style[p.style], 10, rng)
    for k, v in per.items():
        row[k], row[k + "_std"] = float(np.mean(v)), float(np.std(v))
    row["coverage"] = M.coverage(gen_feats, ref.features)
    return row


def evaluate_samples(cfg: EvalConfig, out: Path, style_model: Path, prompts: list[Prompt], clf: Classifiers,
                     progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """One row per (method, source, prompt) with every metric's mean and std."""
    feat = StyleFeatures(style_model)
    rng = np.random.default_rng(cfg.seed)
    styles = {p.style for p in prompts}
    library_ref = library_style_refs(feat, clf, styles)
    rows: list[dict] = []
    total = len(cfg.sources) * len(cfg.methods) * len(prompts)
    for s_key in cfg.sources:
        ref = source_refs(s_key, cfg, feat, clf, styles, library_ref)
        for meth in cfg.methods:
            for p in prompts:
                ms = load_samples(sample_path(out, s_key, meth, p.key), ref.motion.skeleton)
                rows.append(measure_row(ms, ref, p, meth, feat, clf, rng))
                if progress:
                    progress(len(rows), total)
    return rows


def source_reference(cfg: EvalConfig, clf: Classifiers) -> dict[str, dict]:
    """Per source, the metrics of the source clip itself: foot skating and jitter (the scale
    against which the samples' read) and, for a human source, its content accuracy (the
    share of its own windows the action classifier names by its action: the check that
    the classifier can recognise the source at all)."""
    from motions_runtime.bodyparts import body_parts
    from motions_training import metrics as M

    out = {}
    for s_key in cfg.sources:
        src = SOURCES[s_key]
        m = load_source(src)
        out[s_key] = {"human": src.human, "foot_skating": M.foot_skating(m, body_parts(m.skeleton).feet),
                      "jitter": M.jitter(m)}
        if src.human and src.action in clf.action.classes:
            pred = clf.action.predict(window_descriptors(to_canonical(m)))
            out[s_key]["content_acc"] = float(np.mean(pred == clf.action.classes.index(src.action)))
    return out
