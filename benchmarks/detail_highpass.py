#!/usr/bin/env python
"""Experiment (session 10, docs/training.md "Where the frame-to-frame roughness comes from"):
the detail head high-passed (its own stride-k low-pass removed, by an in-process patch of
``TSDModel._canonical``), trained at the protocol's 1000 steps, against the protocol's own
models of the same sources (ours and ``no_tet``), each measured by the same call.

    python benchmarks/detail_highpass.py horse_walk human_walk

Needs an evaluation work folder with its models and prompt set (``runs/eval-s10``, from
``motions-eval --out runs/eval-s10``); trains into ``runs/s10/hp``. Prints one line per
(source, method). A script, not a test.
"""
import logging, sys, time; logging.basicConfig(level=logging.ERROR)
from pathlib import Path
import numpy as np, torch
torch.set_num_threads(1)
from motions_training import tsd_model as T
from motions_training.evaluation import EvalConfig
from motions_training.evaluation.methods import train_config
from motions_training.evaluation.data import load_source
from motions_training.evaluation.protocol import SOURCES
from motions_training.style_model import load_checkpoint
from motions_training.train_character import PromptSet, load_character_model, sample_character, train_character
from motions_training import metrics as M, probe as pr
from motions_runtime.bodyparts import body_parts

W = Path("runs/eval-s10"); OUT = Path("runs/s10/hp"); SM = Path("models/style/model.safetensors")
ps = PromptSet.load(W / "prompts.npz")
sm, _ = load_checkpoint(SM)
orig = T.TSDModel._canonical
def highpassed(self, *a, **k):
    f_omega, root, detail = orig(self, *a, **k)
    if detail is not None:
        kk = self.config.joint_stride
        detail = detail - T.temporal_upsample(T.temporal_downsample(detail, kk), kk, detail.shape[1])
    return f_omega, root, detail
texts = {"old": "an old man walking", "zombie": "walking like a zombie"}
def measure(model, ck, src):
    clips = {}
    for s, text in texts.items():
        i = ps.texts.index(text) if text in ps.texts else None
        f_p, mu, sg = ps.bank.lookup(ps.text_emb[i])
        clips[s] = sample_character(model, ck, f_p, mu, sg, frames=2 * ck.spec.source_frames, variations=6, seed=0, alpha=1.0, steps=50)
    feet = body_parts(src.skeleton).feet
    ms = clips["old"] + clips["zombie"]
    return (np.mean([M.jitter(m) for m in ms]), np.mean([M.foot_skating(m, feet) for m in ms]),
            pr.style_separation(clips, "posture"), np.mean([pr.probe(src, c).speed_ratio for c in clips.values()]),
            np.mean([pr.probe(src, c).seed_distance for c in clips.values()]))
for key in sys.argv[1:]:
    src = load_source(SOURCES[key])
    for meth in ("motions", "motions_no_tet"):
        T.TSDModel._canonical = orig
        model, ck = load_character_model(W / "models" / key / meth / "model" / "model.safetensors", sm)
        a = measure(model, ck, src)
        T.TSDModel._canonical = highpassed
        run = OUT / key / meth
        if not (run / "model.safetensors").exists():
            t0 = time.process_time()
            train_character(run, src, SM, train_config(EvalConfig(), meth), prompts=ps, source={"file": SOURCES[key].file, "animation": SOURCES[key].animation})
        model, ck = load_character_model(run / "model.safetensors", sm)
        b = measure(model, ck, src)
        print(f"{key} {meth:15s} protocol: jitter {a[0]:.2f} skate {a[1]:.3f} sep {a[2]:.2f} speed {a[3]:.2f} seeds {a[4]:.2f} | high-passed detail: jitter {b[0]:.2f} skate {b[1]:.3f} sep {b[2]:.2f} speed {b[3]:.2f} seeds {b[4]:.2f}", flush=True)
