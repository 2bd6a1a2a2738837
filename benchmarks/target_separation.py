"""How far the frame-aligned style separation can go with our style targets, no model
involved (docs/training.md, "The frame-aligned separation of a perfect learner").

For each probe-study character (its walk at 30 fps, as the evaluation loads it) the two
probe prompts' training targets (``char_styles.stylize_character``, intensity 1) are cut
into N clips of 2× the source length, seed k starting at phase k/N of each target's cycle
(``probe.target_separation``): what a model that reproduced its targets exactly, and whose
seeds only chose the phase, would score. ``--scales`` multiplies every posture angle of the
profiles (torso and head pitch, head tilt, arm raise and spread, tail, ears, roll; tempo,
amplitude and stride unchanged) to show how strong a posture would have to be for 1.5.

    python benchmarks/target_separation.py [--styles old zombie] [--scales 1 2 3 4] [--seeds 10]

Prints one markdown row per character: its frames and joints, then the separation at each
scale.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging

from style_targets import CHARACTERS

#: the StyleProfile fields that are posture angles (degrees)
POSTURE_FIELDS = ("torso_pitch", "head_pitch", "head_tilt", "arm_raise", "arm_out", "tail_pitch", "ear_pitch",
                  "ear_droop", "roll")


def scaled_profile(profile, k: float):
    """``profile`` with every posture angle, its quadruped (``standing``) ones included, × k."""
    standing = {f: (v * k if f in POSTURE_FIELDS else v) for f, v in profile.standing.items()}
    return dataclasses.replace(profile, standing=standing, **{f: getattr(profile, f) * k for f in POSTURE_FIELDS})


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.formats import load_motion
    from motions_runtime.paths import project_path
    from motions_training import char_styles as cs
    from motions_training import probe as pr

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--styles", nargs="+", default=["old", "zombie"])
    ap.add_argument("--scales", nargs="+", type=float, default=[1.0, 2.0, 3.0, 4.0])
    ap.add_argument("--seeds", type=int, default=10, help="clips per prompt (the evaluation's N)")
    ap.add_argument("--chars", nargs="+", default=list(CHARACTERS), choices=list(CHARACTERS))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print("| character | frames | joints | " + " | ".join(f"posture × {k:g}" for k in args.scales) + " |")
    print("|---|---|---|" + "---|" * len(args.scales))
    for name in args.chars:
        rel, anim = CHARACTERS[name]
        m = load_motion(project_path(f"data/characters/{rel}"), animation=anim).resample(30.0)
        frame = cs.character_frame(m.skeleton)
        cells = []
        for k in args.scales:
            profiles = {s: scaled_profile(cs.PROFILES[s], k) for s in args.styles}
            targets = {s: cs.stylize_character(m, s, 1.0, frame, profile=profiles[s]) for s in args.styles}
            cells.append(f"{pr.target_separation(targets, 2 * m.num_frames, args.seeds):.2f}")
        print(f"| {name} | {m.num_frames} | {len(m.skeleton.names)} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
