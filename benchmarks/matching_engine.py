"""The matching engine on every bundled character: wall time per clip of the whole
``motions-runtime stylize --engine matching`` path (read the character, encode the prompt,
apply its profile, GenMM, plant the feet, write the .glb), one process, torch-free.

    .venv/bin/python benchmarks/matching_engine.py [--prompt TEXT] [--json PATH]

For each character (``catalog.list_data``, kind ``character``): its default clip
(``matching.pick_clip``), one variation of twice the clip's length, seed 0, default settings.
A reference beside it (the machine is shared and noisy, DESIGN §11): the seconds of ten
512² float64 matrix products in the same process before and after. Writes
benchmarks/results/matching_engine.json and prints a markdown table (docs/evaluation.md,
"Matching engine (no training)").
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIMIT_S = 10.0  # seconds per clip on 2 cores (the target)


def _reference() -> float:
    """Seconds of ten 512 x 512 float64 matrix products (the machine's speed right now)."""
    import numpy as np

    a = np.random.default_rng(0).standard_normal((512, 512))
    t = time.perf_counter()
    for _ in range(10):
        a = a @ a / 512.0
    return time.perf_counter() - t


def run(prompt: str) -> dict:
    from motions_runtime.catalog import bundled_data_dir, list_data
    from motions_runtime.stylize import Prompt, stylize, write_outputs

    root = bundled_data_dir()
    files = sorted({r.file for r in list_data(root) if r.kind == "character"})
    bundles = {r.file: r.bundle for r in list_data(root) if r.kind == "character"}
    ref_before = _reference()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rel in files:
            path = root / rel
            choice = []
            t = time.perf_counter()
            motions = stylize(path, None, Prompt.text(prompt), engine="matching", seed=0, on_engine=choice.append)
            out = write_outputs(path, motions, Path(tmp) / (path.stem + ".glb"), name="matching")[0]
            dt = time.perf_counter() - t
            m = motions[0]
            rows.append({"character": rel, "joints": m.skeleton.num_joints, "clip": choice[0].clip,
                         "style": choice[0].style, "frames": m.num_frames, "seconds_per_clip": round(dt, 3),
                         "output_bytes": out.stat().st_size, "trained_bundle": bundles[rel]})
            print(f"| {rel} | {rows[-1]['joints']} | {choice[0].clip} | {m.num_frames} | {choice[0].style} | "
                  f"{dt:.2f} | {bundles[rel] or '-'} |", flush=True)
    ref_after = _reference()
    worst = max(r["seconds_per_clip"] for r in rows)
    return {
        "command": "python benchmarks/matching_engine.py" + (f" --prompt {prompt!r}" if prompt != DEFAULT_PROMPT else ""),
        "date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} CPUs visible",
        "load_average": [round(x, 2) for x in os.getloadavg()], "prompt": prompt,
        "reference_s": {"before": round(ref_before, 3), "after": round(ref_after, 3),
                        "what": "ten 512x512 float64 matrix products"},
        "limit_s": LIMIT_S, "worst_s": worst, "all_within_limit": bool(worst <= LIMIT_S),
        "worst_over_reference": round(worst / max(ref_before, ref_after), 1), "characters": rows,
    }


DEFAULT_PROMPT = "an old man walking"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prompt", default=DEFAULT_PROMPT)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "matching_engine.json")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print("| character | joints | clip | frames | profile | s per clip | trained bundle |")
    print("|---|---|---|---|---|---|---|")
    res = run(args.prompt)
    from motions_runtime.fileio import atomic_write_text

    atomic_write_text(args.json, json.dumps(res, indent=2) + "\n")
    print(f"worst {res['worst_s']:.2f} s per clip (limit {LIMIT_S:g} s); reference {res['reference_s']['before']:.3f} / "
          f"{res['reference_s']['after']:.3f} s; load {res['load_average']}; wrote {args.json}")
    return 0 if res["all_within_limit"] else 1


if __name__ == "__main__":
    sys.exit(main())
