#!/usr/bin/env python
"""Fewer sampling steps at the same motion (DESIGN §11): the motion probe's figures
(``motions_training.probe``: angular speed ratio, pose spread ratio, seed distance, style
separation) of the Wuson bundle's clips for DPM-Solver++(2M) at 10 / 15 / 20 / 50 steps
(and DDIM at 15 / 20) against 50-step DDIM, the current default.

Protocol: the committed bundle ``models/bundles/wuson-walk`` (torch-free runtime path:
``motions_runtime.stylize.sample_motions`` with the bundle's ``denoiser.onnx``); two
prompts given as style-bank entries (the mean (f_p, μ, σ) of the bank's entries of style
``old`` and of ``zombie``, so no text encoder is needed); α = 1; 2 × the source length
(218 frames); ``SETS`` seed sets of ``PER_SET`` clips per prompt (seed set k is one
batch sampled with seed k). Every sampler sees the same seeds, so a sampler's clip i
starts from the same x_T as DDIM-50's clip i.

Noise: the figures are means over a seed set; the spread of DDIM-50's figures across
its seed sets is the noise a step count is judged against. A count is "within noise" when
each figure's mean over the sets differs from DDIM-50's by at most 2 standard errors of
the difference (DDIM-50's between-set standard deviation × sqrt(2 / SETS)) or by 5 %
of the figure, whichever is larger. Also printed: the mean joint-rotation angle between a
clip and DDIM-50's clip from the same noise (``to_ddim50``, rad), beside the seed distance
scale (the source's half-clip self-distance).

Usage (from the repository root)::

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_sampler_steps.py    # ~5-10 min on 2 cores

Writes ``benchmarks/results/sampler_steps.json`` and prints the Markdown table of
docs/performance.md.
"""

from __future__ import annotations

import os

THREADS = 2
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = str(THREADS)

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
CHARACTER = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
ANIMATION = "Wuson_Walk"
RESULTS = REPO / "benchmarks" / "results" / "sampler_steps.json"
PROMPTS = ("old", "zombie")
SETS, PER_SET = 3, 4
CONFIGS = [("ddim", 50), ("dpmpp_2m", 10), ("dpmpp_2m", 15), ("dpmpp_2m", 20), ("dpmpp_2m", 50),
           ("ddim", 15), ("ddim", 20)]
FIGURES = ("speed_ratio", "spread_ratio", "seed_distance", "style_separation")


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--quick", action="store_true", help="2 configs, 1 seed set of 2, 32 frames: checks the script")
    ap.add_argument("--dpm-steps", type=int, nargs="+", default=[], metavar="K",
                    help="also DPM-Solver++(2M) at these step counts (e.g. 2 3 4 5 6 8)")
    args = ap.parse_args(argv)

    from motions_runtime import diffusion as dif
    from motions_runtime.bundle import verify_bundle
    from motions_runtime.formats.gltf import read_gltf
    from motions_runtime.onnx_session import Graph
    from motions_runtime.prompt_encoding import StyleCode
    from motions_runtime.stylize import SampleSettings, sample_motions
    from motions_training import probe as P

    configs = (CONFIGS[:2] if args.quick else CONFIGS) + [("dpmpp_2m", k) for k in args.dpm_steps]
    sets, per_set = (2, 2) if args.quick else (SETS, PER_SET)
    man = verify_bundle(BUNDLE)
    den = Graph.from_manifest_entry(man.path, man.graphs["denoiser"], threads=THREADS)
    char = read_gltf(CHARACTER, fps=float(man.fps))
    source = char.animations[ANIMATION].resample(float(man.fps))
    frames = 32 if args.quick else 2 * int(man.character["source_frames"])
    with np.load(man.file(man.style_bank["file"]), allow_pickle=False) as d:
        styles, fp, mu, sg = d["styles"].astype(str), d["f_p"], d["mu"], d["sigma"]
    codes = {p: StyleCode(fp[styles == p].mean(0), mu[styles == p].mean(0), sg[styles == p].mean(0)) for p in PROMPTS}
    bundle_sk = man.build_skeleton()
    sk = char.skeleton if char.skeleton.names == bundle_sk.names else bundle_sk
    scale = P.half_clip_self_distance(source)

    res = {"command": " ".join(["python", "benchmarks/bench_sampler_steps.py"] + (["--quick"] if args.quick else [])
                               + (["--dpm-steps", *map(str, args.dpm_steps)] if args.dpm_steps else [])),
           "started": _now(), "bundle": os.fspath(BUNDLE.relative_to(REPO)), "frames": frames, "prompts": PROMPTS,
           "sets": sets, "per_set": per_set, "half_clip_self_distance": scale, "rows": []}
    clips: dict = {}
    for sampler, steps in configs:
        t0 = time.perf_counter()
        for p in PROMPTS:
            for k in range(sets):
                st = SampleSettings(frames, per_set, k, 1.0, steps, dif.Sampler(sampler), 0.0, True)
                clips[(sampler, steps, p, k)] = sample_motions(man, den, codes[p], sk, st)
        sec = time.perf_counter() - t0
        per_set_figs = []
        for k in range(sets):
            f = {}
            probes = [P.probe(source, clips[(sampler, steps, p, k)]) for p in PROMPTS]
            f["speed_ratio"] = float(np.mean([q.speed_ratio for q in probes]))
            f["spread_ratio"] = float(np.mean([q.spread_ratio for q in probes]))
            f["seed_distance"] = float(np.mean([q.seed_distance for q in probes]))
            f["style_separation"] = P.style_separation({p: clips[(sampler, steps, p, k)] for p in PROMPTS})
            base = [(clips[("ddim", 50, p, k)], clips[(sampler, steps, p, k)]) for p in PROMPTS]
            f["to_ddim50"] = float(np.mean([P.clip_distance(a, b) for ca, cb in base for a, b in zip(ca, cb)]))
            per_set_figs.append(f)
        row = {"sampler": sampler, "steps": steps, "seconds": sec, "per_set": per_set_figs,
               "mean": {k: float(np.mean([f[k] for f in per_set_figs])) for k in per_set_figs[0]},
               "sd": {k: float(np.std([f[k] for f in per_set_figs], ddof=1)) for k in per_set_figs[0]}}
        res["rows"].append(row)
        print(f"[{_now()}] {sampler} {steps}: {sec:.0f} s, {row['mean']}", file=sys.stderr, flush=True)
    ref = res["rows"][0]
    for row in res["rows"]:
        ok = {}
        for k in FIGURES:
            tol = max(2.0 * ref["sd"][k] * np.sqrt(2.0 / sets), 0.05 * abs(ref["mean"][k]))
            ok[k] = bool(abs(row["mean"][k] - ref["mean"][k]) <= tol)
        row["within_noise"] = ok
        row["all_within_noise"] = all(ok.values())
    dpm_ok = [r["steps"] for r in res["rows"] if r["sampler"] == "dpmpp_2m" and r["all_within_noise"]]
    res["smallest_dpm_within_noise"] = min(dpm_ok) if dpm_ok else None
    res["finished"] = _now()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, args.out)
    print(markdown(res))
    return 0


def markdown(res: dict) -> str:
    L = [f"Run {res['started']} → {res['finished']}; {res['frames']} frames, prompts {', '.join(res['prompts'])}, "
         f"{res['sets']} seed sets × {res['per_set']} clips per prompt; half-clip self-distance "
         f"{res['half_clip_self_distance']:.3f} rad. Mean ± sd over the seed sets.", "",
         "| sampler | steps | speed ratio | spread ratio | seed distance | style separation | to DDIM-50 (rad) "
         "| within noise | sampling s |",
         "|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for r in res["rows"]:
        m, s = r["mean"], r["sd"]
        cells = [f"{m[k]:.3f} ± {s[k]:.3f}" for k in FIGURES + ("to_ddim50",)]
        bad = [k for k, v in r["within_noise"].items() if not v]
        L.append(f"| {r['sampler']} | {r['steps']} | " + " | ".join(cells)
                 + f" | {'yes' if not bad else 'no: ' + ', '.join(bad)} | {r['seconds']:.0f} |")
    L.append("")
    L.append(f"Smallest DPM-Solver++(2M) count within noise of DDIM-50: {res['smallest_dpm_within_noise']}.")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
