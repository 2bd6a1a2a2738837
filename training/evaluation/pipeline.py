"""The whole protocol in one call: prepare, train and sample (resumable), measure, probe,
rank, report."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from motions_training.evaluation.classifier import build_classifiers
from motions_training.evaluation.data import prepare
from motions_training.evaluation.measure import evaluate_samples, source_reference
from motions_training.evaluation.probe_section import probe_section
from motions_training.evaluation.protocol import BASELINE_SET, EvalConfig, build_prompts
from motions_training.evaluation.ranking import bootstrap_best, mean_ranks
from motions_training.evaluation.report import contact_sheets, write_report
from motions_training.evaluation.runner import plan_jobs, run_jobs


def _run_and_log(cfg: EvalConfig, out: Path, style_model: Path, jobs) -> list[dict]:
    """Run the pending jobs with a progress bar, append their entries to ``jobs.jsonl`` and
    return the work folder's entries, the latest one per (source, method, model): a job run
    again (its samples removed) replaces its old entry."""
    from tqdm import tqdm

    path = out / "jobs.jsonl"
    bar = tqdm(total=len(jobs), desc="train + sample", unit="model", dynamic_ncols=True, disable=None)

    def done(i: int, n: int, d: dict) -> None:
        # one line per finished job, so an interrupted run keeps the entries of its jobs
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps(d) + "\n")
        bar.update(1)

    run_jobs(jobs, cfg, out, style_model, progress=done)
    bar.close()
    if not path.exists():
        return []
    latest = {}
    for line in path.read_text().splitlines():
        d = json.loads(line)
        latest[(d.get("source"), d.get("method"), d.get("model"))] = d
    return list(latest.values())


def evaluate(cfg: EvalConfig, out: Path, docs: Path, style_model: Path, command: str, stem: str = "results",
             discussion: str = "") -> dict:
    """The whole protocol (package docstring); writes ``docs/<stem>.md/.json`` and the
    contact sheets, and returns what ``results.json`` holds."""
    from tqdm import tqdm

    cfg.validate()
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    info = prepare(cfg, out, style_model)
    prompts = build_prompts(cfg)
    jobs_all = _run_and_log(cfg, out, style_model, plan_jobs(cfg, prompts, info))
    clf = build_classifiers(cfg, cfg.seed)
    bar = tqdm(total=len(cfg.sources) * len(cfg.methods) * len(prompts), desc="metrics", unit="row",
               dynamic_ncols=True, disable=None)
    rows = evaluate_samples(cfg, out, style_model, prompts, clf, progress=lambda i, n: bar.update(1))
    bar.close()
    ranks, by_metric = mean_ranks(rows, list(cfg.methods))
    base = [m for m in BASELINE_SET if m in cfg.methods]
    vs_base, vs_base_by_metric = mean_ranks(rows, base) if len(base) > 1 else ({}, {})
    extras = {"prompts": {p.key: {"text": p.text, **info.get(p.key, {})} for p in prompts},
              "classifier_windows": clf.windows, "style_classifier_heldout_acc": clf.style_heldout_acc,
              "action_classifier_heldout_acc": clf.action_heldout_acc, "style_classes": len(clf.style.classes),
              "action_classes": len(clf.action.classes), "jobs": jobs_all,
              "machine": f"{os.cpu_count()} CPU cores", "discussion": discussion,
              "source_reference": source_reference(cfg, clf), "mean_rank_vs_baselines": vs_base,
              "mean_rank_vs_baselines_by_metric": vs_base_by_metric,
              "vs_baselines_bootstrap_best": bootstrap_best(rows, base, seed=cfg.seed) if len(base) > 1 else {},
              "probe": probe_section(cfg, out, prompts)}
    pics = contact_sheets(cfg, out, docs, prompts, stem)
    extras["seconds"] = time.perf_counter() - t0
    write_report(rows, ranks, by_metric, cfg, docs, command, extras, pics, stem)
    return {"rows": rows, "mean_rank": ranks, "mean_rank_by_metric": by_metric, **extras}
