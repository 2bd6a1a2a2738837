#!/usr/bin/env python
"""How many 0 A.D. clips per action the evaluation's classifiers need (``EvalConfig.
classifier_cap``): style and action accuracy on held-out source clips over several splits,
and what the action classifier calls each human source of the protocol.

    python benchmarks/classifier_cv.py [--caps 6 12 20] [--splits 5]

Per cap: the style library of ``build_classifiers`` (the DeepMimic clips and ``cap`` 0 A.D.
walks, runs and idles per action, every style operator, 60-frame windows), split by source
clip (``style_library.split``, 20 % held out) with split seeds 0..splits-1; printed, one
markdown row each: windows, mean ± std held-out accuracy of the style and the action
classifier, and the action that the split-0 classifier gives the majority of each human
source's own windows (each should be its own action). A script, not a test.
"""

from __future__ import annotations

import argparse
import logging
from collections import Counter


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--caps", type=int, nargs="+", default=[6, 12, 20])
    ap.add_argument("--splits", type=int, default=5)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    import numpy as np
    import torch

    from motions_runtime import paths
    from motions_training.evaluation.classifier import Classifier, motion_descriptor, window_descriptors
    from motions_training.evaluation.data import load_source
    from motions_training.evaluation.protocol import SOURCES
    from motions_training.style_data import _cap_per_action
    from motions_training.style_library import build_style_library, load_default_sources, split

    torch.set_num_threads(1)
    humans = [k for k, s in SOURCES.items() if s.human]
    own = {k: window_descriptors(load_source(SOURCES[k])) for k in humans}
    base = load_default_sources(paths.data_dir(), include=("deepmimic",))
    zeroad = load_default_sources(paths.shared_data_dir(), include=("zeroad",), zeroad_actions=("walk", "run", "idle"))
    print("| cap | windows | style held-out | action held-out | " + " | ".join(humans) + " |")
    print("|---:|---:|---|---|" + "---|" * len(humans))
    for cap in args.caps:
        lib = build_style_library(base + _cap_per_action(zeroad, cap, 0), window=60, stride=30, styles=None,
                                  intensities=(1.0,), seed=0)
        x = np.stack([motion_descriptor(s.motion) for s in lib])
        at = {id(s): i for i, s in enumerate(lib)}
        acc: dict[str, list[float]] = {"style": [], "action": []}
        called = {}
        for seed in range(args.splits):
            train, test = split(lib, 0.2, seed=seed)
            for attr in acc:
                names = sorted({getattr(s, attr) for s in lib})
                pick = lambda ss: (x[[at[id(s)] for s in ss]], np.array([names.index(getattr(s, attr)) for s in ss]))  # noqa: E731
                c = Classifier(names).fit(*pick(train), seed=0)
                acc[attr].append(c.accuracy(*pick(test)))
                if attr == "action" and seed == 0:
                    called = {k: Counter(names[i] for i in c.predict(v)).most_common(1)[0][0] for k, v in own.items()}
        cells = " | ".join(f"{np.mean(v):.3f} ± {np.std(v):.3f}" for v in acc.values())
        print(f"| {cap} | {len(lib)} | {cells} | " + " | ".join(f"{called[k]} ({SOURCES[k].action})" for k in humans)
              + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
