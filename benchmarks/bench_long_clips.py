#!/usr/bin/env python
"""Long clips in bounded memory (DESIGN §11): peak RSS and time per frame per step of the
torch-free sampling path at 240 / 960 / 3840 frames, with the denoiser session as
``motions_runtime.stylize`` opens it (``onnx_session.session_options``: CPU arena, no memory
pattern) and, for comparison, with ORT's memory pattern on (its default, which plans and
keeps one block per input shape) and with no CPU arena at all.

Each (frames, mode) runs in its own fresh process (``--worker``), which imports only the
runtime (no torch), opens the Wuson bundle's ``denoiser.onnx`` (2 intra-op threads, ORT
spinning off so the CPU time is work, not waiting), samples one clip with the default
sampler (``motions_runtime.diffusion.DEFAULT_SAMPLER`` / ``DEFAULT_SAMPLER_STEPS``) and a
style-bank code (no text encoder: it adds 60-80 MB, docs/performance.md), decodes it, and
reports its peak RSS (``VmHWM``), the median wall and CPU time of a step and their value
per frame. Machines here are shared: the CPU time per frame is the steadier figure.

Usage (from the repository root)::

    .venv/bin/python benchmarks/bench_long_clips.py     # ~3-10 min on 2 shared cores

Writes ``benchmarks/results/long_clips.json`` and prints the Markdown table.
"""

from __future__ import annotations

import os

THREADS = 2
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = str(THREADS)

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
RESULTS = REPO / "benchmarks" / "results" / "long_clips.json"
FRAMES = (240, 960, 3840)
TARGET_PEAK_MB = 500.0
#: session variants: mode -> table label
MODES = {"stylize": "as stylize (arena, no memory pattern)", "pattern": "memory pattern on (ORT default)",
         "no-arena": "no CPU arena"}


def _vm_hwm_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmHWM in /proc/self/status")


def worker(frames: int, mode: str, steps: int | None = None) -> dict:
    """One clip in this (fresh, torch-free) process; mode 'stylize' (the session as
    stylize opens it), 'pattern' (ORT's memory pattern on) or 'no-arena' (no CPU arena)."""
    from motions_runtime import diffusion as dif
    from motions_runtime import onnx_session as OS
    from motions_runtime.bundle import verify_bundle
    from motions_runtime.prompt_encoding import StyleCode
    from motions_runtime.stylize import SampleSettings, sample_motions

    assert "torch" not in sys.modules
    orig = OS.session_options

    def no_spin(*a, **k):
        so = orig(*a, **k)
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        if mode == "pattern":
            so.enable_mem_pattern = True
        elif mode == "no-arena":
            so.enable_cpu_mem_arena = False
        return so

    OS.session_options = no_spin
    man = verify_bundle(BUNDLE)
    den = OS.Graph.from_manifest_entry(man.path, man.graphs["denoiser"], threads=THREADS)
    with np.load(man.file(man.style_bank["file"]), allow_pickle=False) as d:
        code = StyleCode(d["f_p"][0], d["mu"][0], d["sigma"][0])
    wall, cpu = [], []
    state = {"w": time.perf_counter(), "c": time.process_time()}

    def progress(i: int, n: int) -> None:
        w, c = time.perf_counter(), time.process_time()
        wall.append(w - state["w"])
        cpu.append(c - state["c"])
        state["w"], state["c"] = w, c

    steps = dif.DEFAULT_SAMPLER_STEPS if steps is None else steps
    st = SampleSettings(frames, 1, 0, 1.0, steps, dif.Sampler(dif.DEFAULT_SAMPLER), 0.0, True)
    t0 = time.perf_counter()
    motions = sample_motions(man, den, code, man.build_skeleton(), st, progress=progress)
    total = time.perf_counter() - t0
    assert motions[0].local_rot.shape[0] == frames
    w, c = float(np.median(wall[1:])), float(np.median(cpu[1:]))  # first step: first-shape allocation
    return {"frames": frames, "mode": mode, "steps": steps, "sampler": dif.DEFAULT_SAMPLER,
            "total_s": total, "step_wall_s": w, "step_cpu_s": c, "wall_us_per_frame": 1e6 * w / frames,
            "cpu_us_per_frame": 1e6 * c / frames, "peak_rss_mb": _vm_hwm_mb()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs=3, metavar=("FRAMES", "MODE", "STEPS"), help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=None, help="sampler steps (default: the default sampler's)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--frames", type=int, nargs="+", default=list(FRAMES))
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(int(args.worker[0]), args.worker[1], int(args.worker[2]) or None)))
        return 0
    res = {"command": " ".join(["python", "benchmarks/bench_long_clips.py"] + (argv or sys.argv[1:])),
           "started": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
           "load_before": [round(x, 2) for x in os.getloadavg()], "rows": []}
    for f in args.frames:
        for mode in MODES:
            p = subprocess.run([sys.executable, os.fspath(Path(__file__).resolve()), "--worker", str(f), mode, str(args.steps or 0)],
                               cwd=REPO, capture_output=True, text=True)
            if p.returncode != 0:
                raise SystemExit(f"worker {f} {mode} failed:\n{p.stderr[-2000:]}")
            row = json.loads(p.stdout.strip().splitlines()[-1])
            res["rows"].append(row)
            print(f"  {f} {mode}: {row['peak_rss_mb']:.0f} MB, {1e3 * row['step_wall_s']:.0f} ms/step", file=sys.stderr,
                  flush=True)
    res["finished"] = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    res["load_after"] = [round(x, 2) for x in os.getloadavg()]
    base = {r["mode"]: r for r in reversed(res["rows"])}  # each mode against its own shortest clip
    for r in res["rows"]:
        r["cpu_per_frame_vs_first"] = r["cpu_us_per_frame"] / base[r["mode"]]["cpu_us_per_frame"]
        r["wall_per_frame_vs_first"] = r["wall_us_per_frame"] / base[r["mode"]]["wall_us_per_frame"]
    base = base["stylize"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1))
    L = [f"Run {res['started']} → {res['finished']}, load average {res['load_before']} → {res['load_after']}; "
         f"{base['sampler']} {base['steps']} steps, batch 1.", "",
         "| frames | session | peak RSS MB | step wall ms | step CPU ms | CPU µs/frame/step | CPU per frame vs "
         f"{base['frames']} | wall per frame vs {base['frames']} |",
         "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in res["rows"]:
        sess = MODES[r["mode"]]
        L.append(f"| {r['frames']} | {sess} | {r['peak_rss_mb']:.0f} | {1e3 * r['step_wall_s']:.0f} "
                 f"| {1e3 * r['step_cpu_s']:.0f} | {r['cpu_us_per_frame']:.0f} | ×{r['cpu_per_frame_vs_first']:.2f} "
                 f"| ×{r['wall_per_frame_vs_first']:.2f} |")
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
