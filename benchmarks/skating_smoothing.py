#!/usr/bin/env python
"""Where foot skating comes from (docs/training.md "Feet that stay planted"):
the evaluation's own samples measured as sampled, with the joint rotations smoothed over
time, and with the root's path smoothed over time (a Gaussian of ``--sigma`` frames,
``style_ops.smooth``; rotations renormalised). Fast noise would leave with either
smoothing; slow drift of a stance foot stays.

    python benchmarks/skating_smoothing.py [--work runs/eval-s10] [--prompt old-text]
        [--sources horse_walk human_walk] [--sigma 1]

Per (source, method) one line: jitter and foot skating (``metrics``, the evaluation's
figures) of the work folder's samples of one prompt. A script, not a test.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

METHODS = ("motions", "motions_no_tet", "motions_no_gcl", "motions_clip", "sinmdm_star", "genmm_star")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path("runs/eval-s10"))
    ap.add_argument("--prompt", default="old-text", help="a sample file stem of the work folder")
    ap.add_argument("--sources", nargs="+", default=["horse_walk", "human_walk"])
    ap.add_argument("--sigma", type=float, default=1.0, help="Gaussian width in frames")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    from motions_runtime.bodyparts import body_parts
    from motions_runtime.motion import Motion
    from motions_training import metrics as M
    from motions_training.evaluation.data import load_samples, load_source
    from motions_training.evaluation.protocol import SOURCES
    from motions_training.style_ops import smooth

    for key in args.sources:
        src = load_source(SOURCES[key])
        sk, feet = src.skeleton, body_parts(src.skeleton).feet
        print(f"{key}: source jitter {M.jitter(src):.2f}, foot skating {M.foot_skating(src, feet):.3f}")
        for meth in METHODS:
            path = args.work / "samples" / key / meth / f"{args.prompt}.npz"
            if not path.exists():
                continue
            figs = []
            for m in load_samples(path, sk):
                q = smooth(m.local_rot, args.sigma)
                q /= np.linalg.norm(q, axis=-1, keepdims=True)
                rot = Motion(sk, q, m.root_pos, m.fps)
                root = Motion(sk, m.local_rot, smooth(m.root_pos, args.sigma), m.fps)
                figs.append([f(x) for x in (m, rot, root) for f in (M.jitter, lambda x: M.foot_skating(x, feet))])
            j, s, jr, sr, jo, so = np.mean(figs, axis=0)
            print(f"  {meth:15s} as sampled: jitter {j:.2f} skate {s:.3f} | rotations smoothed: jitter {jr:.2f} "
                  f"skate {sr:.3f} | root smoothed: jitter {jo:.2f} skate {so:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
