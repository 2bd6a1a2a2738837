"""The report: ``results.json`` (every row, the ranks, the probe, the jobs) and
``results.md`` (the tables), plus one contact sheet per method."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from motions_runtime.fileio import atomic_write_text

from motions_training.evaluation.data import load_samples, load_source, sample_path
from motions_training.evaluation.protocol import METRICS, RANKED, SOURCES, EvalConfig, Prompt

_LABELS = {"content_fmd": "Content FMD ↓", "style_fmd": "Style FMD ↓", "glo_d": "Glo-D ↑", "loc_d": "Loc-D ↑",
           "style_acc": "Style acc ↑", "content_acc": "Content acc ↑", "foot_skating": "Foot skating ↓",
           "coverage": "Coverage", "jitter": "Jitter"}


def summary_table(rows: list[dict], methods: list[str], human: bool, reference: dict | None = None) -> list[str]:
    """Markdown lines: methods × metrics for human (or non-human) sources, mean ± std
    over the (source, prompt) rows (FMD) or over all samples (per-sample metrics); last, the
    source clips' own foot skating, jitter and (human) content accuracy (``reference``, from
    :func:`source_reference`)."""
    cols = list(METRICS)
    lines = ["| method | " + " | ".join(_LABELS[c] for c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for m in methods:
        rs = [r for r in rows if r["method"] == m and r["human"] == human]
        if not rs:
            continue
        cells = []
        for c in cols:
            v = np.array([r[c] for r in rs], dtype=float)
            if c + "_std" in rs[0] and not c.endswith("fmd"):
                # pooled over samples: total variance = mean within-row var + var of row means
                sd = np.sqrt(np.mean([r[c + "_std"] ** 2 for r in rs]) + v.var())
            else:
                sd = v.std()
            cells.append(f"{v.mean():.3g} ± {sd:.2g}")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    refs = [r for r in (reference or {}).values() if r["human"] == human]
    if refs:
        cells = [(f"{np.mean([r[c] for r in refs]):.3g} ± {np.std([r[c] for r in refs]):.2g}"
                  if all(c in r for r in refs) and c in ("foot_skating", "jitter", "content_acc") else "")
                 for c in cols]
        lines.append("| *source clips* | " + " | ".join(cells) + " |")
    return lines


def _fmt(v) -> str:
    return "–" if v is None or not np.isfinite(v) else f"{v:.2f}"


def rank_table(ranks: dict[str, float], by_metric: dict[str, dict[str, float]]) -> list[str]:
    """Markdown lines: methods by mean rank, with the rank per ranked metric."""
    lines = ["| method | mean rank | " + " | ".join(_LABELS[k] for k in RANKED) + " |",
             "|---" * (len(RANKED) + 2) + "|"]
    for m in sorted(ranks, key=lambda m: ranks[m]):
        lines.append(f"| {m} | {ranks[m]:.2f} | " + " | ".join(f"{by_metric[m].get(k, float('nan')):.2f}"
                                                               for k in RANKED) + " |")
    return lines


def wall_time_table(jobs: list[dict], methods: list[str]) -> list[str]:
    """Markdown lines: per method the jobs run, training minutes per model and sampling
    seconds per clip (mean over the jobs of this work folder)."""
    lines = ["| method | jobs | training, min per model | sampling (generation), s per clip |", "|---|---|---|---|"]
    for m in methods:
        js = [j for j in jobs if j["method"] == m]
        if not js:
            continue
        per_clip = [j.get("seconds_per_clip", j["sample_seconds"] / max(1, j.get("clips", 1))) for j in js]
        train = [j["train_seconds"] / 60 for j in js if j.get("trained_now", True)]
        lines.append(f"| {m} | {len(js)} | {np.mean(train) if train else 0.0:.2f} | {np.mean(per_clip):.3f} |")
    return lines


def probe_tables(probe: dict) -> list[str]:
    """Markdown lines: the probe of the protocol's methods, then the probe study (committed
    bundles, default-preset species), a row per (character, method): the median over its
    prompts of each ratio with their range, and the style separations (every prompt's
    figures stay in results.json's ``probe``)."""
    head = ["| character | method | prompts | speed × | spread × | travel × | seed distance | style separation (frames) "
            "| style separation (posture) |", "|---|---|---|---|---|---|---|---|---|"]

    def spread(g: dict, key: str) -> str:
        v = [f.get(key) for f in g["prompts"].values()]
        v = np.array([x for x in v if x is not None and np.isfinite(x)], dtype=np.float64)
        if not v.size:
            return "–"
        return f"{np.median(v):.2f}" + (f" ({v.min():.2f}–{v.max():.2f})" if v.size > 1 and np.ptp(v) >= 0.005 else "")

    def row(name: str, method: str, g: dict, targets: bool = False) -> str:
        sep = [_fmt(g["style_separation"]), _fmt(g.get("style_separation_posture"))]
        if targets:
            sep.append(_fmt(g.get("style_separation_targets")))
        return (f"| {name} | {method} | {len(g['prompts'])} | {spread(g, 'speed_ratio')} | {spread(g, 'spread_ratio')} | "
                f"{spread(g, 'travel_ratio')} | {spread(g, 'seed_distance')} | " + " | ".join(sep) + " |")

    lines = ["### Protocol samples (α = 1)", "", "Median over the prompts (range).", ""] + head
    for s_key, by_m in probe.get("methods", {}).items():
        for m, g in by_m.items():
            lines.append(row(s_key, m, g))
    if probe.get("study"):
        lines += ["", "### Probe study: committed bundles and default-preset species (text prompts, default α)", "",
                  "The last column is the frame-aligned separation of the training targets themselves, with the "
                  "samples' seeds and length and seed k at phase k/n of every target's cycle: what a perfect learner "
                  "of the targets would score (`probe.target_separation`).", "",
                  head[0].replace("| method |", "| model |") + " style separation of the targets (frames) |",
                  head[1] + "---|"]
        for name, g in probe["study"].items():
            lines.append(row(name, g["kind"], g, targets=True))
    return lines


def _header(cfg: EvalConfig, command: str, extras: dict, stem: str) -> list[str]:
    jobs = [j for j in extras.get("jobs", []) if j.get("trained_now", True)] or extras.get("jobs", [])
    return [f"# Evaluation: Table 1 on our data ({stem})", "",
            "Produced by:", "", "```", command, "```", "",
            f"Machine: {extras.get('machine', '')}. Wall time of this call {extras.get('seconds', 0) / 60:.1f} min; "
            f"training and sampling, summed over the {len(jobs)} model jobs (run {cfg.workers} at a time): "
            f"{sum(j['train_seconds'] for j in jobs) / 60:.1f} min training, "
            f"{sum(j['sample_seconds'] for j in jobs) / 60:.1f} min sampling.", "",
            "Protocol (`training/evaluation/__init__.py` docstring): sources "
            + ", ".join(f"`{s}`" for s in cfg.sources)
            + f"; styles {', '.join(cfg.styles)} × prompts {', '.join(cfg.prompt_kinds)}; N = {cfg.samples} samples "
            f"per (source, prompt) of {cfg.length_factor:g}× the source length, seed {cfg.seed}, DDIM "
            f"{cfg.sample_steps} steps, α = {cfg.alpha:g}; every model trained {cfg.steps} steps (batch {cfg.batch}, "
            f"preset `{cfg.model}`, cap {cfg.max_minutes} min); GenMM is training-free.", "",
            f"Classifiers (style library, {extras.get('classifier_windows', 0)} windows): style held-out accuracy "
            f"{extras.get('style_classifier_heldout_acc', float('nan')):.3f} over {extras.get('style_classes', 0)} "
            f"styles, action held-out accuracy {extras.get('action_classifier_heldout_acc', float('nan')):.3f} over "
            f"{extras.get('action_classes', 0)} actions.", ""]


def _ranking_lines(ranks: dict, by_metric: dict, extras: dict) -> list[str]:
    L = ["## Mean rank (lower = better)", "",
         "Per (source, prompt) group and metric the methods are ranked; ranks are averaged over groups and "
         "the ranked metrics (" + ", ".join(_LABELS[k] for k in RANKED) + ").", ""]
    L += rank_table(ranks, by_metric) + ["", f"Best balance: **{min(ranks, key=lambda m: ranks[m])}**.", ""]
    vs, vs_by = extras.get("mean_rank_vs_baselines") or {}, extras.get("mean_rank_vs_baselines_by_metric") or {}
    if vs:
        L += [f"Ours against the baselines only (ranks 1..{len(vs)}; the paper's Table 1 with GenMM added):", ""]
        L += rank_table(vs, vs_by)
        win = min(vs, key=lambda m: vs[m])
        boot = extras.get("vs_baselines_bootstrap_best") or {}
        L += ["", f"Best balance against the baselines: **{win}**"
              + (f" (best in {100 * boot[win]:.0f} % of 1000 resamplings of the (source, prompt) groups)"
                 if win in boot else "") + ".", ""]
    return L


def write_report(rows: list[dict], ranks: dict, by_metric: dict, cfg: EvalConfig, docs: Path, command: str,
                 extras: dict, pictures: dict[str, str], stem: str = "results") -> tuple[Path, Path]:
    """Write ``docs/<stem>.json`` and ``docs/<stem>.md`` (atomically); returns their paths."""
    docs.mkdir(parents=True, exist_ok=True)
    methods = list(cfg.methods)
    js = {"command": command, "config": cfg.to_dict(), "ranked_metrics": RANKED, "rows": rows,
          "mean_rank": ranks, "mean_rank_by_metric": by_metric, **extras}
    jpath, mpath = docs / f"{stem}.json", docs / f"{stem}.md"
    atomic_write_text(jpath, json.dumps(js, indent=1) + "\n")
    L = _header(cfg, command, extras, stem)
    for human, title in ((True, "Human (canonical) sources"), (False, "Non-human sources")):
        if any(r["human"] == human for r in rows):
            L += [f"## {title}", ""] + summary_table(rows, methods, human, extras.get("source_reference")) + [""]
    L += _ranking_lines(ranks, by_metric, extras)
    if extras.get("jobs"):
        L += ["## Wall time per method", "", "Jobs of this work folder (`jobs.jsonl`); GenMM trains nothing, its "
              "sampling time is the whole generation.", ""] + wall_time_table(extras["jobs"], methods + ["motions_default", "bundle"]) + [""]
    if extras.get("probe"):
        L += ["## The motion probe", "", "Ratios to the source clip and the seed distance (definitions: "
              "`docs/evaluation.md`, \"The motion probe\"; wanted: speed and spread 0.6–1.5×, seed distance ≥ 0.3, "
              "style separation ≥ 1.5; travel × is the root's, – for a source that stays in place).", ""] + probe_tables(extras["probe"]) + [""]
    if pictures:
        L += ["## Contact sheets", ""]
        for m, p in pictures.items():
            L += [f"{m}: ![{m}]({p})", ""]
    L += ["What the metrics mean, the choices behind them and what we tried: `docs/evaluation.md`.", ""]
    if extras.get("discussion"):
        L += ["## Discussion", "", extras["discussion"], ""]
    atomic_write_text(mpath, "\n".join(L) + "\n")
    return mpath, jpath


def contact_sheets(cfg: EvalConfig, out: Path, docs: Path, prompts: list[Prompt], stem: str) -> dict[str, str]:
    """One PNG per method: the source and two samples for the first source and prompt."""
    from motions_training.contact_sheet import contact_sheet

    s_key, p = cfg.sources[0], prompts[0]
    motion = load_source(SOURCES[s_key])
    pics = {}
    for meth in cfg.methods:
        ms = load_samples(sample_path(out, s_key, meth, p.key), motion.skeleton)
        png = docs / f"{stem}-{meth}.png"
        contact_sheet([("source", motion)] + [(f"{meth} #{i}", m) for i, m in enumerate(ms[:2])], png,
                      title=f"{meth}: {s_key}, prompt {p.key}" + (f" ({p.text!r})" if p.text else ""))
        pics[meth] = png.name
    return pics
