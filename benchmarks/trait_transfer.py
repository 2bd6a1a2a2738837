"""A style nobody labelled, as a motion prompt: does the matching engine carry what it does?

    .venv/bin/python benchmarks/trait_transfer.py [--seeds 8]
        [--character FILE[:CLIP] ...] [--json benchmarks/results/trait_transfer.json]

Leave one style out: for each of the six non-normal real styles S of
Bandai-Namco-Research-Motiondataset-2 (CC BY-NC 4.0, ``../shared/data/human/bandai-namco-2``),
the committed trait table (``data/real_styles/bandai-namco-2-traits.json``) without S's rows
stands for a library in which nobody labelled S. Each held-out walk take of S is a motion prompt
(read as ``--style-motion`` reads it, ``prompt_encoding.canonical_prompt_motion``), made into a
profile two ways:

- ``nearest`` (``stylize --motion-traits nearest``, the library's answer): the fitted profile of
  the labelled style whose takes' traits are nearest the prompt's (``TraitTable.distances``;
  normal: the clip as it is);
- ``transfer`` (``--motion-traits transfer``, the default): ``style_profiles.transfer_profile``,
  the prompt's traits minus the nearest normal takes', fitted on the character's clip.

Each profile goes through the matching engine (``matching.matching_motions``, ``--seeds``
variations of twice the clip, feet planted); ours = mean traits(output) − traits(clip), scored
as the real-style section scores (cosine with S's real held-out change, and its rank among the
six styles). Writes ``--json`` and prints a markdown table (docs/evaluation.md, "Motion prompts
by their traits"). numpy and the runtime only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CHARACTERS = ("models/bundles-nc/characters/canonical_human_walk.glb:dataset-2_walk_normal_001[30:270]",
                      "data/characters/zeroad/human_male_spearman.glb:walk")


def _character(arg: str):
    from motions_runtime.formats import load_motion

    path, _, clip = arg.partition(":")
    return Path(path).stem, load_motion(REPO / path if not os.path.isabs(path) else path, clip or None)


def run(characters: list[str], seeds: int) -> dict:
    import numpy as np

    from motions_runtime.footplant import RootMotion, finish_clip
    from motions_runtime.matching import matching_motions
    from motions_runtime.prompt_encoding import canonical_prompt_motion
    from motions_runtime.spec import CANONICAL_FPS
    from motions_runtime.style_bank import TraitTable
    from motions_runtime.style_profiles import transfer_profile
    from motions_runtime.style_traits import traits
    from motions_training import real_styles as rs

    table = rs.real_trait_table()
    records = rs.read_real_styles(contents=["walk"])
    held = rs.split(records)[1]
    real = rs.real_change(records, "walk", "held_out")
    fitted = rs.real_profiles()
    out = {"command": "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]),
           "date": time.strftime("%Y-%m-%d"), "seeds": seeds, "load_average": list(os.getloadavg()[:1]),
           "characters": []}
    for arg in characters:
        name, clip = _character(arg)
        src = clip.resample(CANONICAL_FPS)
        base = traits(src).vector()

        def change(profile, label: str) -> np.ndarray:
            if profile is None:
                return np.zeros_like(base)
            clips = matching_motions(src, label, frames=2 * src.num_frames, variations=seeds, seed=0, profile=profile)
            return np.mean([traits(finish_clip(c, plant=True, root_motion=RootMotion.KEEP)).vector() for c in clips],
                           axis=0) - base

        rows = []
        for style in real.change:
            keep = [i for i, s in enumerate(table.styles) if s != style]
            loo = TraitTable(tuple(table.styles[i] for i in keep), tuple(table.contents[i] for i in keep),
                             table.mean[keep], table.scale)
            takes = [r for r in held if r.style == style]
            got = {"nearest": [], "transfer": []}
            reached, seconds = [], []
            for r in takes:
                t = traits(canonical_prompt_motion(r.path, rs.TRAIT_FPS, rs.TRAIT_MAX_LEN)).vector()
                near = loo.styles[int(np.argmin(loo.distances(t)))]
                reached.append(near)
                got["nearest"].append(change(None if near == rs.NEUTRAL_STYLE else fitted[near], near))
                t0 = time.perf_counter()
                carried = transfer_profile(t, loo, src)
                seconds.append(time.perf_counter() - t0)
                got["transfer"].append(change(carried.profile, "measured"))
            row = {"style": style, "takes": [r.path.name for r in takes], "nearest_labelled": reached,
                   "fit_seconds": round(float(np.mean(seconds)), 2)}
            for how, deltas in got.items():
                ours = np.mean(deltas, axis=0)
                row[how] = {"cosine": round(rs.style_change_cosine(ours, real.change[style], real.scale), 3),
                            "rank": rs.rank_of_style(ours, real.change, real.scale, style) if np.any(ours) else None}
            rows.append(row)
            print(f"{name} {style}: {row}", file=sys.stderr, flush=True)
        out["characters"].append({"character": arg, "rows": rows})
    return out


def markdown(res: dict) -> str:
    lines = ["| character | style left out | nearest labelled style | nearest: cosine / rank | "
             "transfer: cosine / rank | fit s |", "|---|---|---|---|---|---|"]
    for ch in res["characters"]:
        for r in ch["rows"]:
            n, t = r["nearest"], r["transfer"]
            nr = "–" if n["rank"] is None else n["rank"]
            lines.append(f"| {Path(ch['character'].split(':')[0]).stem} | {r['style']} | "
                         f"{', '.join(r['nearest_labelled'])} | {n['cosine']:+.2f} / {nr} | "
                         f"{t['cosine']:+.2f} / {t['rank']} | {r['fit_seconds']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.fileio import atomic_write_text

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--character", action="append", default=None, metavar="FILE[:CLIP]",
                    help=f"a biped character and its clip (default: {', '.join(DEFAULT_CHARACTERS)})")
    ap.add_argument("--seeds", type=int, default=8, help="variations per prompt (default 8)")
    ap.add_argument("--json", default="benchmarks/results/trait_transfer.json")
    args = ap.parse_args(argv)
    res = run(args.character or list(DEFAULT_CHARACTERS), args.seeds)
    atomic_write_text(REPO / args.json, json.dumps(res, indent=1) + "\n")
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
