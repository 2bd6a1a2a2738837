"""Real style-labelled mocap: the Bandai-Namco reader, its held-out split, the real change in
traits per style, and the style profiles fitted to it.

The Bandai-Namco-Research-Motiondataset-2 subset in ``../shared/data/human/bandai-namco-2``
(CC BY-NC 4.0: non-commercial) names its files ``<set>_<content>_<style>_<take>.bvh``:
``dataset-2_walk_elderly_003.bvh``. ``read_real_styles`` reads any folder laid out that way
into ``StyleRecord``s (path, set, content, style, take, Motion); the files are centimetres
(``UNIT``: the reader's guess from the rest pose is wrong for a rest pose along +X).

- **Split**: ``HELD_OUT`` fixes the held-out takes per content (walk 009-010, run 006, the
  last take of the others); ``is_held_out`` says which and ``split`` divides records. The
  profiles below are fitted on the other takes only.
- **Real change** (``real_change``): per style, the mean ``style_traits.traits`` of the
  style's takes minus the mean of the normal takes (of one content, held-out takes by
  default), and ``scale``, the per-trait standard deviation over every take of that content
  (all styles): changes are compared in units of ``scale``
  (``style_change_cosine``, ``rank_of_style``).
- **Fitted profiles** (``fit_profile``, ``real_profiles``): for each real style the
  ``char_styles.StyleProfile`` whose ``stylize_character`` of a normal take changes its
  traits as the real style does, fitted by Gauss-Newton on a finite-difference Jacobian
  over the training takes (``FIT_FIELDS``, their bounds and a small pull towards neutral).
  The fitted parameters ship as ``data/real_styles/bandai-namco-2-profiles.json`` (derived
  from CC BY-NC 4.0 data: non-commercial); ``benchmarks/fit_real_profiles.py`` refits them.
  A take is stylised in ``fitting_form``: rooted at its pelvis and with its mean pose as
  the rest pose, because ``char_styles.character_frame`` reads directions from the rest
  pose and Bandai-Namco's rest is a line along +X.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.formats.bvh import read_bvh
from motions_runtime.motion import Motion
from motions_runtime.paths import project_path, shared_data_dir
from motions_runtime.style_traits import TRAIT_NAMES, traits

from motions_runtime.style_profiles import (FIT_FIELDS, PROFILES_FORMAT, STANDING_POSTURE_GAIN, _field,  # noqa: F401
                                            _profile, fit_profile, fitting_form, profile_change, profile_from_dict,
                                            profile_to_dict, read_profiles, standing_posture)
from motions_training.char_styles import StyleProfile, stylize_character

log = logging.getLogger(__name__)

__all__ = ["UNIT", "REAL_STYLES", "NEUTRAL_STYLE", "HELD_OUT", "NEAREST_PROFILE", "FIT_FIELDS", "PROFILES_FILE",
           "StyleRecord", "RealChange", "parse_name", "read_real_styles", "default_folder", "is_held_out", "split",
           "real_change", "style_change_cosine", "rank_of_style", "fitting_form", "profile_change", "fit_profile",
           "profile_to_dict", "profile_from_dict", "real_profiles"]

#: Metres per file unit of the Bandai-Namco files (centimetres).
UNIT = 0.01
#: The dataset's styles; ``NEUTRAL_STYLE`` is the reference every change is measured from.
REAL_STYLES: tuple[str, ...] = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
NEUTRAL_STYLE = "normal"
#: Held-out takes per content; a content not listed holds out its last take (of two or more).
HELD_OUT: dict[str, tuple[int, ...]] = {"walk": (9, 10), "run": (6,), "walk-turn-left": (2,),
                                        "walk-turn-right": (2,), "wave-both-hands": (3,),
                                        "raise-up-both-hands": (3,)}
#: The operator profile (``char_styles.PROFILES``) that stands nearest to each real style.
NEAREST_PROFILE: dict[str, str] = {"elderly": "old", "exhausted": "sad", "active": "energetic",
                                   "youthful": "bouncy"}
#: The committed fitted profiles (``real_profiles``).
PROFILES_FILE = "data/real_styles/bandai-namco-2-profiles.json"

_NAME = re.compile(r"^(?P<set>[^_]+)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)$")


@dataclass(frozen=True, eq=False)
class StyleRecord:
    """One labelled take: its file, name parts and motion (file units, ``UNIT`` m each)."""

    path: Path
    set: str
    content: str
    style: str
    take: int
    motion: Motion

    @functools.cached_property
    def traits(self) -> np.ndarray:
        """``style_traits.traits(motion).vector()``, (len(TRAIT_NAMES),), computed once."""
        return traits(self.motion).vector()

    @property
    def held_out(self) -> bool:
        return is_held_out(self.content, self.take)


def parse_name(path: str | os.PathLike) -> tuple[str, str, str, int] | None:
    """(set, content, style, take) of a file named ``<set>_<content>_<style>_<take>.bvh``,
    or None for a name that does not follow the layout."""
    m = _NAME.match(Path(path).stem)
    return None if m is None else (m["set"], m["content"], m["style"], int(m["take"]))


def default_folder() -> Path:
    """``<shared data>/human/bandai-namco-2``."""
    return shared_data_dir() / "human" / "bandai-namco-2"


def read_real_styles(folder: str | os.PathLike | None = None, *, contents: Iterable[str] | None = None,
                     styles: Iterable[str] | None = None, unit: float = UNIT) -> list[StyleRecord]:
    """Every ``<set>_<content>_<style>_<take>.bvh`` in ``folder`` (not recursive), sorted by
    (content, style, take); other files are skipped.

    Args:
        folder: the dataset folder (default ``default_folder()``).
        contents / styles: keep only these (None: all).
        unit: metres per file unit, passed to ``read_bvh``.

    Raises:
        FormatError: the folder is missing or holds no such file (naming it), or a file
        cannot be read (naming the file).
    """
    folder = Path(default_folder() if folder is None else folder)
    if not folder.is_dir():
        raise FormatError(folder, "no such folder of <set>_<content>_<style>_<take>.bvh files")
    want_c = None if contents is None else set(contents)
    want_s = None if styles is None else set(styles)
    out = []
    for p in sorted(folder.glob("*.bvh")):
        parts = parse_name(p)
        if parts is None:
            log.debug("%s: not named <set>_<content>_<style>_<take>, skipped", p)
            continue
        s, c, st, take = parts
        if (want_c is None or c in want_c) and (want_s is None or st in want_s):
            out.append(StyleRecord(p, s, c, st, take, read_bvh(p, unit=unit)))
    if not out:
        raise FormatError(folder, f"no <set>_<content>_<style>_<take>.bvh file"
                                  f"{' of ' + ', '.join(sorted(want_c)) if want_c else ''}"
                                  f"{' in ' + ', '.join(sorted(want_s)) if want_s else ''}")
    out.sort(key=lambda r: (r.content, r.style, r.take))
    return out


def is_held_out(content: str, take: int, takes: Sequence[int] | None = None) -> bool:
    """Whether take ``take`` of ``content`` is held out (``HELD_OUT``; for a content not
    listed, the last of ``takes`` when there are two or more)."""
    if content in HELD_OUT:
        return take in HELD_OUT[content]
    return takes is not None and len(takes) >= 2 and take == max(takes)


def split(records: Sequence[StyleRecord]) -> tuple[list[StyleRecord], list[StyleRecord]]:
    """(training, held-out) records, disjoint by take within each (content, style)."""
    takes: dict[str, set[int]] = {}
    for r in records:
        takes.setdefault(r.content, set()).add(r.take)
    held = [is_held_out(r.content, r.take, sorted(takes[r.content])) for r in records]
    return [r for r, h in zip(records, held) if not h], [r for r, h in zip(records, held) if h]


@dataclass(frozen=True)
class RealChange:
    """The real change of traits per style for one content (module docstring).

    Attributes:
        content: the content measured (e.g. ``"walk"``).
        change: style -> (len(TRAIT_NAMES),) mean traits of its takes minus the normal mean.
        scale: (len(TRAIT_NAMES),) per-trait std over every take of the content.
        neutral: (len(TRAIT_NAMES),) mean traits of the normal takes used.
        takes: style -> number of takes averaged (normal included).
    """

    content: str
    change: dict[str, np.ndarray]
    scale: np.ndarray
    neutral: np.ndarray
    takes: dict[str, int]


def real_change(records: Sequence[StyleRecord], content: str = "walk", which: str = "held_out") -> RealChange:
    """Per style, mean traits(style takes) - mean traits(normal takes), on the ``which``
    takes (``"held_out"``, ``"train"`` or ``"all"``) of ``content``; ``scale`` is taken over
    every take of the content.

    Raises:
        MotionsError: no take of ``content``, no normal take among ``which``, or a bad ``which``.
    """
    if which not in ("held_out", "train", "all"):
        raise MotionsError(f"which must be 'held_out', 'train' or 'all', got {which!r}")
    of = [r for r in records if r.content == content]
    if not of:
        raise MotionsError(f"no take of {content!r} among {len(records)} records")
    train, held = split(of)
    use = {"held_out": held, "train": train, "all": of}[which]
    by: dict[str, list[np.ndarray]] = {}
    for r in use:
        by.setdefault(r.style, []).append(r.traits)
    if NEUTRAL_STYLE not in by:
        raise MotionsError(f"no {NEUTRAL_STYLE!r} take of {content!r} among the {which} takes")
    neutral = np.mean(by[NEUTRAL_STYLE], axis=0)
    scale = np.std([r.traits for r in of], axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    change = {s: np.mean(v, axis=0) - neutral for s, v in sorted(by.items()) if s != NEUTRAL_STYLE}
    return RealChange(content, change, scale, neutral, {s: len(v) for s, v in sorted(by.items())})


def style_change_cosine(ours: np.ndarray, real: np.ndarray, scale: np.ndarray) -> float:
    """Cosine between two trait changes (len(TRAIT_NAMES),) each divided by ``scale``; 0
    when either is zero."""
    a = np.asarray(ours, np.float64) / scale
    b = np.asarray(real, np.float64) / scale
    n = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b / n) if n > 1e-12 else 0.0


def rank_of_style(ours: np.ndarray, real_by_style: dict[str, np.ndarray], scale: np.ndarray, style: str) -> int:
    """Rank (1 = best) of ``style``'s real change among every real change in
    ``real_by_style`` (the six non-normal styles) by cosine with ``ours``."""
    if style not in real_by_style:
        raise MotionsError(f"no real change of {style!r}; styles are {sorted(real_by_style)}")
    cos = {s: style_change_cosine(ours, v, scale) for s, v in real_by_style.items()}
    return 1 + sum(c > cos[style] for s, c in cos.items() if s != style)


# --------------------------------------------------------------------------- fitting
def real_profiles(path: str | os.PathLike | None = None) -> dict[str, StyleProfile]:
    """The profiles fitted to the real styles (style -> ``StyleProfile``), read from
    ``PROFILES_FILE`` (derived from CC BY-NC 4.0 data: non-commercial), each with its
    quadruped posture (``style_profiles.standing_posture``).

    Raises:
        FormatError: the file is missing, not JSON, of another format or a bad profile.
    """
    return read_profiles(project_path(PROFILES_FILE) if path is None else Path(path))


# --------------------------------------------------------------------------- trait table
#: The committed trait table of the training takes (:func:`real_trait_table`).
TRAITS_FILE = "data/real_styles/bandai-namco-2-traits.json"
TRAITS_FORMAT = "motions-real-traits/1"
#: How the takes are read for the table: as a motion prompt of a bundle at this rate with
#: the style encoder's longest window (``prompt_encoding.canonical_prompt_motion``).
TRAIT_FPS = 30.0
TRAIT_MAX_LEN = 240


def prompt_traits(path: str | os.PathLike, fps: float = TRAIT_FPS, max_len: int = TRAIT_MAX_LEN) -> np.ndarray:
    """The traits (len(TRAIT_NAMES),) of a motion file read as a motion prompt is."""
    from motions_runtime.prompt_encoding import canonical_prompt_motion

    return traits(canonical_prompt_motion(path, fps, max_len)).vector()


def build_trait_table(records: Sequence[StyleRecord]) -> "TraitTable":
    """The :class:`style_bank.TraitTable` of ``records`` (the training takes): mean traits
    per (style, content) of the takes read as motion prompts, compared in the per-trait
    standard deviation over all of them."""
    from motions_runtime.style_bank import TraitTable

    if not records:
        raise MotionsError("a trait table needs at least one labelled take")
    x = np.array([prompt_traits(r.path) for r in records])                    # (R, T)
    keys = sorted({(r.style, r.content) for r in records})
    mean = np.array([x[[i for i, r in enumerate(records) if (r.style, r.content) == k]].mean(axis=0) for k in keys])
    scale = np.maximum(x.std(axis=0), 1e-6)
    return TraitTable(tuple(k[0] for k in keys), tuple(k[1] for k in keys), mean, scale)


def trait_table_to_dict(table: "TraitTable", source: str) -> dict:
    from motions_runtime.style_traits import TRAIT_NAMES

    return {"format": TRAITS_FORMAT, "source": source, "license": "CC BY-NC 4.0 (derived from "
            "Bandai-Namco-Research-Motiondataset-2)", "traits": list(TRAIT_NAMES),
            "scale": [round(float(v), 6) for v in table.scale],
            "entries": [{"style": s, "content": c, "mean": [round(float(v), 6) for v in m]}
                        for s, c, m in zip(table.styles, table.contents, table.mean)]}


def real_trait_table(path: str | os.PathLike | None = None) -> "TraitTable":
    """The committed trait table (``TRAITS_FILE``; derived from CC BY-NC 4.0 data).

    Raises:
        FormatError: the file is missing, not JSON, of another format, or its numbers are bad.
    """
    from motions_runtime.errors import read_json_file
    from motions_runtime.style_bank import TraitTable
    from motions_runtime.style_traits import TRAIT_NAMES

    p = project_path(TRAITS_FILE) if path is None else Path(path)
    doc = read_json_file(p, "real-style trait table")
    if not isinstance(doc, dict) or doc.get("format") != TRAITS_FORMAT or doc.get("traits") != list(TRAIT_NAMES):
        raise FormatError(p, f"not a {TRAITS_FORMAT} file of the traits {list(TRAIT_NAMES)}")
    try:
        e = doc["entries"]
        return TraitTable(tuple(x["style"] for x in e), tuple(x["content"] for x in e),
                          np.array([x["mean"] for x in e], np.float64), np.array(doc["scale"], np.float64))
    except (KeyError, TypeError, ValueError, MotionsError) as err:
        raise FormatError(p, f"bad trait table: {err}") from None
