#!/usr/bin/env python
"""What the stance-foot term (``CharacterTrainConfig.nu_foot``) costs per training step:
short default-preset runs of one character with and without it, alternated in one process
(the machine's speed drifts from hour to hour: compare only figures of one call).

    python benchmarks/foot_term_cost.py [--glb data/characters/zeroad/horse.glb]
        [--animation walk] [--steps 150] [--repeats 3]

Prints the CPU seconds per step of each run (from the runs' logs, the first logged step
left out) and the ratio of the medians. One torch thread. A script, not a test.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--glb", type=Path, default=Path("data/characters/zeroad/horse.glb"))
    ap.add_argument("--animation", default="walk")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    ap.add_argument("--prompts", type=Path, default=Path("models/characters/horse-walk/prompts.npz"),
                    help="a prompt set (prompts.npz of any run), so no run builds its own")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    import torch

    from motions_runtime.formats import load_motion
    from motions_training.train_character import CharacterTrainConfig, PromptSet, train_character

    torch.set_num_threads(1)
    prompts = PromptSet.load(args.prompts)
    motion = load_motion(args.glb, args.animation)
    per_step: dict[float, list[float]] = {0.0: [], 1.0: []}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for nu in per_step:
                run = Path(tmp) / f"nu{nu:g}"
                shutil.rmtree(run, ignore_errors=True)
                cfg = CharacterTrainConfig(steps=args.steps, nu_foot=nu, log_every=50, checkpoint_every=10 ** 9)
                train_character(run, motion, args.style_model, cfg, prompts=prompts)
                logs = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
                per_step[nu].append((logs[-1]["cpu"] - logs[0]["cpu"]) / (logs[-1]["step"] - logs[0]["step"]))
    med = {nu: sorted(v)[len(v) // 2] for nu, v in per_step.items()}
    for nu, v in per_step.items():
        print(f"nu_foot {nu:g}: CPU s per step " + " ".join(f"{x:.4f}" for x in v) + f" (median {med[nu]:.4f})")
    print(f"with / without the term: x{med[1.0] / med[0.0]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
