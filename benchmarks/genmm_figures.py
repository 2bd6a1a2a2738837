"""GenMM's figures in docs/evaluation.md ("GenMM on its own"): per source, the wall time
per clip and the motion probe of N clips of 2x the source length (GenMM on the source, the
paper's settings, seed 0).

    OMP_NUM_THREADS=1 python benchmarks/genmm_figures.py wuson_walk human_walk [--clips 10]

Prints one markdown row per source: joints, frames, seconds per clip, speed x, spread x,
seed distance.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time


def main(argv: list[str] | None = None) -> int:
    from motions_training.evaluation.data import load_source
    from motions_training.evaluation.protocol import SOURCES
    from motions_training.genmm import genmm_clips
    from motions_training.probe import probe

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sources", nargs="+", choices=sorted(SOURCES))
    ap.add_argument("--clips", type=int, default=10)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print("| source | joints | frames | s per clip | speed × | spread × | seed distance |")
    print("|---|---|---|---|---|---|---|")
    for key in args.sources:
        m = load_source(SOURCES[key])
        t = time.perf_counter()
        ms = genmm_clips(m, 2 * m.num_frames, args.clips, 0)
        dt = (time.perf_counter() - t) / args.clips
        f = probe(m, ms)
        print(f"| {key} | {m.skeleton.num_joints} | {m.num_frames} | {dt:.3f} | {f.speed_ratio:.2f} | "
              f"{f.spread_ratio:.2f} | {f.seed_distance:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
