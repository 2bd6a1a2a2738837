#!/usr/bin/env python
"""Game-ready clips (docs/game-ready.md): foot skating before/after ``--plant-feet``, what planting
does to the style, and loop seams, on the Wuson, the horse and the spearman with their
committed bundles.

For each character, prompt (``--prompts``: the DeepMimic walk as a motion prompt, the text
"an old man walking") and seed (one batch of ``--variations`` clips each), plain and with
``--loop``, the clips sampled with ``plant_feet=False`` are measured by ``measure``: as
sampled and after ``footplant.finish_clip``, next to the source clip itself:

- foot skating: ``motions_training.metrics.foot_skating`` (the evaluation's figure: the
  body parts' feet, the one contact rule of ``contacts.foot_contacts``, character lengths
  per second), and the figure of the old rule (the 5 % height bound alone, which counted
  low swinging feet), all with the travel baked (the clips are animated in place);
- the style: the probe's speed and spread ratios (``training/probe.py``) of the planted
  clips over the unplanted ones, and their mean joint-rotation change;
- with ``--loop``: the worst loop-seam pose and velocity ratios (``metrics.loop_seam``)
  after planting, at the cut ``finish_clip`` chose; and how even the loop is wherever it
  were cut (``cut_costs``: median and 90th percentile of max(pose, velocity ratio) over
  every cut of the clips), next to the source clip's own seam and the same figures.

Usage (repository root; about 1.5 min a batch on 2 loaded cores)::

    .venv/bin/python benchmarks/game_ready.py [--prompts motion,old] [--seeds 0,1] [--loop]

Prints the Markdown table of ``docs/game-ready.md``. A script, not a test.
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


def _skate(m) -> float:
    from motions_training.metrics import foot_skating

    return float(foot_skating(m))


PROMPTS = {"motion": STYLE, "old": "an old man walking"}  # --prompts keys: a motion file or a text


def _character(text: str) -> tuple[str, str, str]:
    """``NAME=FILE.glb:BUNDLE`` (paths relative to the repository or absolute)."""
    name, _, rest = text.partition("=")
    char, _, bundle = rest.rpartition(":")
    if not (name and char and bundle):
        raise SystemExit(f"--character {text!r}: expected NAME=FILE.glb:BUNDLE")
    return name, char, bundle


def _prompt(key: str):
    from motions_runtime.prompt_encoding import Prompt

    return Prompt.motion(REPO / PROMPTS[key]) if key == "motion" else Prompt.text(PROMPTS[key])


def measure(src, clips, *, loop: bool = False) -> dict:
    """The figures of one batch of sampled (unplanted) ``clips`` of the source clip ``src``.

    Foot skating (``metrics.foot_skating``, the one contact rule, and ``old``: the 5 %
    height bound alone, ``lift_frac=None``) of the source and the clips with the travel
    baked and after ``finish_clip`` (bake and keep); what planting does to the style: the
    probe's speed and spread ratios (``training/probe.py``) of the planted clips over the
    unplanted ones, and the mean joint-rotation change (``_change``, degrees);
    jitter before and after."""
    from motions_runtime.footplant import finish_clip, with_root_motion
    from motions_training.metrics import jitter
    from motions_training.probe import angular_speed, pose_spread

    baked = [with_root_motion(m, "bake") for m in clips]
    planted = [finish_clip(m, plant=True, root_motion="bake", loop=loop) for m in clips]
    kept = [finish_clip(m, plant=True, root_motion="keep", loop=loop) for m in clips]
    sb = with_root_motion(src, "bake")
    mean = lambda xs: float(np.mean(xs))  # noqa: E731
    return {
        "source_baked": _skate(sb), "source_baked_old": float(foot_skating_old(sb)),
        "sampled_baked": mean([_skate(m) for m in baked]), "sampled_baked_old": mean([foot_skating_old(m) for m in baked]),
        "planted_bake": mean([_skate(m) for m in planted]), "planted_bake_old": mean([foot_skating_old(m) for m in planted]),
        "planted_keep": mean([_skate(m) for m in kept]),
        "speed_ratio": mean([angular_speed(p) / angular_speed(m) for p, m in zip(planted, clips)]),
        "spread_ratio": mean([pose_spread(p) / pose_spread(m) for p, m in zip(planted, clips)]),
        "rotation_change_deg": mean([np.degrees(_change(p, m, loop)) for p, m in zip(planted, clips)]),
        "jitter_sampled": mean([jitter(m) for m in baked]), "jitter_planted": mean([jitter(m) for m in planted]),
    }


def cut_costs(m, *, closed: bool = True, every: bool = True) -> np.ndarray:
    """The seam figure max(pose ratio, velocity ratio) (``looping.seam_costs``) of the loop
    ``m`` (closed: its last frame repeats the first) cut at each of its frames (``every``),
    or at its own cut only: how even the loop is, wherever it were cut."""
    from motions_runtime.looping import loop_poses, seam_costs

    n = m.num_frames - 1 if closed else m.num_frames
    pos = loop_poses(m.slice(0, n))
    costs = seam_costs(np.concatenate([pos, pos]), n)  # the loop played twice
    return costs if every else costs[:1]


def _change(planted, sampled, loop: bool) -> float:
    """Mean joint-rotation angle (rad, ``probe.clip_distance``) between a planted clip and
    the clip it was made from; for loops, which ``finish_clip`` may cut at another phase,
    the smallest over the sampled loop's n cyclic shifts."""
    from motions_training.probe import clip_distance

    if not loop:
        return clip_distance(planted, sampled)
    q = np.asarray(sampled.local_rot)[:-1]  # (n, J, 4): the closing frame dropped
    p = np.asarray(planted.local_rot)[:-1]
    return min(clip_distance(p, np.roll(q, -k, axis=0)) for k in range(len(q)))


def foot_skating_old(m) -> float:
    """The figure before the contact rule's fix: the 5 % height bound alone."""
    from motions_training.metrics import foot_skating

    return float(foot_skating(m, lift_frac=None))


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.formats.gltf import read_gltf
    from motions_runtime.stylize import stylize

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variations", type=int, default=2)
    ap.add_argument("--seeds", default="0", help="comma-separated seeds, one batch each")
    ap.add_argument("--prompts", default="motion,old", help=f"comma-separated keys of {sorted(PROMPTS)}")
    ap.add_argument("--loop", action="store_true", help="also sample --loop clips and measure loop seams")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "game_ready.json")
    ap.add_argument("--character", action="append", default=[], metavar="NAME=FILE.glb:BUNDLE",
                    help="measure these characters instead of the default three (repeatable), e.g. "
                         "tiger=data/characters/zeroad/tiger.glb:/tmp/bundles/tiger-walk")
    args = ap.parse_args(argv)
    seeds = [int(x) for x in args.seeds.split(",")]
    prompts = args.prompts.split(",")
    results = {"variations": args.variations, "seeds": seeds, "prompts": {k: PROMPTS[k] for k in prompts},
               "characters": {}}
    characters = [_character(c) for c in args.character] or CHARACTERS
    for name, char, bundle in characters:
        t0 = time.perf_counter()
        src = read_gltf(REPO / char).animations[load_bundle_manifest(REPO / bundle).character["animation"]]
        rows = {}
        for key in prompts:
            for seed in seeds:
                for loop in ((False, True) if args.loop else (False,)):
                    clips = stylize(REPO / char, REPO / bundle, _prompt(key), variations=args.variations, seed=seed,
                                    plant_feet=False, loop=loop)
                    row = measure(src, clips, loop=loop)
                    if loop:
                        from motions_runtime.footplant import finish_clip
                        from motions_training.metrics import loop_seam

                        done = [finish_clip(m, root_motion="bake", loop=True) for m in clips]
                        row["seam_pose_ratio_planted"] = max(loop_seam(m, closed=True)["pose_ratio"] for m in done)
                        row["seam_velocity_ratio_planted"] = max(loop_seam(m, closed=True)["velocity_ratio"] for m in done)
                        every = np.concatenate([cut_costs(m) for m in done])
                        row["seam_every_cut_median"], row["seam_every_cut_p90"] = np.percentile(every, [50, 90])

                    rows[f"{key} seed {seed}{' --loop' if loop else ''}"] = row
        src_cuts = cut_costs(src, closed=False)
        results["characters"][name] = {"rows": rows, "seconds": time.perf_counter() - t0,
                                       "source_seam": float(cut_costs(src, closed=False, every=False)[0]),
                                       "source_every_cut_median": float(np.median(src_cuts)),
                                       "source_every_cut_p90": float(np.percentile(src_cuts, 90))}
        print(f"{name}: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, default=float) + "\n")
    print(table(results))
    if args.loop:
        print()
        print(seam_table(results))
    return 0


def table(results: dict) -> str:
    """The Markdown table of ``docs/game-ready.md`` from ``main``'s results."""
    out = ["| character | clips | source | sampled | planted (bake) | planted (keep) | old rule: source / sampled / planted "
           "| speed ratio | spread ratio | rotation change (deg) | jitter sampled -> planted |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, ch in results["characters"].items():
        for label, r in ch["rows"].items():
            out.append(f"| {name} | {label} | {r['source_baked']:.3f} | {r['sampled_baked']:.3f} | **{r['planted_bake']:.3f}** "
                       f"| {r['planted_keep']:.3f} | {r['source_baked_old']:.3f} / {r['sampled_baked_old']:.3f} / "
                       f"{r['planted_bake_old']:.3f} | {r['speed_ratio']:.3f} | {r['spread_ratio']:.3f} "
                       f"| {r['rotation_change_deg']:.2f} | {r['jitter_sampled']:.2f} -> {r['jitter_planted']:.2f} |")
    return "\n".join(out)


def seam_table(results: dict) -> str:
    """The loop-seam table of ``docs/game-ready.md``: the ``--loop`` rows of ``main``'s results."""
    out = ["| character | clips | seam pose / velocity ratio (cut chosen) | any cut: median / p90 "
           "| source: own seam / any cut median / p90 |", "|---|---|---|---|---|"]
    for name, ch in results["characters"].items():
        for label, r in ch["rows"].items():
            if "seam_pose_ratio_planted" in r:
                out.append(f"| {name} | {label} | {r['seam_pose_ratio_planted']:.2f} / {r['seam_velocity_ratio_planted']:.2f} "
                           f"| {r['seam_every_cut_median']:.2f} / {r['seam_every_cut_p90']:.2f} "
                           f"| {ch['source_seam']:.2f} / {ch['source_every_cut_median']:.2f} / {ch['source_every_cut_p90']:.2f} |")
    return "\n".join(out)


if __name__ == "__main__":
    raise SystemExit(main())
