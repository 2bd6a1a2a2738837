"""Style separation against the length of the sampled clips (docs/training.md,
"Quadruped postures, stronger"): does the posture reading need longer clips, and which
joints make two seeds of one prompt differ?

    python benchmarks/posture_length.py models/characters/horse-walk ... [--lengths 2 4 6]
        [--seeds 6] [--joints 8]

Per run and length (× the source's frames): ``--seeds`` clips per prompt ("an old man
walking", "walking like a zombie": the probe study's pair), DPM-Solver++(2M) 10 steps,
α = 1, seed 0 (the same noise for both prompts: seed i of one against seed i of the other,
as ``probe.style_separation`` pairs them); printed, one markdown row each: the style
separation by posture and frame by frame, the mean within-prompt (between seeds) and
between-prompt posture distances, and the targets' own posture distance
(``char_styles.stylize_character`` of the source, old against zombie), and the posture
separation once more with the ears (``CharacterFrame.ears``) left out. ``--joints N`` adds,
for the first length, the N joints that carry most of the within-prompt posture distance
(with their between-prompt and target distances). CPU seconds per run are printed.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from motions_runtime import diffusion as dif

PROMPTS = ("an old man walking", "walking like a zombie")
BUNDLE = dif.SamplerDefaults()  # the sampler a newly exported bundle names
STYLES = ("old", "zombie")


def _pairs_within(clips: dict[str, list]) -> list[tuple]:
    return [(a, b) for ms in clips.values() for i, a in enumerate(ms) for b in ms[i + 1:]]


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.formats import load_motion
    from motions_training import char_styles as cs
    from motions_training import probe as pr
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import PromptSet, load_character_model, sample_character

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    ap.add_argument("--lengths", type=float, nargs="+", default=[2.0, 4.0, 6.0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--joints", type=int, default=0)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    sm, _ = load_checkpoint(args.style_model)
    print("| run | length × source | style sep. (posture) | style sep. (posture, ears left out) | style sep. (frames) "
          "| within (rad) | between (rad) | targets old–zombie (rad) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    notes = []
    for run in args.runs:
        t0 = time.process_time()
        model, extra = load_character_model(run / "model.safetensors", sm)
        ps = PromptSet.load(run / "prompts.npz")
        src_cfg = json.loads((run / "config.json").read_text())["source"]
        source = load_motion(src_cfg["file"], animation=src_cfg.get("animation")).resample(extra.spec.fps)
        frame = cs.character_frame(source.skeleton)
        targets = [cs.stylize_character(source, s, 1.0, frame) for s in STYLES]
        target_d = pr.posture_distance(*targets)
        for li, mult in enumerate(args.lengths):
            clips = {}
            for text in PROMPTS:
                f_p, mu, sg = ps.bank.lookup(ps.text_emb[ps.texts.index(text)])
                frames = int(round(mult * extra.spec.source_frames))
                clips[text] = sample_character(model, extra, f_p, mu, sg, frames=frames, variations=args.seeds,
                                               seed=0, alpha=BUNDLE.alpha, steps=BUNDLE.steps,
                                               sampler=dif.Sampler(BUNDLE.sampler))
            within = float(np.mean([pr.posture_distance(a, b) for a, b in _pairs_within(clips)]))
            between = float(np.mean([pr.posture_distance(a, b) for a, b in zip(*clips.values())]))
            keep = [j for j in range(source.skeleton.num_joints) if j not in frame.ears]
            no_ears = {k: [c.local_rot[:, keep] for c in v] for k, v in clips.items()}
            print(f"| {run.name} | {mult:g} | {pr.style_separation(clips, 'posture'):.2f} | "
                  f"{pr.style_separation(no_ears, 'posture'):.2f} | {pr.style_separation(clips):.2f} | {within:.4f} | "
                  f"{between:.4f} | {target_d:.4f} |", flush=True)
            if li == 0 and args.joints:
                means = {k: np.stack([pr.mean_pose(c.local_rot) for c in v]) for k, v in clips.items()}
                w = np.mean([pr.quat_angle(m[i], m[k]) for m in means.values() for i in range(len(m))
                             for k in range(i + 1, len(m))], axis=0)                    # (J,)
                b = np.mean([pr.quat_angle(x, y) for x, y in zip(*means.values())], axis=0)
                t = pr.quat_angle(pr.mean_pose(targets[0].local_rot), pr.mean_pose(targets[1].local_rot))
                top = np.argsort(-w)[:args.joints]
                joints = ", ".join(f"{source.skeleton.names[j]} {w[j]:.3f} / {b[j]:.3f} / {t[j]:.3f}" for j in top)
                notes.append(f"{run.name} at {mult:g}×: the joints of most within-prompt posture distance "
                             f"(within / between / targets, rad; {w[top].sum() / w.sum():.0%} of the total): {joints}")
        notes.append(f"{run.name}: {time.process_time() - t0:.0f} CPU s")
    print()
    for n in notes:
        print(f"- {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
