#!/usr/bin/env python
"""How far the root travels: the evaluation's samples and style targets of the travelling
(human) sources, and optionally models sampled at α = 0 and α = 1 (docs/training.md, "Feet
that stay planted, without holding the root back").

    python benchmarks/root_travel.py --work runs/eval-s10 runs/eval-s11 [--methods motions sinmdm_star]
        [--models runs/eval-s11/models/human_run/motions/model/model.safetensors ...]

Root travel is ``probe.root_travel`` (the mean horizontal speed of joint 0) in character
lengths per second. Per work folder and source one line: the source's, each style target's
(``train_character.styled_targets``, what the stylised branch is trained towards) and each
method's samples (text prompts, the mean over the folder's clips). With ``--models``: 4 clips
per (prompt, α) of 2× the source, DDIM 50, seed 0, the text prompts "an old man walking" and
"walking like a zombie" of ``--prompts``' set. A script, not a test.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from motions_runtime import diffusion as dif

SOURCES = ("human_walk", "human_run", "human_jump")
STYLES = ("old", "zombie")
TEXTS = {"old": "an old man walking", "zombie": "walking like a zombie"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, nargs="*", default=[], help="evaluation work folders (motions-eval --out)")
    ap.add_argument("--methods", nargs="+", default=["motions", "motions_no_tet", "sinmdm_star"])
    ap.add_argument("--sources", nargs="+", default=list(SOURCES))
    ap.add_argument("--models", type=Path, nargs="*", default=[], help="TSD model.safetensors files to sample")
    ap.add_argument("--prompts", type=Path, default=Path("runs/eval-s11/prompts.npz"))
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    from motions_runtime.features import FeatureLayout, character_length, features_to_motion
    from motions_training.evaluation.data import load_samples, load_source, sample_path
    from motions_training.evaluation.protocol import SOURCES as ALL
    from motions_training.probe import root_travel
    from motions_training.train_character import model_fps, styled_targets

    for key in args.sources:
        src = load_source(ALL[key])
        unit = character_length(src.skeleton)
        fps = model_fps(src)
        m = src.resample(fps)
        targets = styled_targets(src, fps, unit, list(STYLES))
        lay = FeatureLayout.for_motion(m)
        cells = [f"source {root_travel(src) / unit:.2f}"] + [
            f"{st} target {root_travel(features_to_motion(f, m.skeleton, fps, unit, layout=lay)) / unit:.2f}"
            for st, f in targets.items()]
        print(f"{key}: " + ", ".join(cells))
        for work in args.work:
            for meth in args.methods:
                row = []
                for st in STYLES:
                    path = sample_path(work, key, meth, f"{st}-text")
                    if path.exists():
                        row.append(f"{st} {np.mean([root_travel(c) for c in load_samples(path, src.skeleton)]) / unit:.2f}")
                if row:
                    print(f"    {work} {meth}: " + ", ".join(row))

    if args.models:
        import torch

        from motions_training.style_model import load_checkpoint
        from motions_training.train_character import PromptSet, load_character_model, sample_character

        torch.set_num_threads(1)
        sm, _ = load_checkpoint(args.style_model)
        ps = PromptSet.load(args.prompts)
        for path in args.models:
            model, ck = load_character_model(path, sm)
            unit = ck.spec.length_unit
            row = []
            for st, text in TEXTS.items():
                f_p, mu, sg = ps.bank.lookup(ps.text_emb[ps.texts.index(text)])
                for alpha in (0.0, 1.0):
                    clips = sample_character(model, ck, f_p, mu, sg, frames=2 * ck.spec.source_frames, variations=4,
                                             seed=0, alpha=alpha, steps=dif.DEFAULT_DDIM_STEPS)
                    row.append(f"{st} α={alpha:g} {np.mean([root_travel(c) for c in clips]) / unit:.2f}")
            print(f"{path}: " + ", ".join(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
