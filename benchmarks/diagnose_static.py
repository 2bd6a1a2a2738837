"""Why alpha = 1 was static (the diagnosis in docs/training.md): the motion probe of a trained
character run under controlled changes of the stylised branch's inputs.

    python benchmarks/diagnose_static.py models/characters/wuson-walk [--json out.json]

For each style of the run's prompt bank (the bank entries of that style averaged into one
(f_p, mu, sigma)), two seeds of clips of 2x the source length are sampled (torch eager
denoiser, the runtime's DDIM, 50 steps) and probed (training/probe.py) under:

- alpha 0 / 0.5 / 1 as trained;
- alpha 1 with (mu, sigma) = the bank mean (relative AdaIN is then the identity, so this is
  the content branch's input with the style only in D's f_p key);
- alpha 1 with the paper's plain AdaIN at inference (relative_adain off);
- the phase test: alpha 0, seed 0 against seed 1 with every absolute time code
  (``nets.SinusoidalPositionalEncoding``) shifted by half the source clip. If the seed
  distance jumps, the model ties the clip's phase to the frame index.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from motions_runtime import diffusion as dif
from motions_runtime.formats import load_motion
from motions_training import nets, probe as pr
from motions_training.style_model import load_checkpoint
from motions_training.train_character import PromptSet, load_character_model, sample_character

STYLES = ("old", "zombie", "proud", "sad")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    ap.add_argument("--styles", nargs="+", default=list(STYLES))
    ap.add_argument("--steps", type=int, default=dif.DEFAULT_DDIM_STEPS)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    sm, _ = load_checkpoint(args.style_model)
    model, extra = load_character_model(args.run / "model.safetensors", sm)
    prompts = PromptSet.load(args.run / "prompts.npz")
    cfg = json.loads((args.run / "config.json").read_text())
    src_file = cfg["source"]["file"]
    source = load_motion(src_file, animation=cfg["source"].get("animation")).resample(extra.spec.fps)
    frames = 2 * extra.spec.source_frames
    bank = prompts.bank
    mu_ref, sg_ref = bank.mu.mean(0), bank.sigma.mean(0)
    rows = []
    for style in args.styles:
        idx = [i for i, s in enumerate(bank.styles) if s == style]
        if not idx:
            print(f"{style}: not in the bank", file=sys.stderr)
            continue
        f_p, mu, sg = bank.f_p[idx].mean(0), bank.mu[idx].mean(0), bank.sigma[idx].mean(0)
        conds = [("alpha=0", 0.0, mu, sg, True), ("alpha=0.5", 0.5, mu, sg, True), ("alpha=1", 1.0, mu, sg, True),
                 ("alpha=1, (mu,sigma)=bank mean", 1.0, mu_ref, sg_ref, True),
                 ("alpha=1, plain AdaIN", 1.0, mu, sg, False)]
        for name, alpha, m_, s_, rel in conds:
            old = model.config             # frozen dataclass: swap a copy in for the plain-AdaIN variant
            model.config = dataclasses.replace(old, relative_adain=rel)
            t0 = time.perf_counter()
            clips = sample_character(model, extra, f_p, m_, s_, frames=frames, variations=2, seed=0, alpha=alpha,
                                     steps=args.steps)
            model.config = old
            f = pr.probe(source, clips)
            rows.append({"style": style, "condition": name, **f.to_dict(),
                         "seconds": round(time.perf_counter() - t0, 1)})
            print(f"{style:8s} {name:32s} speed x{f.speed_ratio:.2f}  spread x{f.spread_ratio:.2f}  "
                  f"seeds {f.seed_distance:.3f}", flush=True)
    half = extra.spec.source_frames // 2
    f_p, mu, sg = bank.f_p.mean(0), bank.mu.mean(0), bank.sigma.mean(0)
    scale = pr.half_clip_self_distance(source)
    a = sample_character(model, extra, f_p, mu, sg, frames=frames, variations=1, seed=0, alpha=0.0, steps=args.steps)[0]
    b = sample_character(model, extra, f_p, mu, sg, frames=frames, variations=1, seed=1, alpha=0.0, steps=args.steps)[0]
    orig = nets.SinusoidalPositionalEncoding.forward
    nets.SinusoidalPositionalEncoding.forward = lambda self, pos: orig(self, pos + float(half))
    try:
        c = sample_character(model, extra, f_p, mu, sg, frames=frames, variations=1, seed=1, alpha=0.0,
                             steps=args.steps)[0]
    finally:
        nets.SinusoidalPositionalEncoding.forward = orig
    same, shifted = pr.clip_distance(a, b) / scale, pr.clip_distance(a, c) / scale
    rows.append({"condition": "phase test", "seed_distance_same_code": round(same, 4),
                 "seed_distance_code_shifted": round(shifted, 4), "shift_frames": half})
    print(f"phase test: seeds 0 vs 1 {same:.3f}; with the time code shifted by {half} frames {shifted:.3f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
