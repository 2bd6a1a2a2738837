#!/usr/bin/env python
"""Train one protocol source (``motions-eval``'s, e.g. the canonical human run) with the
default preset (``CharacterTrainConfig()``, 6000 steps), optionally with another
``root_weight``: what a user's travelling clip gets from the default training
(docs/training.md "Feet that stay planted, without holding the root back"). Measure the run
with ``benchmarks/root_travel.py --models OUT/model.safetensors``.

    python benchmarks/train_default_preset.py human_run --out runs/s12/run-default-rw10 [--root-weight 1]
        [--prompts runs/eval-s12b/prompts.npz]

One torch thread. A script, not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", help="a motions-eval source key, e.g. human_run")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--root-weight", type=float, default=None, help="default: the preset's")
    ap.add_argument("--prompts", type=Path, default=Path("runs/eval-s12b/prompts.npz"),
                    help="a prompt set (an evaluation work folder's prompts.npz)")
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    import torch

    from motions_training.evaluation.data import load_source
    from motions_training.evaluation.protocol import SOURCES
    from motions_training.train_character import CharacterTrainConfig, PromptSet, train_character

    torch.set_num_threads(1)
    cfg = CharacterTrainConfig()
    if args.root_weight is not None:
        cfg = dataclasses.replace(cfg, root_weight=args.root_weight)
    src = SOURCES[args.source]
    train_character(args.out, load_source(src), args.style_model, cfg, prompts=PromptSet.load(args.prompts),
                    source={"file": src.file, "animation": src.animation})
    print(f"wrote {args.out / 'model.safetensors'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
