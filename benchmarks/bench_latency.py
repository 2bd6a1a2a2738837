"""Latency of generation on one thread: the cold CLI, the warm library API, GenMM beside it.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_latency.py

- cold: ``motions-runtime stylize`` of the Wuson (one variation, text prompt, default
  length) as a subprocess, wall time from start to exit (imports, bundle check, sessions,
  sampling, planting, writing the glb);
- warm: ``stylizer.Stylizer`` on ``models/bundles/wuson-walk`` (denoiser with ORT intra-op 1),
  one clip per call after a first call, at 60 / 240 / 960 frames, with and without feet
  planted (p50, p95 over the repeats), the planting alone (``footplant.finish_clip``), and
  one denoiser step through ONNX Runtime alone (times the bundle's steps: the floor of the
  warm figure, since the sampler settings are the bundle's);
- GenMM (``matching.genmm_clips``) on the Wuson's training clip, the same length and fps,
  in the same run.

Writes benchmarks/results/latency.json; docs/performance.md ("Latency") has the table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
PROMPT = "an old man walking"


def _pct(ts) -> dict:
    """p50 / p95 of wall times; with (wall, cpu) pairs also the CPU time's p50 (the process's
    own seconds, which other jobs on a loaded machine inflate less)."""
    wall = np.asarray([t[0] if isinstance(t, tuple) else t for t in ts])
    out = {"p50_s": float(np.percentile(wall, 50)), "p95_s": float(np.percentile(wall, 95)), "n": len(ts)}
    if ts and isinstance(ts[0], tuple):
        out["cpu_p50_s"] = float(np.percentile([t[1] for t in ts], 50))
    return out


def _timed(fn, reps: int) -> list[tuple[float, float]]:
    out = []
    for _ in range(reps):
        t, c = time.perf_counter(), time.process_time()
        fn()
        out.append((time.perf_counter() - t, time.process_time() - c))
    return out


def cold_cli(reps: int) -> dict:
    exe = Path(sys.executable).with_name("motions-runtime")
    ts = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(reps):
            out = Path(d) / f"out{i}.glb"
            t = time.perf_counter()
            subprocess.run([os.fspath(exe), "stylize", os.fspath(WUSON), "--style", PROMPT, "-o", os.fspath(out)],
                           check=True, capture_output=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
            ts.append(time.perf_counter() - t)
    return _pct(ts)


def denoiser_step(st, frames: int, reps: int) -> dict:
    """One denoiser call of the Stylizer's session on a (1, frames, D) batch (random
    features, the bundle's first style code shape), ``_pct`` of (wall, CPU) times."""
    rng = np.random.default_rng(0)
    feeds = {}
    for spec in st.denoiser.inputs:
        shape = [1 if d == "batch" else frames if d == "frames" else int(d) for d in spec.shape]
        feeds[spec.name] = rng.standard_normal(shape).astype(spec.dtype)
    feeds["s"] = np.full(feeds["s"].shape, 500.0, np.float32)
    feeds["alpha"] = np.ones(feeds["alpha"].shape, np.float32)
    st.denoiser.run(**feeds)
    return _pct(_timed(lambda: st.denoiser.run(**feeds), reps))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[60, 240, 960])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--cold-reps", type=int, default=3)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "latency.json")
    args = ap.parse_args(argv)

    from motions_runtime.footplant import finish_clip
    from motions_runtime.formats.gltf import read_gltf
    from motions_runtime.matching import genmm_clips
    from motions_runtime.prompt_encoding import Prompt
    from motions_runtime.stylizer import Stylizer

    load0 = os.getloadavg()
    res: dict = {"date": time.strftime("%Y-%m-%d"), "machine": platform.processor() or platform.machine(),
                 "cpus": os.cpu_count(), "omp_threads": os.environ.get("OMP_NUM_THREADS"), "prompt": PROMPT,
                 "bundle": BUNDLE.name}
    res["cold_cli"] = cold_cli(args.cold_reps)
    print(f"cold CLI: p50 {res['cold_cli']['p50_s']:.2f} s", flush=True)

    character = read_gltf(WUSON)
    t = time.perf_counter()
    st = Stylizer(BUNDLE, skeleton=character.skeleton, threads=1)
    res["load_s"] = time.perf_counter() - t
    prompt = Prompt.text(PROMPT)
    st.generate(prompt, frames=60)  # encodes the prompt (cached from here on), warms the session
    example = character.animations[st.manifest.character["animation"]]
    steps = st.manifest.sampler_defaults.steps
    rows = []
    for f in args.frames:
        reps = max(2, args.reps if f <= 240 else args.reps // 2)
        raw = [None]

        def plain():
            raw[0] = st.generate(prompt, frames=f, plant_feet=False)[0]

        no_plant = _timed(plain, reps)
        planted = _timed(lambda: st.generate(prompt, frames=f), reps)
        plant_only = _timed(lambda: finish_clip(raw[0]), reps)
        genmm = _timed(lambda: genmm_clips(example, f, 1, 0, fps=st.fps), reps)
        g = genmm_clips(example, f, 1, 0, fps=st.fps)[0]
        genmm_planted = _timed(lambda: finish_clip(g), reps)
        step = denoiser_step(st, f, 3 * reps)
        row = {"frames": f, "warm_no_plant": _pct(no_plant), "warm_planted": _pct(planted),
               "plant_only": _pct(plant_only), "denoiser_step": step, "steps": steps,
               "denoiser_floor_cpu_s": steps * step["cpu_p50_s"],
               "genmm": _pct(genmm), "genmm_plant": _pct(genmm_planted)}
        row["genmm_over_warm_planted"] = row["genmm"]["p50_s"] / row["warm_planted"]["p50_s"]
        rows.append(row)
        row["genmm_over_warm_planted_cpu"] = row["genmm"]["cpu_p50_s"] / row["warm_planted"]["cpu_p50_s"]
        print(f"{f:4d} frames: warm {row['warm_no_plant']['p50_s'] * 1e3:.0f} ms, planted "
              f"{row['warm_planted']['p50_s'] * 1e3:.0f} ms (p95 {row['warm_planted']['p95_s'] * 1e3:.0f}, CPU "
              f"{row['warm_planted']['cpu_p50_s'] * 1e3:.0f}), planting {row['plant_only']['p50_s'] * 1e3:.0f} ms "
              f"(CPU {row['plant_only']['cpu_p50_s'] * 1e3:.0f}), {steps} denoiser steps alone "
              f"{row['denoiser_floor_cpu_s'] * 1e3:.0f} (CPU); GenMM {row['genmm']['p50_s'] * 1e3:.0f} ms "
              f"(CPU {row['genmm']['cpu_p50_s'] * 1e3:.0f}; {row['genmm_over_warm_planted']:.2f}x)", flush=True)
    res["warm"] = rows
    res["load_avg_start"] = list(load0)
    res["load_avg_end"] = list(os.getloadavg())
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=1) + "\n")
    print(f"load {load0[0]:.1f} -> {res['load_avg_end'][0]:.1f}; wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
