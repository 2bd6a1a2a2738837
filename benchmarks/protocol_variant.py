#!/usr/bin/env python
"""Experiment: a variant of our TSD model trained at the protocol's 1000 steps against the
protocol's own models of the same sources (ours and ``no_tet``), each measured by the same call.

Variants:
- ``--nu-foot W`` (session 11, docs/training.md "Feet that stay planted"): the stance-foot
  term at weight W (``CharacterTrainConfig.nu_foot``; the protocol's models of session 10
  were trained without it);
- ``--variant highpass`` (session 10, docs/training.md "Where the frame-to-frame roughness
  comes from"): the detail head high-passed (its own stride-k low-pass removed, by an
  in-process patch of ``TSDModel._canonical``); ``--variant lowpass``: a 5-tap binomial
  filter over its frames instead (session 11).

    python benchmarks/protocol_variant.py horse_walk human_walk [--work runs/eval-s10]
        [--out runs/s10/hp] [--nu-foot 1 | --variant lowpass]

``--work`` is an evaluation work folder with its models and prompt set (``motions-eval
--out DIR``); the variant's models are trained into ``--out`` (kept: a second call only
measures). Per (source, method) one line: jitter, foot skating, old–zombie posture
separation, speed ratio and seed distance of 6 clips per prompt of 2× the source (DDIM 50,
α = 1, seed 0), for the protocol's model and the variant. A script, not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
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
    ap.add_argument("--nu-foot", type=float, default=None, help="instead of a detail variant: train with this "
                    "weight of the stance-foot term (CharacterTrainConfig.nu_foot); default: the protocol model's")
    ap.add_argument("--variant", choices=("highpass", "lowpass"), default="highpass",
                    help="highpass: the head's own stride-k low-pass subtracted; lowpass: a 5-tap binomial "
                         "filter over frames")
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

    def variant_detail(self, *a, **k):
        f_omega, root, detail = plain(self, *a, **k)
        if detail is not None:
            s = self.config.joint_stride
            if args.variant == "highpass":
                detail = detail - T.temporal_upsample(T.temporal_downsample(detail, s), s, detail.shape[1])
            else:
                t = detail.shape[1]
                xp = torch.cat([detail[:, :1]] * 2 + [detail] + [detail[:, -1:]] * 2, dim=1)
                detail = (xp[:, 0:t] + 4 * xp[:, 1:t + 1] + 6 * xp[:, 2:t + 2] + 4 * xp[:, 3:t + 3]
                          + xp[:, 4:t + 4]) / 16.0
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
                protocol = load_character_model(args.work / "models" / key / meth / "model" / "model.safetensors", sm)
                a = measure(*protocol, src)
                T.TSDModel._canonical = variant_detail if args.nu_foot is None else plain
                run = args.out / key / meth
                # the protocol's budget with the protocol model's own foot term (0 before session 11)
                saved = protocol[1].train
                nu_foot = saved.get("nu_foot", 0.0) if args.nu_foot is None else args.nu_foot
                tc = dataclasses.replace(train_config(EvalConfig(), meth), nu_foot=nu_foot)
                if not (run / "model.safetensors").exists():
                    train_character(run, src, args.style_model, tc, prompts=ps,
                                    source={"file": SOURCES[key].file, "animation": SOURCES[key].animation})
                b = measure(*load_character_model(run / "model.safetensors", sm), src)
                what = f"{args.variant} detail" if args.nu_foot is None else f"nu_foot {args.nu_foot:g}"
                print(f"{key} {meth:15s} protocol: {fmt(a)} | {what}: {fmt(b)}", flush=True)
    finally:
        T.TSDModel._canonical = plain
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
