"""Does a stylised clip move the way real people move that style? (docs/evaluation.md,
"Real-style traits").

For each real style (``real_styles.RealChange``: mean traits of the style's real takes minus
the normal takes'), a method stylises source clips with that style's prompt; ours is the mean
over sources and outputs of ``traits(output) - traits(source)``. The score per style is the
cosine of ours with the real change (both divided by the per-trait ``scale``) and the rank of
the right style among the six non-normal styles by that cosine (1 = ours points nearer the
right style's change than any other's).

``real_vs_ours_sheet`` draws a real held-out take beside ours (and the source) on one contact
sheet (``contact_sheet.contact_sheet``).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from motions_runtime.errors import MotionsError
from motions_runtime.motion import Motion
from motions_runtime.style_traits import TRAIT_NAMES, traits

from motions_training.real_styles import RealChange, rank_of_style, style_change_cosine

log = logging.getLogger(__name__)

__all__ = ["Generate", "StyleScore", "RealStyleReport", "evaluate_real_styles", "real_vs_ours_sheet"]

#: ``generate(source, prompt)`` -> one stylised clip or several (seeds).
Generate = Callable[[Motion, str], "Motion | Sequence[Motion]"]


@dataclass(frozen=True)
class StyleScore:
    """One style's score: ``ours`` and ``real`` are (len(TRAIT_NAMES),) trait changes."""

    style: str
    prompt: str
    cosine: float
    rank: int
    ours: np.ndarray
    real: np.ndarray


@dataclass(frozen=True)
class RealStyleReport:
    """Scores per style (``scores``, sorted by style) for one content."""

    content: str
    scores: dict[str, StyleScore]
    scale: np.ndarray

    @property
    def mean_cosine(self) -> float:
        return float(np.mean([s.cosine for s in self.scores.values()]))

    @property
    def top1(self) -> float:
        """Share of styles ranked first."""
        return float(np.mean([s.rank == 1 for s in self.scores.values()]))

    def table(self) -> str:
        """A markdown table: style, prompt, cosine, rank, then ours / real per trait in
        units of ``scale``."""
        head = "| style | prompt | cosine | rank | " + " | ".join(TRAIT_NAMES) + " |"
        rows = [head, "|" + "---|" * (4 + len(TRAIT_NAMES))]
        for s in self.scores.values():
            cells = [f"{o:+.2f} / {r:+.2f}" for o, r in zip(s.ours / self.scale, s.real / self.scale)]
            rows.append(f"| {s.style} | {s.prompt} | {s.cosine:.3f} | {s.rank} | " + " | ".join(cells) + " |")
        return "\n".join(rows)


def evaluate_real_styles(generate: Generate, sources: Sequence[Motion], real: RealChange,
                         prompts: dict[str, str] | None = None) -> RealStyleReport:
    """Score ``generate`` against the real change of every style in ``real`` (module
    docstring).

    Args:
        generate: (source clip, prompt) -> stylised clip(s).
        sources: the clips to stylise (normal takes, held out from any fitting).
        real: ``real_styles.real_change(...)``.
        prompts: style -> prompt (default: the style's name); styles not in it use their name.

    Raises:
        MotionsError: no sources, or ``generate`` returned no clip or not a ``Motion``.
    """
    if not sources:
        raise MotionsError("evaluate_real_styles needs at least one source clip")
    prompts = prompts or {}
    base = [traits(m).vector() for m in sources]
    ours: dict[str, np.ndarray] = {}
    for style in real.change:
        prompt = prompts.get(style, style)
        deltas = []
        for src, b in zip(sources, base):
            out = generate(src, prompt)
            outs = [out] if isinstance(out, Motion) else list(out)
            if not outs or not all(isinstance(o, Motion) for o in outs):
                raise MotionsError(f"generate({src.name!r}, {prompt!r}) must return a Motion or a list of them")
            deltas += [traits(o).vector() - b for o in outs]
        ours[style] = np.mean(deltas, axis=0)
        log.debug("%s (%r): %d clips", style, prompt, len(deltas))
    scores = {s: StyleScore(s, prompts.get(s, s), style_change_cosine(ours[s], real.change[s], real.scale),
                            rank_of_style(ours[s], real.change, real.scale, s), ours[s], real.change[s])
              for s in sorted(real.change)}
    return RealStyleReport(real.content, scores, real.scale)


def real_vs_ours_sheet(real_take: Motion, ours: Motion, path: str | os.PathLike, *, source: Motion | None = None,
                       labels: tuple[str, str, str] = ("real", "ours", "source"), frames: int = 8,
                       view: str = "side") -> Path:
    """A contact sheet (PNG) with the real held-out take, ours and, if given, the source,
    one row each (``contact_sheet.contact_sheet``; written atomically)."""
    from motions_training.contact_sheet import contact_sheet

    rows = [(labels[0], real_take), (labels[1], ours)] + ([(labels[2], source)] if source is not None else [])
    return contact_sheet(rows, path, frames=frames, view=view,
                         title=f"{labels[0]}: {real_take.name}  |  {labels[1]}: {ours.name}")
