"""Train a character and ship it: the pieces ``motions-train character --bundle`` puts
together around stage 2 (``train_character``) and the export (``motions_export``).

- :func:`choose_clip`: the clip to train on: the one named, else the one the matching
  engine would vary (``motions_runtime.matching.pick_clip``), with the reason;
- :class:`TrainProgress`: the progress of a training run (step / total, loss, CPU minutes,
  ETA): a tqdm bar on a terminal, a log line every ``every`` steps otherwise;
- :func:`quick_probe` and :func:`probe_problems`: a small motion probe of the trained model
  (``motions_training.probe``: a few seeds of one text prompt at the bundle's sampler
  defaults) and what it says against the wanted figures (DESIGN §11 "Motion": speed and
  spread 0.6-1.5x the source's, seed distance >= 0.3), the undertraining check shown at the
  end of a run.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from motions_runtime.motion import Motion

from motions_training.probe import ProbeFigures

log = logging.getLogger(__name__)

#: the probe's wanted figures (DESIGN §11, docs/evaluation.md "The motion probe")
SPEED_RANGE = (0.6, 1.5)
SPREAD_RANGE = (0.6, 1.5)
MIN_SEED_DISTANCE = 0.3
#: the quick probe: seeds of one prompt (the probe study's first prompt, when a phrase of the run)
PROBE_SEEDS = 3
PROBE_PROMPT = "an old man walking"


@dataclass(frozen=True)
class ClipChoice:
    """The clip a run trains on: ``motion``, its ``name`` and, when it was not named,
    ``reason`` (why it was picked) and ``others`` (the file's other clips)."""

    motion: Motion
    name: str
    reason: str | None = None
    others: tuple[str, ...] = ()

    def describe(self, path: str | os.PathLike) -> str | None:
        """The one line that names a picked clip, None when it was named."""
        if self.reason is None:
            return None
        rest = f"; the file also has {', '.join(self.others)}" if self.others else ""
        return (f"no --animation: training on {self.name!r} of {Path(path).name} ({self.motion.num_frames} frames at "
                f"{self.motion.fps:g} fps), {self.reason}{rest}; pass --animation NAME for another")


def choose_clip(path: str | os.PathLike, animation: str | None) -> ClipChoice:
    """The clip of ``path`` to train on: ``animation`` (``formats.load_motion``'s
    ``NAME[START:STOP]`` included), else ``matching.pick_clip``'s choice (the first clip whose
    name holds a word of ``CLIP_WORDS``, else the longest), with the reason.

    Raises:
        FormatError, GenMMError: naming the file (no such clip, no usable clip).
    """
    from motions_runtime.formats import load_motion, load_motions
    from motions_runtime.matching import CLIP_WORDS, pick_clip

    if animation is not None:
        m = load_motion(path, animation)
        return ClipChoice(m, animation)
    clips = load_motions(path)
    m = pick_clip(clips, None, path)
    name = next(n for n, c in clips.items() if c is m)
    word = next((w for w in CLIP_WORDS if w in re.sub(r"[^a-z]+", " ", name.lower())), None)
    if len(clips) == 1:
        reason = "its only clip"
    elif word is not None:
        reason = f"the first clip whose name holds {word!r} (the matching engine's choice: {', '.join(CLIP_WORDS)}, " \
                 f"else the longest)"
    else:
        reason = f"the longest clip (no name holds {', '.join(CLIP_WORDS)})"
    return ClipChoice(m, name, reason, tuple(n for n in clips if n != name))


class TrainProgress:
    """``progress(step, total, vals)`` of ``train_character``: step / total, loss, CPU
    minutes (this process, every thread) and ETA (from the wall-clock rate since the first
    step seen, so a resumed run's earlier steps do not count).

    On a terminal (``stream.isatty()``) a tqdm bar; otherwise a log line every ``every``
    steps and at the last, e.g. ``training wolf: step 250/6000 (4%), loss 0.2141, 1.3 CPU
    min, ETA 8.4 min``."""

    def __init__(self, desc: str, total: int, *, every: int = 100, stream: TextIO | None = None,
                 tty: bool | None = None):
        self.desc, self.total, self.every = desc, int(total), max(1, int(every))
        stream = stream or sys.stderr
        self.tty = bool(getattr(stream, "isatty", lambda: False)()) if tty is None else tty
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, desc=desc, unit="step", dynamic_ncols=True, file=stream)
        self.cpu0 = time.process_time()
        self.t0: float | None = None
        self.step0 = self.step = 0
        self.last: dict = {}

    def eta_minutes(self, step: int) -> float | None:
        """Minutes left at the rate since the first step seen; None before two steps."""
        if self.t0 is None or step <= self.step0:
            return None
        rate = (step - self.step0) / max(time.perf_counter() - self.t0, 1e-9)  # steps per second
        return (self.total - step) / rate / 60.0

    def cpu_minutes(self) -> float:
        return (time.process_time() - self.cpu0) / 60.0

    def line(self, step: int, vals: dict) -> str:
        eta = self.eta_minutes(step)
        return (f"{self.desc}: step {step}/{self.total} ({step / max(self.total, 1):.0%}), loss {vals.get('loss', float('nan')):.4f}, "
                f"{self.cpu_minutes():.1f} CPU min, ETA {'?' if eta is None else f'{eta:.1f} min'}")

    def __call__(self, step: int, total: int, vals: dict) -> None:
        if self.t0 is None:
            self.t0, self.step0 = time.perf_counter(), step - 1
        self.total, self.last, self.step = int(total), vals, step
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.update(step - self.bar.n)
            if step % 10 == 0 or step == total:
                self.bar.set_postfix(loss=f"{vals.get('loss', float('nan')):.4f}", cpu=f"{self.cpu_minutes():.1f}min")
        elif step % self.every == 0 or step == total:
            log.info("%s", self.line(step, vals))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def quick_probe(run: str | os.PathLike, source: Motion, style_model: str | os.PathLike, *,
                seeds: int = PROBE_SEEDS, prompt: str = PROBE_PROMPT) -> tuple[ProbeFigures, str]:
    """A small motion probe of the trained model in ``run`` (its ``model.safetensors``, the
    EMA weights the export ships): ``seeds`` clips of twice the training clip, one text
    prompt (``prompt`` when it is a training phrase of the run's prompt set, else its first
    phrase, looked up in the run's style bank: no text encoder is loaded), sampled at the
    bundle's sampler defaults (``diffusion.SamplerDefaults``), against ``source`` (the
    training clip) resampled to the model's rate. A few seconds on the default preset.

    Returns:
        (the :class:`~motions_training.probe.ProbeFigures`, the prompt used).
    """
    import torch

    from motions_runtime import diffusion as dif
    from motions_training.probe import probe
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import PromptSet, load_character_model, sample_character

    run = Path(run)
    sm, _ = load_checkpoint(Path(style_model))
    model, ck = load_character_model(run / "model.safetensors", sm)
    ps = PromptSet.load(run / "prompts.npz")
    text = prompt if prompt in ps.texts else ps.texts[0]
    f_p, mu, sigma = ps.bank.lookup(ps.text_emb[ps.texts.index(text)])
    d = dif.SamplerDefaults()
    with torch.no_grad():
        clips = sample_character(model, ck, f_p, mu, sigma, frames=2 * ck.spec.source_frames, variations=seeds,
                                 seed=0, alpha=d.alpha, steps=d.steps, sampler=dif.Sampler(d.sampler),
                                 guidance=d.guidance)
    return probe(source.resample(ck.spec.fps), clips), text


def probe_problems(fig: ProbeFigures) -> list[str]:
    """What the probe's figures miss of the wanted ones ([] when none): e.g. ``speed 0.04x
    the source's (wanted 0.6-1.5x)``."""
    out = []
    for what, v, (lo, hi) in (("speed", fig.speed_ratio, SPEED_RANGE), ("pose spread", fig.spread_ratio, SPREAD_RANGE)):
        if not lo <= v <= hi:
            out.append(f"{what} {v:.2f}x the source's (wanted {lo:g}-{hi:g}x)")
    if not fig.seed_distance >= MIN_SEED_DISTANCE:
        out.append(f"seed distance {fig.seed_distance:.2f} (wanted >= {MIN_SEED_DISTANCE:g})")
    return out


def resume_steps(done: int, default: int) -> int:
    """The ``--steps`` to suggest for ``--resume`` of a run that stopped at ``done`` steps:
    twice as many, at least the default preset's ``default``, rounded up to 100."""
    n = max(2 * int(done), int(default))
    return -(-n // 100) * 100
