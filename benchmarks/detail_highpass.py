#!/usr/bin/env python
"""Experiment (session 10, docs/training.md "Where the frame-to-frame roughness comes from"):
the detail head high-passed (its own stride-k low-pass removed, by an in-process patch of
``TSDModel._canonical``), trained at the protocol's 1000 steps, against the protocol's own
models of the same sources (ours and ``no_tet``), each measured by the same call.

    python benchmarks/detail_highpass.py horse_walk human_walk [--work runs/eval-s10]
        [--out runs/s10/hp]

``--work`` is an evaluation work folder with its models and prompt set (``motions-eval
--out DIR``); the high-passed models are trained into ``--out`` (kept: a second call only
measures). Per (source, method) one line: jitter, foot skating, old–zombie posture
separation, speed ratio and seed distance of 6 clips per prompt of 2× the source (DDIM 50,
α = 1, seed 0), for the protocol's model and the high-passed one. A script, not a test.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

TEXTS = {"old": "an old man walking", "zombie": "walking like a zombie"}
METHODS = ("motions", "motions_no_tet")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sources", nargs="+")
    ap.add_argument("--work", type=Path, default=Path("runs/eval-s10"))
    ap.add_argument("--out", type=Path, default=Path("runs/s10/hp"))
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    import torch

    from motions_runtime.bodyparts import body_parts
    from motions_training import metrics as M
    from motions_training import probe as pr
    from motions_training import tsd_model as T
    from motions_training.evaluation import EvalConfig
    from motions_training.evaluation.data import load_source
    from motions_training.evaluation.methods import train_config
    from motions_training.evaluation.protocol import SOURCES
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import PromptSet, load_character_model, sample_character, train_character

    torch.set_num_threads(1)
    ps = PromptSet.load(args.work / "prompts.npz")
    sm, _ = load_checkpoint(args.style_model)
    plain = T.TSDModel._canonical

    def highpassed(self, *a, **k):
        f_omega, root, detail = plain(self, *a, **k)
        if detail is not None:
            s = self.config.joint_stride
            detail = detail - T.temporal_upsample(T.temporal_downsample(detail, s), s, detail.shape[1])
        return f_omega, root, detail

    def measure(model, ck, src) -> tuple[float, ...]:
        clips = {}
        for style, text in TEXTS.items():
            f_p, mu, sg = ps.bank.lookup(ps.text_emb[ps.texts.index(text)])
            clips[style] = sample_character(model, ck, f_p, mu, sg, frames=2 * ck.spec.source_frames, variations=6,
                                            seed=0, alpha=1.0, steps=50)
        feet = body_parts(src.skeleton).feet
        ms = [m for c in clips.values() for m in c]
        return (float(np.mean([M.jitter(m) for m in ms])), float(np.mean([M.foot_skating(m, feet) for m in ms])),
                pr.style_separation(clips, "posture"),
                float(np.mean([pr.probe(src, c).speed_ratio for c in clips.values()])),
                float(np.mean([pr.probe(src, c).seed_distance for c in clips.values()])))

    def fmt(f: tuple[float, ...]) -> str:
        return f"jitter {f[0]:.2f} skate {f[1]:.3f} sep {f[2]:.2f} speed {f[3]:.2f} seeds {f[4]:.2f}"

    try:
        for key in args.sources:
            src = load_source(SOURCES[key])
            for meth in METHODS:
                T.TSDModel._canonical = plain
                a = measure(*load_character_model(args.work / "models" / key / meth / "model" / "model.safetensors", sm),
                            src)
                T.TSDModel._canonical = highpassed
                run = args.out / key / meth
                if not (run / "model.safetensors").exists():
                    train_character(run, src, args.style_model, train_config(EvalConfig(), meth), prompts=ps,
                                    source={"file": SOURCES[key].file, "animation": SOURCES[key].animation})
                b = measure(*load_character_model(run / "model.safetensors", sm), src)
                print(f"{key} {meth:15s} protocol: {fmt(a)} | high-passed detail: {fmt(b)}", flush=True)
    finally:
        T.TSDModel._canonical = plain
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
