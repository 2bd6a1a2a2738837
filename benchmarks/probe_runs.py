"""The motion probe of trained character runs with text prompts, plus a contact
sheet per run to look at.

    python benchmarks/probe_runs.py runs/wuson-bp runs/horse-bp [--guidance 1 2] [--json out.json]
        [--sheet docs/probe-{run}.png]

Text prompts are the training phrases' MiniLM embeddings stored in the run's prompt set
(``PromptSet.text_emb``), looked up in the prompt bank like the runtime does, so no encoder
is loaded. Per run and guidance scale: speed / spread ratios, the seed distance and the unevenness
(``probe.unevenness`` of the clips over the source's) of
``--seeds`` clips of 2x the source length per prompt at alpha 1, and the style separation
over the prompts (training/probe.py). CPU seconds per run are printed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from motions_runtime import diffusion as dif
from motions_runtime.formats import load_motion
from motions_training import probe as pr
from motions_training.style_model import load_checkpoint
from motions_training.train_character import PromptSet, load_character_model, sample_character

PROMPTS = ("an old man walking", "walking like a zombie", "walking proudly with the chest out",
           "a sad person walking")


def probe_run(run: Path, style_model: Path, guidance: float, seeds: int, steps: int, alpha: float = dif.DEFAULT_ALPHA,
              prompts: tuple[str, ...] = PROMPTS, weights: str = "model.safetensors",
              sampler: str = dif.Sampler.DDIM.value) -> tuple[dict, dict]:
    sm, _ = load_checkpoint(style_model)
    model, extra = load_character_model(run / weights, sm)
    ps = PromptSet.load(run / "prompts.npz")
    cfg = json.loads((run / "config.json").read_text())
    source = load_motion(cfg["source"]["file"], animation=cfg["source"].get("animation")).resample(extra.spec.fps)
    frames = 2 * extra.spec.source_frames
    clips, rows = {}, {}
    for text in prompts:
        if text not in ps.texts:
            raise SystemExit(f"{text!r} is not a training phrase of {run}")
        f_p, mu, sg = ps.bank.lookup(ps.text_emb[ps.texts.index(text)])
        clips[text] = sample_character(model, extra, f_p, mu, sg, frames=frames, variations=seeds, seed=0,
                                       alpha=alpha, steps=steps, guidance=guidance, sampler=sampler)
        rows[text] = pr.probe(source, clips[text]).to_dict()
        rows[text]["unevenness_ratio"] = float(np.mean([pr.unevenness(m) for m in clips[text]]) / pr.unevenness(source))
    summary = {"run": str(run), "step": extra.step, "guidance": guidance, "alpha": alpha,
               "sampler": sampler, "steps": steps,
               "speed_ratio": float(np.mean([r["speed_ratio"] for r in rows.values()])),
               "spread_ratio": float(np.mean([r["spread_ratio"] for r in rows.values()])),
               "seed_distance": float(np.mean([r["seed_distance"] for r in rows.values()])),
               "unevenness_ratio": float(np.mean([r["unevenness_ratio"] for r in rows.values()])),
               "style_separation": pr.style_separation(clips),
               "style_separation_posture": pr.style_separation(clips, "posture"), "prompts": rows}
    return summary, {"source": source, **clips}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--style-model", type=Path, default=Path("models/style/model.safetensors"))
    ap.add_argument("--guidance", type=float, nargs="+", default=[dif.DEFAULT_GUIDANCE])
    ap.add_argument("--alpha", type=float, default=dif.DEFAULT_ALPHA)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=dif.DEFAULT_DDIM_STEPS)
    ap.add_argument("--sampler", default=dif.Sampler.DDIM.value, help="a runtime.diffusion.Sampler value")
    ap.add_argument("--weights", nargs="+", default=["model.safetensors"],
                    help="weight files in each run (e.g. snap-1000.safetensors) for a learning curve")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--sheet", default=None, help="contact sheet path pattern with {run} (first guidance only)")
    ap.add_argument("--prompts", nargs="+", default=list(PROMPTS), help="training phrases (default: the four above)")
    args = ap.parse_args(argv)
    prompts = tuple(args.prompts)
    torch.set_num_threads(1)
    out = []
    for run in args.runs:
        for gi, (g, w) in enumerate((g, w) for w in args.weights for g in args.guidance):
            if not (run / w).exists():
                continue
            c0 = time.process_time()
            s, clips = probe_run(run, args.style_model, g, args.seeds, args.steps, args.alpha, prompts, weights=w,
                                 sampler=args.sampler)
            log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines() if x.strip()]
            s["train_cpu_minutes"] = next((round(r["cpu"] / 60, 1) for r in log if r["step"] == s["step"] and "cpu" in r), None)
            s["cpu_seconds"] = round(time.process_time() - c0, 1)
            out.append(s)
            print(f"{run.name:14s} step {s['step']} ({s['train_cpu_minutes']} cpu min) g={g:g}: speed x{s['speed_ratio']:.2f} spread "
                  f"x{s['spread_ratio']:.2f} seeds {s['seed_distance']:.2f} uneven x{s['unevenness_ratio']:.2f} style sep {s['style_separation']:.2f} (posture "
                  f"{s['style_separation_posture']:.2f})"
                  f"  ({s['cpu_seconds']} cpu s)", flush=True)
            for text, r in s["prompts"].items():
                print(f"    {text:40s} speed x{r['speed_ratio']:.2f} spread x{r['spread_ratio']:.2f} "
                      f"seeds {r['seed_distance']:.2f}")
            if args.sheet and gi == 0:
                from motions_training.contact_sheet import contact_sheet

                rows = [("source", clips["source"])] + [(f"{t[:18]} s{i}", m) for t in prompts
                                                        for i, m in enumerate(clips[t][:2])]
                contact_sheet(rows, args.sheet.format(run=run.name), frames=8)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
