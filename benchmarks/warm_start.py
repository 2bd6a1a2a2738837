#!/usr/bin/env python
"""Learning curves of warm-started against cold-started character training on skeletons
left out of the pool: quality (the motion probe) against the training loop's CPU minutes.

    OMP_NUM_THREADS=1 python benchmarks/warm_start.py [--out runs/warm] [--json benchmarks/results/warm_start.json]
        [--skeletons fox camel hawk elephant] [--arms cold warm-nearest warm-mean] [--jobs 2] [--minutes 1 2.5 5]
    python benchmarks/warm_start.py --table     # add the logged training loss to the JSON; its markdown table

The pool: the committed models of four characters (``POOL``: chicken, horse, spearman,
Wuson). Per held-out skeleton and arm, one ``motions-train character`` run of the default
preset on one thread (``--threads 1``, ``OMP_NUM_THREADS=1``), stopped at the last of
``--minutes`` CPU minutes (``--max-cpu-minutes``) with the EMA weights saved at each
(``--snapshot-cpu-minutes``). Arms:

- ``cold``: fresh initialisation (what ``motions-train character`` does without flags);
- ``warm-mean``: ``--init-from`` every pool model (their shared tensors' element-wise mean);
- ``warm-nearest``: ``--init-from`` the pool model of the nearest body plan
  (:func:`nearest_pool_model`: the same number of ground feet, then the nearest joint count).

Each snapshot is probed (``benchmarks/probe_runs.probe_run``: ``--seeds`` clips of twice the
source per prompt for three training phrases at the sampler defaults) for the speed and
spread ratios, the seed distance and the posture separation between the prompts; a
snapshot passes when speed and spread are 0.6-1.5x, the seed distance >= 0.3 and the
posture separation >= 1.5. At most ``--jobs`` runs at once. Resumable: a run whose last
snapshot is probed is kept; an unfinished one is started again. The JSON is rewritten after
every run. A script, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the pre-trained pool: committed models of four characters (default preset, 6000 steps)
POOL = {name: REPO / "models" / "characters" / f"{name}-walk" / "model.safetensors"
        for name in ("chicken", "horse", "spearman", "wuson")}
#: skeletons none of the pool's: three quadrupeds and a bird
HELD_OUT = {"fox": "data/characters/zeroad/fox.glb", "camel": "data/characters/zeroad/camel.glb",
            "hawk": "data/characters/zeroad/hawk.glb", "elephant": "data/characters/zeroad/elephant_asian.glb"}
ARMS = ("cold", "warm-nearest", "warm-mean")
PROMPTS = ("an old man walking", "walking like a zombie", "walking proudly with the chest out")
#: the probe's bar (docs/evaluation.md, "The motion probe")
BAR = {"ratio": (0.6, 1.5), "seed_distance": 0.3, "posture_separation": 1.5}


def body_plan(skeleton) -> tuple[int, int]:
    """(ground feet, joints) of a skeleton (``contacts.ground_joints``)."""
    from motions_runtime.contacts import ground_joints

    return len(ground_joints(skeleton)), skeleton.num_joints


def nearest_pool_model(skeleton) -> str:
    """The pool character whose body plan is nearest ``skeleton``'s: the same number of
    ground feet first, then the smallest |log(joints / joints')|."""
    import math

    from motions_training.train_character import CharacterCheckpoint, TSD_FORMAT, read_safetensors

    feet, joints = body_plan(skeleton)
    best = None
    for name, path in POOL.items():
        fmt, _, extra, _ = read_safetensors(path, (TSD_FORMAT,))
        f2, j2 = body_plan(CharacterCheckpoint.from_header(path, fmt, extra, "").spec.skeleton)
        key = (f2 != feet, abs(math.log(joints / j2)))
        if best is None or key < best[0]:
            best = (key, name)
    return best[1]


def passes(row: dict) -> bool:
    lo, hi = BAR["ratio"]
    return (lo <= row["speed_ratio"] <= hi and lo <= row["spread_ratio"] <= hi
            and row["seed_distance"] >= BAR["seed_distance"]
            and row["posture_separation"] >= BAR["posture_separation"])


def _row(s: dict, **head) -> dict:
    """One checkpoint's row: ``head`` (its CPU minutes, ...), the probe's figures of ``s``
    (``probe_run``'s summary) and whether they meet the bar."""
    row = {**head, "step": s["step"], "speed_ratio": round(s["speed_ratio"], 3),
           "spread_ratio": round(s["spread_ratio"], 3), "seed_distance": round(s["seed_distance"], 3),
           "posture_separation": round(s["style_separation_posture"], 3),
           "frame_separation": round(s["style_separation"], 3)}
    row["passes"] = passes(row)
    return row


def probe_snapshots(run: Path, minutes: list[float], seeds: int, style_model: Path) -> list[dict]:
    """The probe of each snapshot of ``run`` (one torch thread)."""
    import torch

    sys.path.insert(0, str(REPO / "benchmarks"))
    from probe_runs import probe_run

    from motions_runtime import diffusion as dif
    from motions_training.train_character import CharacterCheckpoint, TSD_FORMAT, read_safetensors, snapshot_name

    torch.set_num_threads(1)
    rows = []
    for m in minutes:
        w = snapshot_name(m)
        if not (run / w).exists():
            continue
        fmt, _, extra, _ = read_safetensors(run / w, (TSD_FORMAT,))
        s, _ = probe_run(run, style_model, dif.DEFAULT_GUIDANCE, seeds, dif.DEFAULT_DDIM_STEPS, prompts=PROMPTS,
                         weights=w)
        rows.append(_row(s, cpu_minutes=m, measured_cpu_minutes=extra.get("cpu_minutes")))
    if not (run / snapshot_name(max(minutes))).exists():
        # the run's steps ended before its last CPU mark: its final weights, at the CPU time spent
        logged = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines() if x.strip()]
        s, _ = probe_run(run, style_model, dif.DEFAULT_GUIDANCE, seeds, dif.DEFAULT_DDIM_STEPS, prompts=PROMPTS)
        rows.append(_row(s, cpu_minutes=round(logged[-1]["cpu"] / 60, 2), final=True))
    return rows


def run_one(skel: str, arm: str, args, lock: threading.Lock, results: dict) -> None:
    run = args.out / f"{skel}-{arm}"
    last = f"snap-cpu{max(args.minutes):g}.safetensors"
    key = f"{skel}/{arm}"
    if (run / "probe.json").exists() and (run / last).exists():
        row = json.loads((run / "probe.json").read_text())
    else:
        if run.exists():
            shutil.rmtree(run)                   # an unfinished run of this script: start it again
        run.mkdir(parents=True)
        shutil.copy(POOL["horse"].with_name("prompts.npz"), run / "prompts.npz")   # the same bank, not rebuilt
        init: list[str] = []
        if arm == "warm-mean":
            init = [str(p) for p in POOL.values()]
        elif arm == "warm-nearest":
            init = [str(POOL[args.nearest[skel]])]
        cmd = [sys.executable, "-m", "motions_training.cli", "--threads", "1", "character", HELD_OUT[skel], "--out",
               str(run), "--max-cpu-minutes", f"{max(args.minutes):g}", "--snapshot-cpu-minutes",
               *[f"{m:g}" for m in args.minutes], "--no-probe", "--style-model", str(args.style_model)]
        for p in init:
            cmd += ["--init-from", p]
        env = os.environ | {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        with open(run / "train.log", "w") as fh:
            rc = subprocess.call(cmd, cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT)
        if rc:
            print(f"{key}: training failed (rc {rc}), see {run / 'train.log'}", flush=True)
            return
        with open(run / "probe.log", "w") as fh:
            rc = subprocess.call([sys.executable, __file__, "--probe-one", str(run), "--minutes",
                                  *[f"{m:g}" for m in args.minutes], "--seeds", str(args.seeds),
                                  "--style-model", str(args.style_model)], cwd=REPO, env=env, stdout=fh,
                                 stderr=subprocess.STDOUT)
        if rc:
            print(f"{key}: probe failed (rc {rc}), see {run / 'probe.log'}", flush=True)
            return
        row = json.loads((run / "probe.json").read_text())
    row = {"skeleton": skel, "arm": arm, "source": HELD_OUT[skel],
           "init_from": json.loads((run / "config.json").read_text()).get("init_from", []), **row}
    with lock:
        results[key] = row
        write_json(args, results)
    for c in row["checkpoints"]:
        print(f"{key:22s} {c['cpu_minutes']:>4g} CPU min (step {c['step']}): speed x{c['speed_ratio']:.2f} spread "
              f"x{c['spread_ratio']:.2f} seeds {c['seed_distance']:.2f} posture sep {c['posture_separation']:.2f}"
              f"{'  PASS' if c['passes'] else ''}", flush=True)


def write_json(args, results: dict) -> None:
    from motions_runtime.fileio import atomic_write_text

    doc = {"command": "OMP_NUM_THREADS=1 python benchmarks/warm_start.py " + " ".join(args.argv),
           "pool": {k: str(v.relative_to(REPO)) for k, v in POOL.items()}, "nearest": args.nearest,
           "prompts": list(PROMPTS), "seeds": args.seeds, "bar": BAR,
           "runs": [results[k] for k in sorted(results)]}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(doc, indent=1) + "\n")


def add_train_loss(doc: dict, out: Path, window: int = 250) -> None:
    """Each checkpoint's ``train_loss``: the mean logged loss of the ``window`` steps before it
    (the run's ``log.jsonl`` in ``out``)."""
    for r in doc["runs"]:
        log = out / f"{r['skeleton']}-{r['arm']}" / "log.jsonl"
        if not log.exists():
            continue
        rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
        for c in r["checkpoints"]:
            vals = [x["loss"] for x in rows if c["step"] - window < x["step"] <= c["step"]]
            if vals:
                c["train_loss"] = round(sum(vals) / len(vals), 4)


def table(doc: dict) -> str:
    """The markdown table of a results file: one row per run and checkpoint."""
    out = ["| skeleton | start | CPU min | step | loss | speed | spread | seed dist. | posture sep. | bar |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(doc["runs"], key=lambda r: (list(HELD_OUT).index(r["skeleton"]), ARMS.index(r["arm"]))):
        start = r["arm"] if r["arm"] == "cold" else (f"warm: {doc['nearest'][r['skeleton']]}" if r["arm"] == "warm-nearest"
                                                     else "warm: mean of 4")
        for c in r["checkpoints"]:
            mins = f"{c['cpu_minutes']:g}" + (" (end)" if c.get("final") else "")
            loss = f"{c['train_loss']:.3f}" if "train_loss" in c else "-"
            out.append(f"| {r['skeleton']} | {start} | {mins} | {c['step']} | {loss} | {c['speed_ratio']:.2f} | "
                       f"{c['spread_ratio']:.2f} | {c['seed_distance']:.2f} | {c['posture_separation']:.2f} | "
                       f"{'pass' if c['passes'] else 'miss'} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "warm")
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "warm_start.json")
    ap.add_argument("--skeletons", nargs="+", default=list(HELD_OUT), choices=list(HELD_OUT))
    ap.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 2.5, 5.0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--style-model", type=Path, default=REPO / "models" / "style" / "model.safetensors")
    ap.add_argument("--table", action="store_true", help="print the markdown table of --json and stop")
    ap.add_argument("--probe-one", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.table:
        from motions_runtime.fileio import atomic_write_text

        doc = json.loads(args.json.read_text())
        add_train_loss(doc, args.out)
        atomic_write_text(args.json, json.dumps(doc, indent=1) + "\n")
        print(table(doc))
        return 0
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if args.probe_one is not None:
        rows = probe_snapshots(args.probe_one, sorted(args.minutes), args.seeds, args.style_model)
        (args.probe_one / "probe.json").write_text(json.dumps({"checkpoints": rows}, indent=1) + "\n")
        return 0
    from motions_training.ship import choose_clip

    args.nearest = {s: nearest_pool_model(choose_clip(REPO / HELD_OUT[s], None).motion.skeleton)
                    for s in args.skeletons}
    print("nearest pool model:", args.nearest, flush=True)
    results: dict = {}
    if args.json.exists():
        results = {f"{r['skeleton']}/{r['arm']}": r for r in json.loads(args.json.read_text())["runs"]}
    lock = threading.Lock()
    # the comparison that matters first: cold and nearest of every skeleton, then the mean
    jobs = ([(s, a) for s in args.skeletons for a in args.arms if a != "warm-mean"]
            + [(s, "warm-mean") for s in args.skeletons if "warm-mean" in args.arms])
    with ThreadPoolExecutor(max_workers=args.jobs) as ex:
        for f in [ex.submit(run_one, s, a, args, lock, results) for s, a in jobs]:
            f.result()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
