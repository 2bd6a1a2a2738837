#!/usr/bin/env python
"""Where a TSD model's frame-to-frame roughness comes from: the joint-token stage (stride
``joint_stride``, linearly upsampled) against the full-rate detail head (``detail_head``), at
the last denoising call of a sampled batch.

    python benchmarks/detail_share.py RUN_OR_MODEL ... [--prompt "an old man walking"]
        [--prompts-from models/characters/horse-walk/prompts.npz] [--seeds 4] [--steps 50]

Each argument is a run folder or a ``model.safetensors``. Per model: ``--seeds`` clips of 2×
the source (DDIM ``--steps``, α = 1, seed 0) are sampled; at the last call of the denoiser the
two parts of the joint channels (normalised units) are recorded and printed: their RMS and
their high-frequency energy (mean |second difference over frames|). The prompt's (f_p, μ, σ)
come from a committed prompt bank (``--prompts-from``), the same for every model compared.
A script, not a test.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from motions_runtime import diffusion as dif


def _hf(x: np.ndarray) -> float:
    return float(np.abs(x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]).mean())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", type=Path, nargs="+")
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    ap.add_argument("--prompts-from", type=Path, default=Path("models/characters/horse-walk/prompts.npz"))
    ap.add_argument("--prompt", default="an old man walking")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=dif.DEFAULT_DDIM_STEPS)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import PromptSet, load_character_model, sample_character

    sm, _ = load_checkpoint(args.style_model)
    ps = PromptSet.load(args.prompts_from)
    f_p, mu, sg = ps.bank.lookup(ps.text_emb[ps.texts.index(args.prompt)])
    print("| model | joint stage RMS | joint stage HF | detail head RMS | detail head HF | sum HF |")
    print("|---|---:|---:|---:|---:|---:|")
    for path in args.models:
        file = path / "model.safetensors" if path.is_dir() else path
        model, ck = load_character_model(file, sm)
        if not model.config.detail_head:
            print(f"| {path} | (no detail head) | | | | |")
            continue
        seen: dict[str, np.ndarray] = {}
        joints, canonical = model._joints, model._canonical

        def record_joints(f, t, _j=joints):
            out = _j(f, t)
            seen["joints"] = out.detach().numpy()
            return out

        def record_detail(*a, _c=canonical, **k):
            f_omega, root, detail = _c(*a, **k)
            seen["detail"] = detail.detach().numpy()
            return f_omega, root, detail

        model._joints, model._canonical = record_joints, record_detail
        sample_character(model, ck, f_p, mu, sg, frames=2 * ck.spec.source_frames, variations=args.seeds, seed=0,
                         alpha=dif.DEFAULT_ALPHA, steps=args.steps)
        j, d = seen["joints"], seen["detail"]
        print(f"| {path} | {np.sqrt((j ** 2).mean()):.3f} | {_hf(j):.4f} | {np.sqrt((d ** 2).mean()):.3f} | "
              f"{_hf(d):.4f} | {_hf(j + d):.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
