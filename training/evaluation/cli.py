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
    """``motions-eval``: the Table-1 protocol (``--quick``: the CI-sized version);
    ``motions-eval real-style ...``: the "Real styles" section (:func:`real_style_main`)."""
    import argparse

    from motions_training import evaluation

    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["real-style"]:
        return real_style_main(args_in[1:])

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


def real_style_main(argv: list[str]) -> int:
    """``motions-eval real-style --bundle DIR[:CHARACTER_FILE] ...``: does each bundle's output
    move the way real people move a style (``evaluation.real_style_section``)? Merges key
    ``real_style`` into ``<docs>/results.json`` and the "Real styles" section into
    ``<docs>/results.md``, writes ``<docs>/real-style-<bundle>-<style>.png`` and prints the
    gates per bundle. Name every bundle to compare (a permissive, operators-only bundle is the
    baseline): the key is replaced as a whole."""
    import argparse
    import os
    import time

    from motions_training.evaluation import real_style_section as R

    ap = argparse.ArgumentParser(prog="motions-eval real-style", description=real_style_main.__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", action="append", default=[], metavar="DIR[:CHARACTER_FILE]",
                    help="a bundle and its character file (default: the manifest's character.source_file under "
                         "the sample data); repeat for several")
    ap.add_argument("--matching", action="append", default=[], metavar="DIR[:CHARACTER_FILE]",
                    help="also measure the training-free matching engine with this bundle's bank and training "
                         "clip (real styles take their fitted profiles); repeat for several")
    ap.add_argument("--matching-init", action="append", default=[], metavar="DIR[:CHARACTER_FILE]",
                    help="also measure the bundle's denoiser started from matching-engine variations of its training "
                         "clip (stylize --init matching); repeat for several")
    ap.add_argument("--seeds", type=int, default=R.SectionConfig.seeds,
                    help=f"variations per prompt (default {R.SectionConfig.seeds})")
    ap.add_argument("--motion-traits", choices=["transfer", "nearest"], default="transfer",
                    help="matching rows: a motion prompt carries its own measured traits (transfer, stylize's "
                         "default) or takes the style its lookup reached (nearest)")
    ap.add_argument("--styles", nargs="+", default=None, choices=R.SCORED_STYLES, help="default: all six")
    ap.add_argument("--frames", type=int, default=None, help="output length (default: the bundle's)")
    ap.add_argument("--steps", type=int, default=None, help="sampler steps (default: the bundle's)")
    ap.add_argument("--no-plant-feet", action="store_true", help="sample without foot planting")
    ap.add_argument("--retrieval-contents", nargs="+", default=None,
                    help="contents of the held-out takes used as retrieval prompts (default: all)")
    ap.add_argument("--data", type=Path, default=None, help="the Bandai-Namco folder "
                                                            "(default ../shared/data/human/bandai-namco-2)")
    ap.add_argument("--docs", type=Path, default=None, help="where results.md/json and the PNGs go (default docs/)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    docs = args.docs or REPO / "docs"
    command = "motions-eval " + shlex.join(["real-style", *argv])
    t0, load0 = time.perf_counter(), os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    try:
        from tqdm import tqdm

        specs = ([R.parse_bundle_arg(b) for b in args.bundle] + [R.parse_bundle_arg(b, "matching") for b in args.matching]
                 + [R.parse_bundle_arg(b, "matching-init") for b in args.matching_init])
        cfg = R.SectionConfig(seeds=args.seeds, styles=tuple(args.styles or R.SCORED_STYLES), frames=args.frames,
                              steps=args.steps, plant_feet=not args.no_plant_feet,
                              retrieval_contents=args.retrieval_contents and tuple(args.retrieval_contents),
                              motion_traits=args.motion_traits)
        bar = tqdm(desc="real styles", unit="prompt", dynamic_ncols=True, disable=None)

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        res = R.measure_real_styles(specs, cfg, folder=args.data, docs=docs, progress=progress)
        bar.close()
        mpath, jpath = R.write_section(res, docs, command=command, started=t0, load_before=load0)
    except MotionsError as e:
        print(f"motions-eval real-style: error: {e}", file=sys.stderr)
        return 2
    for name, b in res["bundles"].items():
        print(f"{name} ({b['bank']} bank):")
        for k, g in b["gates"].items():
            print(f"  {R.GATES[k][0]:>52}: {g['value']}/{g['of']} (need {g['need']}) "
                  f"{'pass' if g['pass'] else 'FAIL'}")
    print(f"wrote the Real styles section of {mpath}, key {R.RESULTS_KEY!r} of {jpath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
