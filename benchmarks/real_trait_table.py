"""Build the real styles' trait table and measure how motion prompts are recognised by it
(docs/evaluation.md, "Motion prompts by their traits"):

    python benchmarks/real_trait_table.py [--data DIR] [--out data/real_styles/bandai-namco-2-traits.json]
        [--json benchmarks/results/real_trait_table.json]

The table (``style_bank.TraitTable``) holds the mean traits of the training takes of every
(style, content) of Bandai-Namco-Research-Motiondataset-2, each take read as a motion prompt
is (``prompt_encoding.canonical_prompt_motion``). Then every held-out take, and every other
human clip in the bundled and shared data (other performers), is looked up: its distance to
the nearest style and whether that style is its own. The table derives from CC BY-NC 4.0
data: non-commercial; ``motions-export bundle``/``rebank`` put it only into the banks of
bundles that are non-commercial already.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    from motions_runtime.errors import MotionsError
    from motions_runtime.fileio import atomic_write_text
    from motions_runtime.formats import MOTION_SUFFIXES
    from motions_runtime.paths import data_dir, project_path, shared_data_dir
    from motions_training import real_styles as rs

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="folder of <set>_<content>_<style>_<take>.bvh (default: shared data)")
    ap.add_argument("--out", default=rs.TRAITS_FILE, help="the table (JSON)")
    ap.add_argument("--json", default="benchmarks/results/real_trait_table.json", help="the figures (JSON)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    records = rs.read_real_styles(args.data)
    train, held = rs.split(records)
    table = rs.build_trait_table(train)
    source = f"the {len(train)} training takes of {rs.default_folder().name if args.data is None else args.data}"
    atomic_write_text(project_path(args.out), json.dumps(rs.trait_table_to_dict(table, source), indent=1) + "\n")

    def nearest(path) -> tuple[str, float, str | None]:
        d = table.distances(rs.prompt_traits(path))
        i = int(np.argmin(d))
        found = table.report(rs.prompt_traits(path))
        return table.styles[i], float(d[i]), (found.styles[0][0] if found is not None else None)

    rows = []
    for r in held:
        style, dist, top = nearest(r.path)
        rows.append({"file": r.path.name, "style": r.style, "content": r.content, "nearest": style,
                     "distance": round(dist, 4), "recognised": top})
    others = []
    folders = [data_dir() / "human", shared_data_dir() / "human"]
    seen = set()
    for folder in folders:
        for p in sorted(folder.rglob("*")):
            if (p.suffix.lower() not in MOTION_SUFFIXES or rs.parse_name(p) is not None or p.name in seen
                    or p.name.upper().startswith(("README", "LICENSE")) or p.name == "content_label.txt"):
                continue
            seen.add(p.name)
            try:
                style, dist, top = nearest(p)
            except MotionsError as e:
                others.append({"file": p.name, "refused": str(e)[:120]})
                continue
            others.append({"file": p.name, "nearest": style, "distance": round(dist, 4), "recognised": top})
    hits = sum(r["recognised"] == r["style"] for r in rows)
    dh = [r["distance"] for r in rows]
    do = [o["distance"] for o in others if "distance" in o]
    res = {"table": args.out, "entries": len(table.styles), "training_takes": len(train),
           "held_out": {"takes": len(rows), "recognised_as_own": hits,
                        "distance_range": [min(dh), max(dh)], "rows": rows},
           "other_performers": {"clips": len(do), "recognised": sum(o.get("recognised") is not None for o in others),
                                "distance_range": [min(do), max(do)] if do else None, "rows": others}}
    atomic_write_text(project_path(args.json), json.dumps(res, indent=1) + "\n")
    print(f"| held-out takes recognised as their style | {hits}/{len(rows)} | distance {min(dh):.2f}-{max(dh):.2f} |")
    print(f"| other performers' clips recognised as a style | {res['other_performers']['recognised']}/{len(do)} | "
          f"distance {min(do):.2f}-{max(do):.2f} |" if do else "| other performers | none read |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
