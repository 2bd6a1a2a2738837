"""Fit one ``char_styles.StyleProfile`` per real Bandai-Namco style and score it on held-out
takes (docs/evaluation.md, "Real-style traits"):

    python benchmarks/fit_real_profiles.py [--data DIR] [--content walk] [--rounds 4]
        [--out data/real_styles/bandai-namco-2-profiles.json]

For each style, ``real_styles.fit_profile`` fits the profile on the training takes (the
style's mean traits minus the normal mean, reproduced by stylising the normal training
takes); then ``evaluation.real_style.evaluate_real_styles`` stylises the held-out normal
takes and compares the change with the held-out real change. The same is measured for the
operator profile nearest to each style (``real_styles.NEAREST_PROFILE``) and for the best
of all operator profiles. Writes the fitted profiles and the figures to ``--out``
(atomically) and prints a markdown table. The profiles derive from CC BY-NC 4.0 data:
non-commercial.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.fileio import atomic_write_text
    from motions_runtime.paths import project_path
    import numpy as np

    from motions_runtime.style_traits import TRAIT_NAMES, TRAIT_UNITS
    from motions_training import real_styles as rs
    from motions_training.char_styles import PROFILES, stylize_character
    from motions_training.evaluation.real_style import evaluate_real_styles

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="folder of <set>_<content>_<style>_<take>.bvh (default: shared data)")
    ap.add_argument("--content", default="walk")
    ap.add_argument("--rounds", type=int, default=4, help="Gauss-Newton rounds per style")
    ap.add_argument("--sources", type=int, default=0, help="use only this many normal training takes (0: all)")
    ap.add_argument("--out", default=rs.PROFILES_FILE)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    t0 = time.time()
    records = rs.read_real_styles(args.data, contents=[args.content])
    train, held = rs.split(records)
    real_train = rs.real_change(records, args.content, "train")
    real_held = rs.real_change(records, args.content, "held_out")
    scale = real_held.scale
    src_train = [rs.fitting_form(r.motion) for r in train if r.style == rs.NEUTRAL_STYLE]
    if args.sources:
        src_train = src_train[:args.sources]
    src_held = [rs.fitting_form(r.motion) for r in held if r.style == rs.NEUTRAL_STYLE]
    fitted, residual = {}, {}
    for style, target in real_train.change.items():
        fitted[style], residual[style] = rs.fit_profile(src_train, target, scale, rounds=args.rounds)
        print(f"{style}: fitted {rs.profile_to_dict(fitted[style])}, training residual {residual[style]:.3f}",
              file=sys.stderr)

    def run(profiles: dict):
        return lambda src, prompt: stylize_character(src, prompt, profile=profiles[prompt])

    fit_rep = evaluate_real_styles(run(fitted), src_held, real_held)
    ops = {s: p for s, p in PROFILES.items() if s != "neutral"}
    op_reps = {op: evaluate_real_styles(run({s: ops[op] for s in real_held.change}), src_held, real_held)
               for op in ops}
    rows, measured = [], {}
    for style in sorted(real_held.change):
        near = rs.NEAREST_PROFILE.get(style)
        best = max(op_reps, key=lambda op: op_reps[op].scores[style].cosine)
        f = fit_rep.scores[style]
        measured[style] = {"fitted": {"cosine": round(f.cosine, 3), "rank": f.rank},
                           "nearest_operator": None if near is None else
                           {"profile": near, "cosine": round(op_reps[near].scores[style].cosine, 3),
                            "rank": op_reps[near].scores[style].rank},
                           "best_operator": {"profile": best, "cosine": round(op_reps[best].scores[style].cosine, 3)},
                           "training_residual": round(residual[style], 3)}
        nc = "—" if near is None else f"{near} {op_reps[near].scores[style].cosine:+.2f} (rank {op_reps[near].scores[style].rank})"
        rows.append(f"| {style} | {nc} | {best} {op_reps[best].scores[style].cosine:+.2f} | "
                    f"{f.cosine:+.2f} (rank {f.rank}) |")
    doc = {
        "format": rs.PROFILES_FORMAT,
        "license": "Derived from Bandai-Namco-Research-Motiondataset-2 (Bandai Namco Research Inc.), CC BY-NC 4.0: "
                   "non-commercial use only, with attribution.",
        "source": f"{args.content} takes of human/bandai-namco-2 (shared data); fitted on the training takes, "
                  f"scored on held-out takes {list(rs.HELD_OUT.get(args.content, ()))}",
        "command": "python benchmarks/fit_real_profiles.py" + (f" --content {args.content}" if args.content != "walk" else "")
                   + (f" --rounds {args.rounds}" if args.rounds != 4 else ""),
        "traits": list(TRAIT_NAMES),
        "scale": [round(float(x), 5) for x in scale],
        "profiles": {s: rs.profile_to_dict(p) for s, p in sorted(fitted.items())},
        "held_out": measured,
    }
    out = project_path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(doc, indent=1) + "\n")
    print(f"Mean traits of every {args.content} take per style:\n")
    print("| style | takes | " + " | ".join(f"{n} ({u})" for n, u in TRAIT_UNITS.items()) + " |")
    print("|---|---|" + "---|" * len(TRAIT_NAMES))
    for style in sorted({r.style for r in records}):
        v = np.mean([r.traits for r in records if r.style == style], axis=0)
        n = sum(r.style == style for r in records)
        print(f"| {style} | {n} | " + " | ".join(f"{x:.3f}" for x in v) + " |")
    print("\nHeld-out cosine of the change with the real change:\n")
    print("| style | nearest operator: cosine | best operator | fitted: cosine |")
    print("|---|---|---|---|")
    print("\n".join(rows))
    print(f"\nfitted mean cosine {fit_rep.mean_cosine:.3f}, top-1 {fit_rep.top1:.2f}; "
          f"{len(src_train)} training / {len(src_held)} held-out normal takes; {time.time() - t0:.0f} s; wrote {out}")
    print("\n" + fit_rep.table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
