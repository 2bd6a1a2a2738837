"""Ranking the methods (``mean_rank``) and how robust the winner is (a bootstrap over the
(source, prompt) groups)."""

from __future__ import annotations

import numpy as np

from motions_training.evaluation.protocol import RANKED


def mean_ranks(rows: list[dict], methods: list[str]) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """Per (source, prompt) group and ranked metric, rank the methods (1 = best, ties share
    the mean rank); returns (mean over everything, mean per metric) per method."""
    groups: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        groups.setdefault((r["source"], r["prompt"]), {})[r["method"]] = r
    per_metric = {m: {k: [] for k in RANKED} for m in methods}
    for g in groups.values():
        present = [m for m in methods if m in g]
        for k, sign in RANKED.items():
            vals = np.array([-sign * g[m][k] for m in present], dtype=np.float64)   # lower = better
            if not np.all(np.isfinite(vals)):
                continue
            order = vals.argsort(kind="stable")
            ranks = np.empty(len(vals))
            ranks[order] = np.arange(1, len(vals) + 1)
            for v in np.unique(vals):                       # ties share the mean rank
                ranks[vals == v] = ranks[vals == v].mean()
            for m, rk in zip(present, ranks):
                per_metric[m][k].append(float(rk))
    by_metric = {m: {k: float(np.mean(v)) for k, v in d.items() if v} for m, d in per_metric.items()}
    overall = {m: float(np.mean([x for v in d.values() for x in v])) if any(d.values()) else float("nan")
               for m, d in per_metric.items()}
    return overall, by_metric


def bootstrap_best(rows: list[dict], methods: list[str], n: int = 1000, seed: int = 0) -> dict[str, float]:
    """How robust the winner of :func:`mean_ranks` is: the fraction of ``n`` resamplings of
    the (source, prompt) groups, with replacement, in which each method has the lowest
    mean rank (ties count for every tied method)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["method"] in methods:
            groups.setdefault((r["source"], r["prompt"]), []).append(r)
    keys = sorted(groups)
    rng = np.random.default_rng(seed)
    wins = dict.fromkeys(methods, 0)
    for _ in range(n):
        pick = rng.integers(0, len(keys), len(keys))
        sample = [r | {"prompt": f"{r['prompt']}#{i}"} for i, k in enumerate(pick) for r in groups[keys[k]]]
        ranks, _ = mean_ranks(sample, methods)
        best = min(ranks.values())
        for m, v in ranks.items():
            wins[m] += v == best
    return {m: w / n for m, w in wins.items()}
