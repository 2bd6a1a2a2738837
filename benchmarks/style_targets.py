"""What the stylised branch's training targets measure before any model is involved
(docs/training.md, "What the style targets themselves measure"): for each character's walk
at its training rate (``train_character.model_fps``), the speed and spread ratios of every
style profile's target (``char_styles.stylize_character`` at intensity 1) against the source.

    python benchmarks/style_targets.py [--styles old zombie proud sad] [--chars wuson horse ...]

Prints one markdown row per character: speed × / spread × per style, and the lowest of both
over the styles (every profile promises ≥ 0.6 of the source, char_styles' docstring).
"""

from __future__ import annotations

import argparse
import logging

#: (name, file under data/characters, animation): the probe study's characters
CHARACTERS = {
    "wuson": ("wuson/Testwuson.glb", "Wuson_Walk"),
    "horse": ("zeroad/horse.glb", "walk"),
    "spearman": ("zeroad/human_male_spearman.glb", "walk"),
    "chicken": ("zeroad/chicken.glb", "walk"),
    "wolf": ("zeroad/wolf.glb", "walk"),
    "tiger": ("zeroad/tiger.glb", "walk"),
}


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.formats import load_motion
    from motions_runtime.paths import project_path
    from motions_training import char_styles as cs
    from motions_training import probe as pr
    from motions_training.train_character import model_fps

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--styles", nargs="+", default=sorted(cs.PROFILES))
    ap.add_argument("--chars", nargs="+", default=list(CHARACTERS), choices=list(CHARACTERS))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    styles = [s for s in args.styles if s != "neutral"]
    print("| character | fps | " + " | ".join(styles) + " | lowest |")
    print("|---|---|" + "---|" * len(styles) + "---|")
    for name in args.chars:
        rel, anim = CHARACTERS[name]
        m = load_motion(project_path(f"data/characters/{rel}"), animation=anim)
        m = m.resample(model_fps(m))
        frame = cs.character_frame(m.skeleton)
        s0, p0 = pr.angular_speed(m), pr.pose_spread(m)
        cells, low = [], 9.0
        for st in styles:
            t = cs.stylize_character(m, st, 1.0, frame)
            sp, sd = pr.angular_speed(t) / s0, pr.pose_spread(t) / p0
            low = min(low, sp, sd)
            cells.append(f"{sp:.2f} / {sd:.2f}")
        print(f"| {name} | {m.fps:g} | " + " | ".join(cells) + f" | {low:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
