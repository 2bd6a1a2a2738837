"""Checks of a trained character model (stage 2): do the samples move, differ between seeds,
stay close to the source content, and change with the style prompt?

Figures (all on samples of 2x the source length, DDIM 50 steps, fixed seeds):
- ``motion_ratio``: mean joint speed (FK positions, length units / s) of the samples over the
  source's; a collapse to a static pose gives ~0. Target ≥ 0.3.
- ``seed_diversity``: mean per-frame feature distance between two seeds' samples, over the
  source's mean distance to its own time-shifted copy (half a clip) — 0 = identical.
- ``content_nn``: mean distance of each generated frame to its nearest source frame
  (the 6-D rotation channels, unnormalised), with the same for the source's static mean
  pose and for Gaussian noise of the source's per-channel mean and std as references:
  close to source content = much nearer than those.
- ``style_cos``: cos(f_p(prompt), f_p(E(linear(f_Ω)))) where f_Ω is the model's canonical
  feature of the final sample blended with α (paper Eq. 10's view of the output), for
  α = 1 and α = 0: stylised output closer to the prompt than content-only output.
- ``energy_dist``: body-part motion-energy distance (Eq. 9 measure) of α=1 and α=0
  samples to the prompt motion.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from motions_runtime import diffusion as dif
from motions_runtime.bodyparts import body_parts
from motions_runtime.features import character_length, motion_to_features
from motions_runtime.formats import load_motion

from motions_training.style_model import load_checkpoint
from motions_training.train_character import (PromptSet, load_character_model, part_deviation,
                                              sample_character)

DEFAULT_PROMPTS = ("an old man walking", "a zombie", "walking proudly with the chest out", "a sad person walking")


def _speed(motion) -> float:
    p = motion.positions() / character_length(motion.skeleton)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=-1).mean() * motion.fps)


@dataclass
class CharacterEval:
    name: str
    source_frames: int
    sample_frames: int
    motion_ratio: float
    seed_diversity: float
    content_nn: float
    content_nn_static: float
    content_nn_noise: float
    style_cos_alpha1: float
    style_cos_alpha0: float
    energy_dist_alpha1: float
    energy_dist_alpha0: float
    prompts: int
    seconds: float

    def to_json(self) -> dict:
        return dict(self.__dict__)


@torch.no_grad()
def evaluate_character(run: Path, prompts=DEFAULT_PROMPTS, seeds=(0, 1),
                       steps: int = dif.DEFAULT_DDIM_STEPS) -> CharacterEval:
    import time

    from motions_training.encoders import MiniLMEfficientNetEncoder

    t0 = time.perf_counter()
    info = json.loads((run / "config.json").read_text())
    from motions_runtime.paths import project_path as _resolve

    sm, sextra = load_checkpoint(_resolve(info["style_model"]))
    model, ck = load_character_model(run / "model.safetensors", sm)
    model.eval()
    ps = PromptSet.load(run / "prompts.npz")
    spec = ck.spec
    sk, stats, lay, unit = spec.skeleton, spec.norm, spec.layout, spec.length_unit   # lay: joint translations included
    src = load_motion(_resolve(info["source"]["file"]), info["source"]["animation"]).resample(spec.fps)
    src_raw = motion_to_features(src, unit)[:, lay.rot]
    frames = 2 * src.num_frames
    enc = MiniLMEfficientNetEncoder()
    zs = enc.encode_text(list(prompts))
    pm = torch.tensor(body_parts(sk).matrix(), dtype=torch.float32)

    speeds, divs, nns, cos1, cos0, en1, en0 = [], [], [], [], [], [], []
    for z, text in zip(zs, prompts):
        f_p, mu, sigma = ps.bank.lookup(z)
        # the prompt motion for the energy measure: the bank entry nearest to the text
        nearest = int(np.argmax(ps.bank.proj @ (z / np.linalg.norm(z))))
        target = torch.from_numpy(ps.r6_dev[nearest])                            # (Tp, 5, 6)
        for alpha in (1.0, 0.0):
            ms = sample_character(model, ck, f_p, mu, sigma, frames=frames, variations=len(seeds), seed=seeds[0],
                                  alpha=alpha, steps=steps)
            feats = np.stack([stats.normalize(motion_to_features(m, unit, lay)) for m in ms])
            x = torch.from_numpy(feats.astype(np.float32))
            # canonical view of the output (Eq. 10): E(linear(blend(f_Ω)))
            fo, _, _ = model._canonical(x, torch.zeros(len(ms)), torch.from_numpy(f_p[None].repeat(len(ms), 0)))
            st = model._stylise(fo, torch.from_numpy(mu[None].repeat(len(ms), 0)),
                                torch.from_numpy(sigma[None].repeat(len(ms), 0)))
            blend = (1 - alpha) * fo + alpha * st
            fp_out = sm.encoder(sm.decoder.head(blend))[0]
            c = F.cosine_similarity(fp_out, torch.from_numpy(f_p)[None], dim=-1).mean().item()
            den = x * torch.tensor(stats.std, dtype=torch.float32) + torch.tensor(stats.mean, dtype=torch.float32)
            dev = part_deviation(den[..., lay.rot].unflatten(-1, (lay.num_joints, 6)), pm)
            tgt = F.interpolate(target.flatten(1).T[None], size=frames, mode="linear", align_corners=True)[0].T
            e = F.mse_loss(dev, tgt.unflatten(1, (5, 6))[None].expand_as(dev)).item()
            if alpha == 1.0:
                cos1.append(c)
                en1.append(e)
                speeds += [_speed(m) / max(_speed(src), 1e-8) for m in ms]
                raw = np.stack([motion_to_features(m, unit)[:, lay.rot] for m in ms])
                if len(ms) > 1:
                    shift = np.roll(src_raw, src_raw.shape[0] // 2, axis=0)
                    ref = np.linalg.norm(src_raw - shift, axis=-1).mean()
                    divs.append(float(np.linalg.norm(raw[0] - raw[1], axis=-1).mean() / max(ref, 1e-8)))
                d = np.linalg.norm(raw[:, :, None, :] - src_raw[None, None], axis=-1).min(-1)
                nns.append(float(d.mean()))
            else:
                cos0.append(c)
                en0.append(e)
    static = np.linalg.norm(src_raw.mean(0)[None] - src_raw, axis=-1).min()
    rng = np.random.default_rng(0)
    noise = src_raw.mean(0) + src_raw.std(0) * rng.standard_normal((frames, src_raw.shape[1]))
    noise_nn = np.linalg.norm(noise[:, None, :] - src_raw[None], axis=-1).min(-1).mean()
    return CharacterEval(info["source"]["file"] + ":" + str(info["source"]["animation"]), src.num_frames, frames,
                         float(np.mean(speeds)), float(np.mean(divs)) if divs else float("nan"), float(np.mean(nns)),
                         float(static), float(noise_nn), float(np.mean(cos1)), float(np.mean(cos0)),
                         float(np.mean(en1)), float(np.mean(en0)), len(prompts), time.perf_counter() - t0)
