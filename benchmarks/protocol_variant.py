#!/usr/bin/env python
"""Experiment: a variant of our TSD model trained at the protocol's 1000 steps against the
protocol's own models of the same sources (ours and ``no_tet``), each measured by the same call.

Variants:
- ``--nu-foot W`` (docs/training.md "Feet that stay planted"): the stance-foot
  term at weight W (``CharacterTrainConfig.nu_foot``; the protocol's models of
  runs/eval-s10 were trained without it);
- ``--foot-weighting uniform|signal`` (docs/training.md "Feet that stay planted,
  without holding the root back"): how the stance-foot term weighs a sample by its noise
  level (``CharacterTrainConfig.foot_weighting``; the protocol's models of
  runs/eval-s11 were trained with "uniform");
- ``--foot-grad joints|all``, ``--root-weight R`` (the same section): whether the
  term's gradient reaches the root, and the x0-MSE's weight of the root channels
  (``CharacterTrainConfig.foot_grad``, ``root_weight``; runs/eval-s11's models: "all", 1). A
  flag left out takes today's default, so give all three to repeat a row of that section;
- ``--variant highpass`` (docs/training.md "Where the frame-to-frame roughness
  comes from"): the detail head high-passed (its own stride-k low-pass removed, by an
  in-process patch of ``TSDModel._canonical``); ``--variant lowpass``: a 5-tap binomial
  filter over its frames instead.

    python benchmarks/protocol_variant.py horse_walk human_walk [--work runs/eval-s10]
        [--out runs/s10/hp] [--nu-foot 1 | --variant lowpass]
        [--foot-weighting signal] [--foot-grad joints] [--root-weight 10] [--methods motions]

``--work`` is an evaluation work folder with its models and prompt set (``motions-eval
--out DIR``); the variant's models are trained into ``--out`` (kept: a second call only
measures). Per (source, method) one line: jitter, foot skating, old–zombie posture
separation, speed ratio, seed distance, the root's travel (mean horizontal root speed over
the source's; "-" for an in-place clip) and, on a human source, the content and style
accuracies (the evaluation's classifiers: the share of windows named by the source's action,
and by the prompt's style) of 6 clips
per prompt of 2× the source (DDIM 50, α = 1, seed 0), for the protocol's model and the
variant. A script, not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path

import numpy as np

from motions_runtime import diffusion as dif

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
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--foot-weighting", choices=("signal", "uniform"), default=None,
                    help="with --nu-foot or alone: the variant's CharacterTrainConfig.foot_weighting "
                         "(default: the training default)")
    ap.add_argument("--foot-grad", choices=("joints", "all"), default=None,
                    help="the variant's CharacterTrainConfig.foot_grad (default: the training default)")
    ap.add_argument("--root-weight", type=float, default=None,
                    help="the variant's CharacterTrainConfig.root_weight (default: the training default)")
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

    clf = []

    def accuracies(key: str, clips: dict) -> tuple[float, float]:
        """(content, style) accuracy of a human source's clips: the evaluation's classifiers,
        the share of windows named by the source's action and by the prompt's style."""
        from motions_training.evaluation.classifier import build_classifiers, window_descriptors
        from motions_training.evaluation.data import to_canonical

        if not SOURCES[key].human:
            return float("nan"), float("nan")
        if not clf:
            clf.append(build_classifiers(EvalConfig(), 0))
        a, s = clf[0].action, clf[0].style
        d = {st: [window_descriptors(to_canonical(m)) for m in ms] for st, ms in clips.items()}
        content = np.mean([np.mean(a.predict(x) == a.classes.index(SOURCES[key].action)) for v in d.values() for x in v])
        style = np.mean([np.mean(s.predict(x) == s.classes.index(st)) for st, v in d.items() for x in v])
        return float(content), float(style)

    def measure(model, ck, src, key) -> tuple[float, ...]:
        clips = {}
        for style, text in TEXTS.items():
            f_p, mu, sg = ps.bank.lookup(ps.text_emb[ps.texts.index(text)])
            clips[style] = sample_character(model, ck, f_p, mu, sg, frames=2 * ck.spec.source_frames, variations=6,
                                            seed=0, alpha=dif.DEFAULT_ALPHA, steps=dif.DEFAULT_DDIM_STEPS)
        feet = body_parts(src.skeleton).feet
        ms = [m for c in clips.values() for m in c]
        s_travel = pr.root_travel(src)
        return (float(np.mean([M.jitter(m) for m in ms])), float(np.mean([M.foot_skating(m, feet) for m in ms])),
                pr.style_separation(clips, "posture"),
                float(np.mean([pr.probe(src, c).speed_ratio for c in clips.values()])),
                float(np.mean([pr.probe(src, c).seed_distance for c in clips.values()])),
                float(np.mean([pr.root_travel(m) for m in ms]) / s_travel) if s_travel > 1e-6 else float("nan"),
                *accuracies(key, clips))

    def fmt(f: tuple[float, ...]) -> str:
        tr = "-" if np.isnan(f[5]) else f"{f[5]:.2f}"
        ca = "" if np.isnan(f[6]) else f" content {f[6]:.2f} style {f[7]:.2f}"
        return (f"jitter {f[0]:.2f} skate {f[1]:.3f} sep {f[2]:.2f} speed {f[3]:.2f} seeds {f[4]:.2f} "
                f"travel {tr}{ca}")

    try:
        for key in args.sources:
            src = load_source(SOURCES[key])
            for meth in args.methods:
                T.TSDModel._canonical = plain
                protocol = load_character_model(args.work / "models" / key / meth / "model" / "model.safetensors", sm)
                a = measure(*protocol, src, key)
                detail_variant = all(getattr(args, f) is None for f in ("nu_foot", "foot_weighting", "foot_grad",
                                                                         "root_weight"))
                T.TSDModel._canonical = variant_detail if detail_variant else plain
                run = args.out / key / meth
                # the protocol's budget with the protocol model's own foot term (0 in the models of runs/eval-s10)
                saved = protocol[1].train
                nu_foot = saved.get("nu_foot", 0.0) if args.nu_foot is None else args.nu_foot
                tc = dataclasses.replace(train_config(EvalConfig(), meth), nu_foot=nu_foot)
                for field in ("foot_weighting", "foot_grad", "root_weight"):
                    if getattr(args, field) is not None:
                        tc = dataclasses.replace(tc, **{field: getattr(args, field)})
                if not (run / "model.safetensors").exists():
                    train_character(run, src, args.style_model, tc, prompts=ps,
                                    source={"file": SOURCES[key].file, "animation": SOURCES[key].animation})
                b = measure(*load_character_model(run / "model.safetensors", sm), src, key)
                what = (f"{args.variant} detail" if detail_variant else
                        f"nu_foot {nu_foot:g}, {tc.foot_weighting}, grad {tc.foot_grad}, root x{tc.root_weight:g}")
                print(f"{key} {meth:15s} protocol: {fmt(a)} | {what}: {fmt(b)}", flush=True)
    finally:
        T.TSDModel._canonical = plain
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
