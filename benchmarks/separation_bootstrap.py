"""How sure is the probe study's posture separation? A bootstrap over the sampled clips of
an evaluation work folder (docs/training.md, "The three bundles retrained with the root
weight").

For each probe-study group (the committed bundles, the default-preset species) the two
prompts' clips are resampled by seed index with replacement, the same indices for both
prompts (so that seed i of one prompt still meets seed i of the other, as
``probe.style_separation`` pairs them), and the posture separation is computed again
(pairs of a clip with itself left out of the within-prompt mean).

    python benchmarks/separation_bootstrap.py --work runs/probe-s13 [--resamples 300] [--seed 0]

Prints one markdown row per group: the separation of all clips, the 5th-95th percentile of
the resampled ones, and the share of resamplings at or above 1.5.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

GROUPS = ("wuson-walk", "horse-walk", "spearman-walk", "chicken_walk", "wolf_walk", "tiger_walk")
PROMPTS = ("old/text", "zombie/text")


def separation(poses: dict[str, list[np.ndarray]], idx: np.ndarray) -> float:
    """Posture separation of the clips ``idx`` (the same seed indices in every prompt)."""
    from motions_training.probe import quat_angle

    def d(a, b):
        return float(quat_angle(a, b).mean())

    names = list(poses)
    within = [d(poses[n][i], poses[n][j]) for n in names for a, i in enumerate(idx) for j in idx[a + 1:] if i != j]
    between = [d(poses[n][i], poses[m][i]) for k, n in enumerate(names) for m in names[k + 1:] for i in idx]
    return float(np.mean(between) / max(np.mean(within), 1e-12))


def main(argv: list[str] | None = None) -> int:
    from motions_training.evaluation.data import load_samples, load_source, sample_path
    from motions_training.evaluation.methods import bundle_source
    from motions_training.evaluation.protocol import PROBE_METHOD, SOURCES
    from motions_training.probe import mean_pose

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, required=True, help="an evaluation work folder with the probe study's samples")
    ap.add_argument("--resamples", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    rng = np.random.default_rng(args.seed)
    print("| group | posture separation | resampled 5th-95th percentile | share >= 1.5 |")
    print("|---|---|---|---|")
    for g in GROUPS:
        bundle = g in ("wuson-walk", "horse-walk", "spearman-walk")
        src = load_source(bundle_source(g) if bundle else SOURCES[g])
        method = "bundle" if bundle else PROBE_METHOD
        poses = {p: [mean_pose(c.local_rot) for c in load_samples(sample_path(args.work, g, method, p), src.skeleton)]
                 for p in PROMPTS}
        n = min(len(v) for v in poses.values())
        full = separation(poses, np.arange(n))
        boots = np.array([separation(poses, rng.integers(0, n, n)) for _ in range(args.resamples)])
        lo, hi = np.percentile(boots, [5, 95])
        print(f"| {g} | {full:.2f} | {lo:.2f}-{hi:.2f} | {np.mean(boots >= 1.5):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
