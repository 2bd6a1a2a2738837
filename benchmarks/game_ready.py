#!/usr/bin/env python
"""Game-ready clips (issue 15): foot skating before/after ``--plant-feet`` and loop seams,
on the Wuson, the horse and the spearman with their committed bundles.

For each character the same sampled clips (``stylize.stylize`` with ``plant_feet=False``,
one motion prompt, ``--variations`` seeds of one batch) are measured as sampled and after
``footplant.finish_clip`` in each root-motion mode, next to the source clip itself:

- foot skating: ``motions_training.metrics.foot_skating`` (the evaluation's figure: the
  body parts' feet, height rule, character lengths per second), and the same on every
  ground joint (a quadruped's forefeet too, ``contacts.ground_joints``);
- with ``--loop``: the loop-seam figures of ``metrics.loop_seam`` on clips sampled with
  ``loop=True`` and on clips sampled without.

Usage (repository root; a few minutes on 2 cores)::

    .venv/bin/python benchmarks/game_ready.py [--variations 3] [--loop] [--out benchmarks/results/game_ready.json]

Prints the Markdown tables of ``docs/game-ready.md``. A script, not a test.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CHARACTERS = [
    ("Wuson", "data/characters/wuson/Testwuson.glb", "models/bundles/wuson-walk"),
    ("horse", "data/characters/zeroad/horse.glb", "models/bundles/horse-walk"),
    ("spearman", "data/characters/zeroad/human_male_spearman.glb", "models/bundles/spearman-walk"),
]
STYLE = "data/human/deepmimic/humanoid3d_walk.txt"


GATE = 0.25  # stance figure: contacts also need a speed <= this (character lengths / s)


def _skate(m, feet=None, speed_tol=None) -> float:
    from motions_training.metrics import foot_skating

    return float(foot_skating(m, feet, speed_tol=speed_tol))


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.contacts import ground_joints
    from motions_runtime.footplant import finish_clip, source_ground, with_root_motion
    from motions_runtime.formats.gltf import read_gltf
    from motions_runtime.prompt_encoding import Prompt
    from motions_runtime.stylize import stylize

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variations", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--loop", action="store_true", help="also measure loop seams")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "game_ready.json")
    args = ap.parse_args(argv)
    results = {"style_motion": STYLE, "variations": args.variations, "seed": args.seed, "characters": {}}
    for name, char, bundle in CHARACTERS:
        t0 = time.perf_counter()
        ch = read_gltf(REPO / char)
        man = load_bundle_manifest(REPO / bundle)
        src = ch.animations[man.character["animation"]]
        feet = ground_joints(src.skeleton)
        clips = stylize(REPO / char, REPO / bundle, Prompt.motion(REPO / STYLE), variations=args.variations,
                        seed=args.seed, plant_feet=False)
        ground = source_ground(src)
        row = {
            "source": {"as_file": _skate(src), "baked": _skate(with_root_motion(src, "bake")),
                       "as_file_all_feet": _skate(src, feet), "baked_all_feet": _skate(with_root_motion(src, "bake"), feet),
                       "baked_stance": _skate(with_root_motion(src, "bake"), speed_tol=GATE)},
            "frames": clips[0].num_frames,
            "sampled": {}, "planted": {},
        }
        row["sampled"] = {"as_sampled": np.mean([_skate(m) for m in clips]),
                          "baked": np.mean([_skate(with_root_motion(m, "bake")) for m in clips]),
                          "baked_all_feet": np.mean([_skate(with_root_motion(m, "bake"), feet) for m in clips]),
                          "baked_stance": np.mean([_skate(with_root_motion(m, "bake"), speed_tol=GATE) for m in clips])}
        for mode in ("keep", "bake", "in-place"):
            out = [finish_clip(m, plant=True, root_motion=mode, ground=ground) for m in clips]
            row["planted"][mode] = float(np.mean([_skate(m) for m in out]))
            row["planted"][mode + "_all_feet"] = float(np.mean([_skate(m, feet) for m in out]))
            row["planted"][mode + "_stance"] = float(np.mean([_skate(m, speed_tol=GATE) for m in out]))
        if args.loop:
            from motions_training.metrics import loop_seam

            looped = stylize(REPO / char, REPO / bundle, Prompt.motion(REPO / STYLE), variations=args.variations,
                             seed=args.seed, plant_feet=False, loop=True)
            planted = stylize(REPO / char, REPO / bundle, Prompt.motion(REPO / STYLE), variations=args.variations,
                              seed=args.seed, loop=True)
            row["loop"] = {"plain": [loop_seam(m) for m in clips], "loop": [loop_seam(m, closed=True) for m in looped],
                           "loop_planted": [loop_seam(m, closed=True) for m in planted],
                           "loop_skating_planted": float(np.mean([_skate(with_root_motion(m, "bake")) for m in planted]))}
        row["seconds"] = time.perf_counter() - t0
        results["characters"][name] = row
        print(f"{name}: done in {row['seconds']:.0f} s", file=sys.stderr)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, default=float) + "\n")
    print("| character | source as in file | source, travel baked | sampled | sampled, travel baked | "
          "planted keep | planted bake | planted in-place |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in results["characters"].items():
        s, g, p = r["source"], r["sampled"], r["planted"]
        print(f"| {name} | {s['as_file']:.3f} | {s['baked']:.3f} | {g['as_sampled']:.3f} | {g['baked']:.3f} | "
              f"{p['keep']:.3f} | {p['bake']:.3f} | {p['in-place']:.3f} |")
    print()
    print("every ground joint (forefeet too):")
    for name, r in results["characters"].items():
        s, g, p = r["source"], r["sampled"], r["planted"]
        print(f"| {name} | {s['as_file_all_feet']:.3f} | {s['baked_all_feet']:.3f} | | {g['baked_all_feet']:.3f} | "
              f"{p['keep_all_feet']:.3f} | {p['bake_all_feet']:.3f} | {p['in-place_all_feet']:.3f} |")
    print()
    print(f"stance figure (contacts also slower than {GATE} lengths/s), travel baked:")
    for name, r in results["characters"].items():
        print(f"| {name} | {r['source']['baked_stance']:.3f} | {r['sampled']['baked_stance']:.3f} | "
              f"{r['planted']['bake_stance']:.3f} |")
    if args.loop:
        print()
        print("| character | pose ratio plain | --loop | --loop planted | velocity ratio plain | --loop | --loop planted "
              "| root velocity ratio plain | --loop | --loop planted |")
        for name, r in results["characters"].items():
            cells = []
            for key in ("pose_ratio", "velocity_ratio", "root_velocity_ratio"):
                for part in ("plain", "loop", "loop_planted"):
                    v = [x[key] for x in r["loop"][part]]
                    cells.append(f"{np.mean(v):.2f} (max {np.max(v):.2f})")
            print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
