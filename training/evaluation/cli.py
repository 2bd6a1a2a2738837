"""``motions-eval``: the command line of the evaluation (``motions_training.evaluation``)."""

from __future__ import annotations

import logging
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from motions_runtime.errors import MotionsError

from motions_training.evaluation.protocol import METHODS, QUICK, REPO, SOURCES, EvalConfig


def main(argv: list[str] | None = None) -> int:
    """``motions-eval``: the Table-1 protocol (``--quick``: the CI-sized version)."""
    import argparse

    from motions_training import evaluation

    ap = argparse.ArgumentParser(prog="motions-eval", description=evaluation.__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny models, two sources, two prompts, two samples (CI)")
    ap.add_argument("--out", type=Path, default=None, help="work folder (default runs/eval or runs/eval-quick)")
    ap.add_argument("--docs", type=Path, default=None, help="where results.md/json and the PNGs go (default docs/)")
    ap.add_argument("--stem", default=None, help="report file stem (default results, results-quick for --quick)")
    ap.add_argument("--style-model", type=Path, default=REPO / "models" / "style" / "model.safetensors")
    ap.add_argument("--sources", nargs="+", default=None, choices=sorted(SOURCES))
    ap.add_argument("--methods", nargs="+", default=None, choices=sorted(METHODS))
    ap.add_argument("--styles", nargs="+", default=None)
    ap.add_argument("--steps", type=int, default=None, help="training steps per model (every method)")
    ap.add_argument("--samples", type=int, default=None, help="N samples per (source, prompt)")
    ap.add_argument("--sample-steps", type=int, default=None)
    ap.add_argument("--max-minutes", type=float, default=None, help="wall-clock cap per model")
    ap.add_argument("--seed", type=int, default=None,
                    help="the protocol's seed: training, prompt bank, motion prompts and sampling (default 0); "
                         "another seed is a replicate of the whole protocol")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--no-probe-study", action="store_true",
                    help="skip the probe study (committed bundles, default-preset species)")
    ap.add_argument("--probe-retrain", action="store_true",
                    help="train the probe species again instead of reusing their committed default-preset runs")
    ap.add_argument("--discussion", type=Path, default=None, help="a markdown file appended as the discussion")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    cfg = QUICK if args.quick else EvalConfig()
    over = {k: v for k, v in {"sources": args.sources and tuple(args.sources),
                              "methods": args.methods and tuple(args.methods),
                              "styles": args.styles and tuple(args.styles), "steps": args.steps,
                              "samples": args.samples, "sample_steps": args.sample_steps,
                              "max_minutes": args.max_minutes, "workers": args.workers,
                              "threads": args.threads, "seed": args.seed}.items() if v is not None}
    if args.probe_retrain:
        over["probe_reuse"] = False
    if args.no_probe_study:
        over |= {"probe_bundles": (), "probe_species": ()}
    cfg = replace(cfg, **over)
    out = args.out or REPO / "runs" / ("eval-quick" if args.quick else "eval")
    docs = args.docs or REPO / "docs"
    stem = args.stem or ("results-quick" if args.quick else "results")
    command = "motions-eval " + shlex.join(argv if argv is not None else sys.argv[1:])
    try:
        import torch

        torch.set_num_threads(cfg.threads if cfg.workers <= 1 else 1)
        discussion = args.discussion.read_text() if args.discussion else ""
        res = evaluation.evaluate(cfg, out, docs, args.style_model, command, stem, discussion)
    except MotionsError as e:
        print(f"motions-eval: error: {e}", file=sys.stderr)
        return 2
    for m in sorted(res["mean_rank"], key=lambda m: res["mean_rank"][m]):
        print(f"{m:>16}: mean rank {res['mean_rank'][m]:.2f}")
    print(f"wrote {docs / (stem + '.md')} and {docs / (stem + '.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
