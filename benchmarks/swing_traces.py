"""Joint swings over time: what a trained character run generates against its source and
its style target (docs/training.md, "Crops that wrap, and the swing amplitude").

    python benchmarks/swing_traces.py runs/horse-walk --joints l_thigh r_thigh l_upperarm \
        --style old --out docs/swing-horse.png [--sampler dpmpp_2m --steps 10]

One panel per joint: the joint's signed swing angle (its local rotation relative to its
mean pose, as axis-angle, projected on the axis it swings about most in the source) per
frame, for the source played twice, the style's training target (``char_styles``) played
twice, and two seeds at α = 0 and at α = 1 with a training phrase of the style (``--text``).
Printed: the samples' pose spread over their reference's (the source at α = 0, the target at
α = 1), overall, for the joints with the larger and the smaller half of the swings, and per
named joint. The
figures of ``training/probe.py`` average these curves away; the picture shows whether a
sample makes whole strides, how far it swings, and whether seeds differ.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from motions_runtime import diffusion as dif


def relative_aa(q: np.ndarray) -> np.ndarray:
    """(F, 4) local rotations of one joint → (F, 3) axis-angle relative to the clip's mean
    rotation of that joint."""
    from motions_runtime import rotations as rot
    from motions_training.probe import mean_pose

    m = mean_pose(q[:, None])[0]
    return rot.q_to_a(rot.q_mul(rot.q_conj(np.broadcast_to(m, q.shape)), q))


def swing(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(F, 4) local rotations of one joint → (F,) angle (rad) about ``axis`` relative to the
    clip's mean rotation."""
    return relative_aa(q) @ axis


def main(argv: list[str] | None = None) -> int:
    import matplotlib
    import torch

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from motions_runtime.formats import load_motion
    from motions_training import char_styles as cs
    from motions_training.probe import mean_pose
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import PromptSet, load_character_model, sample_character

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--joints", nargs="+", required=True)
    ap.add_argument("--style", default="old")
    ap.add_argument("--text", default=None, help="a training phrase of the style (default: its first)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    ap.add_argument("--sampler", default=dif.SamplerDefaults().sampler)
    ap.add_argument("--steps", type=int, default=dif.SamplerDefaults().steps)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    sm, _ = load_checkpoint(args.style_model)
    model, ck = load_character_model(args.run / "model.safetensors", sm)
    ps = PromptSet.load(args.run / "prompts.npz")
    src_cfg = json.loads((args.run / "config.json").read_text())["source"]
    src = load_motion(src_cfg["file"], animation=src_cfg.get("animation")).resample(ck.spec.fps)
    text = args.text or next(t for t, k in zip(ps.texts, ps.text_style) if ps.styles[k] == args.style)
    f_p, mu, sg = ps.bank.lookup(ps.text_emb[ps.texts.index(text)])
    target = cs.stylize_character(src, args.style, 1.0)
    frames = 2 * src.num_frames
    gen = {a: sample_character(model, ck, f_p, mu, sg, frames=frames, variations=2, alpha=a, steps=args.steps,
                               sampler=args.sampler) for a in (0.0, 1.0)}
    names = list(src.skeleton.names)
    # per joint: the samples' pose spread over their reference's (source at α = 0, target at α = 1)
    from motions_training.probe import quat_angle

    def joint_spread(m):
        return quat_angle(m.local_rot, mean_pose(m.local_rot)[None]).mean(0)          # (J,)

    for a, ref in ((0.0, src), (1.0, target)):
        r = joint_spread(ref)
        g = np.mean([joint_spread(m) for m in gen[a]], 0)
        big = r >= np.median(r)
        print(f"alpha {a:g} vs {'source' if a == 0 else args.style + ' target'}: spread {g.mean() / r.mean():.2f}; "
              f"joints with the larger half of the swings {g[big].sum() / r[big].sum():.2f}, "
              f"the smaller half {g[~big].sum() / r[~big].sum():.2f}; "
              + ", ".join(f"{n} {g[names.index(n)] / r[names.index(n)]:.2f}" for n in args.joints))
    fig, axs = plt.subplots(len(args.joints), 1, figsize=(11, 2.1 * len(args.joints)), squeeze=False)
    for ax, name in zip(axs[:, 0], args.joints):
        j = names.index(name)
        q = src.local_rot[:, j]
        aa = relative_aa(q)
        axis = np.linalg.svd(aa - aa.mean(0))[2][0]               # the axis it swings about most
        ax.plot(np.tile(swing(q, axis), 2)[:frames], "k", lw=2.2, label="source, played twice")
        ax.plot(np.tile(swing(target.local_rot[:, j], axis), 2)[:frames], color="0.55", ls="--", lw=2,
                label=f"{args.style} target")
        for a, cols in ((0.0, ("tab:blue", "tab:cyan")), (1.0, ("tab:red", "tab:pink"))):
            for i, (m, c) in enumerate(zip(gen[a], cols)):
                ax.plot(swing(m.local_rot[:, j], axis), color=c, lw=1.1, label=f"α={a:g} seed {i}")
        ax.set_title(name, fontsize=9, loc="left")
        ax.set_ylabel("rad")
    axs[0, 0].legend(ncol=6, fontsize=7, loc="upper right")
    axs[-1, 0].set_xlabel(f"frame ({ck.spec.fps:g} fps)")
    fig.suptitle(f"{args.run.name} (step {ck.step}), \"{text}\", {args.sampler} {args.steps} steps", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=72)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
