#!/usr/bin/env python
"""The Table-1 protocol with one method retrained at another training seed: how far the
training seed alone moves a method's rank (`motions` at seed 1 against the
ablations, docs/results-discussion.md).

Every other method's samples are reused from a copy of the evaluation's work folder, so only
``--method`` is trained and sampled again; the classifiers and the bootstrap keep the
protocol's seed. Usage (repository root; about 35 min of one core for `motions` on the seven
protocol sources)::

    mkdir -p runs/eval-seed1 && cp -r runs/eval/{prompts.npz,protocol.npz,jobs.jsonl,samples} runs/eval-seed1/
    rm -rf runs/eval-seed1/samples/*/motions
    .venv/bin/python benchmarks/eval_seed.py --method motions --seed 1 --out runs/eval-seed1 --docs /tmp/seed1docs

Writes ``DOCS/results.md`` and ``results.json`` like ``motions-eval``. A script, not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCES = json.loads((REPO / "docs" / "results.json").read_text())["config"]["sources"]  # the committed results'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="motions")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True, help="a copy of the evaluation's work folder")
    ap.add_argument("--docs", type=Path, required=True, help="where results.md/json go")
    ap.add_argument("--sources", nargs="+", default=list(SOURCES), help="default: those of docs/results.json")
    args = ap.parse_args(argv)

    import torch

    from motions_training import evaluation
    from motions_training.evaluation import methods

    torch.set_num_threads(1)
    protocol_config = methods.train_config

    def train_config(cfg, method):
        c = protocol_config(cfg, method)
        return dataclasses.replace(c, seed=args.seed) if method == args.method else c

    methods.train_config = train_config  # in-process: one worker, so the patch is seen
    cfg = dataclasses.replace(evaluation.EvalConfig(), workers=1, threads=1, probe_bundles=(), probe_species=(),
                              sources=tuple(args.sources))
    args.docs.mkdir(parents=True, exist_ok=True)
    res = evaluation.evaluate(cfg, args.out.resolve(), args.docs, (REPO / "models" / "style" / "model.safetensors"),
                              f"benchmarks/eval_seed.py --method {args.method} --seed {args.seed}", "results", "")
    for m in sorted(res["mean_rank"], key=lambda m: res["mean_rank"][m]):
        print(f"{m:>16}: mean rank {res['mean_rank'][m]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
