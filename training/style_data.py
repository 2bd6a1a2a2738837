"""Assemble the stage-1 training set: the style library over every source found in the data
folders, plus real labelled style data (0 A.D. clip names, a 100STYLE-layout folder).

Labels (DESIGN §4):
- operator styles (``style_ops.STYLES``) applied to every human source clip, each with its
  paraphrased phrases (``held_out_labels`` are never trained on);
- 0 A.D. biped clips also carry the style parsed from their names (relaxed, combat-ready,
  with a shield, ...); for them the real label replaces the "neutral" operator so the same
  motion never gets two competing labels;
- a 100STYLE-layout folder (``--style-data``) adds its own classes unchanged.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Sequence

import numpy as np

from motions_training.style_library import (HELD_OUT_MARK, REAL_STYLES, build_style_library,
                                            load_bvh_style_folder, load_default_sources, real_style_clips,
                                            real_style_samples, split, zeroad_style_samples)
from motions_training.style_ops import STYLES
from motions_training.train_style import StyleDataset, StyleTrainConfig, TrainError, build_dataset

log = logging.getLogger(__name__)


def _is_zeroad(name: str) -> bool:
    return "/" in name and not name.startswith("deepmimic/")


def _cap_per_action(sources: list, cap: int | None, seed: int) -> list:
    """At most ``cap`` clips per action (0 A.D. has 170 idles), chosen reproducibly."""
    if cap is None:
        return sources
    rng = np.random.default_rng(seed)
    by_action: dict[str, list] = {}
    for s in sources:
        by_action.setdefault(s[1], []).append(s)
    keep = []
    for action in sorted(by_action):
        group = by_action[action]
        if len(group) > cap:
            group = [group[i] for i in sorted(rng.choice(len(group), cap, replace=False))]
        keep += group
    return keep


def collect_samples(data_dirs: Sequence[Path], style_dirs: Sequence[Path], cfg: StyleTrainConfig,
                    real_dirs: Sequence[Path] = ()):
    """Every ``StyleSample`` of the library, sources de-duplicated by name across folders.

    ``real_dirs``: folders in Bandai-Namco's layout (``style_library.real_style_clips``):
    their takes join as the real styles (``REAL_STYLES``), and the operators those replace
    are left out of the library."""
    seen: set[str] = set()
    sources = []
    for d in data_dirs:
        d = Path(d)
        if not (d / "human").is_dir():
            log.info("no human/ folder in %s: no sources there", d)
            continue
        for motion, action, name in load_default_sources(d, fps=cfg.fps):
            if name not in seen:
                seen.add(name)
                sources.append((motion, action, name))
    zeroad = _cap_per_action([s for s in sources if _is_zeroad(s[2])], cfg.max_clips_per_action, cfg.seed)
    others = [s for s in sources if not _is_zeroad(s[2])]
    log.info("style library sources: %d human clips, %d 0 A.D. clips", len(others), len(zeroad))
    replaced = {r.replaces for r in REAL_STYLES.values() if r.replaces} if real_dirs else set()
    operators = [n for n in STYLES if n not in replaced]
    samples = build_style_library(others, window=cfg.window, stride=cfg.stride, fps=cfg.fps, seed=cfg.seed,
                                  styles=operators)
    if zeroad:
        styles = [n for n in operators if n != "neutral"]
        samples += build_style_library(zeroad, window=cfg.window, stride=cfg.stride, fps=cfg.fps, styles=styles,
                                       seed=cfg.seed + 1)
        samples += zeroad_style_samples([m for m, _, _ in zeroad], window=cfg.window, stride=cfg.stride, fps=cfg.fps)
    for sd in style_dirs:
        samples += load_bvh_style_folder(Path(sd), fps=cfg.fps, window=cfg.window, stride=cfg.stride)
    for rd in real_dirs:
        samples += real_style_samples(real_style_clips(Path(rd), split="all", contents=None, fps=cfg.fps), window=cfg.window,
                                      stride=cfg.stride, fps=cfg.fps)
    return samples


def prepare_style_dataset(data_dirs: Sequence[Path], *, style_dirs: Sequence[Path] = (), cfg: StyleTrainConfig,
                          max_windows: int | None = None, text_encoder=None,
                          real_dirs: Sequence[Path] = ()) -> StyleDataset:
    """Build the library, split it by source clip and embed every label phrase. Real
    style takes are split by take (``real_styles.is_held_out``), the rest at random."""
    samples = collect_samples(data_dirs, style_dirs, cfg, real_dirs)
    if not samples:
        raise TrainError(f"no source clips found in {[str(d) for d in data_dirs]}")
    if max_windows is not None and len(samples) > max_windows:
        rng = np.random.default_rng(cfg.seed)
        samples = [samples[i] for i in sorted(rng.choice(len(samples), max_windows, replace=False))]
    real = [s for s in samples if s.style in REAL_STYLES and s.intensity == 1.0 and s.source.startswith("real:")]
    real_ids = {id(s) for s in real}
    train, test = split([s for s in samples if id(s) not in real_ids], cfg.held_out, seed=cfg.seed)
    held_names = {s.source for s in test} | {s.source for s in real if s.source.endswith(HELD_OUT_MARK)}
    mask = np.array([s.source in held_names for s in samples])
    if text_encoder is None:
        from motions_training.encoders import MiniLMEfficientNetEncoder

        text_encoder = MiniLMEfficientNetEncoder()
    held = {n: op.held_out_labels for n, op in STYLES.items()} | {n: r.held_out_labels for n, r in REAL_STYLES.items()}
    log.info("style library: %d windows (%d held out), %d styles", len(samples), int(mask.sum()),
             len({s.style for s in samples}))
    return build_dataset(samples, mask, text_encoder, held)
