"""The "Real styles" section of the evaluation: does a bundle's output move the way real
people move a style? (``motions-eval real-style``; docs/evaluation.md, "Real-style traits").

Everything is sampled through the runtime, as a user gets it: the bundle verified
(``bundle.verify_bundle``), the character's skeleton checked against it
(``stylize.find_bundle``), prompts encoded by ``prompt_encoding.PromptEncoder`` (text through
the style bank, motion files through ``style_encoder.onnx`` exactly as ``--style-motion``
reads them), clips sampled by ``stylize.sample_motions`` with the manifest's sampler defaults
and finished by ``footplant.finish_clip`` (what ``stylize.stylize`` does, with the encoders
and graphs loaded once per bundle instead of once per prompt). No torch.

The truth is Bandai-Namco-Research-Motiondataset-2 (``real_styles.read_real_styles``; CC BY-NC
4.0): the real change of a style (``real_styles.real_change`` on the held-out walk takes) is
the mean ``style_traits`` of its takes minus the normal takes', in units of ``scale`` (the
per-trait standard deviation over every walk take). Per bundle, with its training clip as the
source and ``seeds`` variations per prompt (one batch, seed 0):

- **text**: per non-normal style, its first training phrase and its held-out paraphrases
  (``style_library.REAL_STYLES[style].labels[0]`` / ``.held_out_labels``); ours = the mean
  over prompts and seeds of ``traits(output) - traits(source)``; scored by
  ``real_styles.style_change_cosine`` with the style's real change and
  ``real_styles.rank_of_style`` among the six styles (1 = nearest the right one);
- **motion**: per style, each of its held-out walk takes (the raw ``.bvh``) as the prompt,
  scored the same way;
- **neutral**: ``"walking normally"`` and a held-out paraphrase of normal; every trait of the
  mean output must stay within ``NEUTRAL_SD`` real-style standard deviations of the source;
- **retrieval**: every held-out take (all contents) as a motion prompt, and every style's
  held-out paraphrases as text: is the prompt's style the top-1 style of the
  ``StyleCode.report`` (``style_bank.LookupReport``)? For a bank with real styles only those
  7 are read from the report; a bank of operator styles only (the permissive bundles) hits
  when it reaches the operator the real style replaces or stands nearest to
  (``REAL_STYLES[style].replaces``, ``real_styles.NEAREST_PROFILE``): the operators baseline;
- **sheets**: per style, a real held-out walk take (cut to the output's duration) above ours
  (the first training phrase, first seed) and the source (``real_style.real_vs_ours_sheet``).

``GATES`` says what a bundle must reach; ``write_section`` merges the result into
``results.json`` (key ``real_style``) and ``results.md`` (section ``## Real styles``).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.motion import Motion
from motions_runtime.prompt_encoding import Prompt, PromptEncoder, PromptKind, StyleCode
from motions_runtime.style_traits import TRAIT_NAMES, traits

from motions_training.real_styles import (NEAREST_PROFILE, NEUTRAL_STYLE, RealChange, StyleRecord, default_folder,
                                          fitting_form, rank_of_style, read_real_styles, real_change, split,
                                          style_change_cosine)
from motions_training.style_library import REAL_STYLES

log = logging.getLogger(__name__)

__all__ = ["SCORED_STYLES", "NEUTRAL_PROMPTS", "NEUTRAL_SD", "COSINE_PASS", "GATES", "SECTION_TITLE", "RESULTS_KEY",
           "BundleSpec", "SectionConfig", "parse_bundle_arg", "measure_real_styles", "section_markdown",
           "merge_section", "write_section"]

#: The non-normal real styles, scored against their real change.
SCORED_STYLES: tuple[str, ...] = tuple(s for s in sorted(REAL_STYLES) if s != NEUTRAL_STYLE)
#: The neutral prompts: a training phrase of normal and a held-out paraphrase of it.
NEUTRAL_PROMPTS: tuple[str, ...] = ("walking normally", REAL_STYLES[NEUTRAL_STYLE].held_out_labels[0])
#: A neutral prompt passes when every trait stays within this many ``scale`` units of the source.
NEUTRAL_SD = 0.5
#: A style's change "agrees" with the real one at this cosine or more.
COSINE_PASS = 0.6
#: Gate -> (what it counts, the share of the count it needs): 5 of 6 styles at cosine >=
#: ``COSINE_PASS``, 4 of 6 ranked first (text and motion separately), 70 % of the held-out takes
#: retrieved, 6 of 7 styles retrieved from their held-out paraphrases, both neutral prompts.
GATES: dict[str, tuple[str, float]] = {
    "text_cosine": (f"styles with text cosine >= {COSINE_PASS}", 5 / 6),
    "text_rank1": ("styles ranked 1 by text", 4 / 6),
    "motion_cosine": (f"styles with motion cosine >= {COSINE_PASS}", 5 / 6),
    "motion_rank1": ("styles ranked 1 by motion", 4 / 6),
    "motion_retrieval": ("held-out takes retrieving their style", 0.7),
    "text_retrieval": ("styles retrieved by all their held-out paraphrases", 6 / 7),
    "neutral": (f"neutral prompts within {NEUTRAL_SD} SD of the source", 1.0),
}
SECTION_TITLE = "## Real styles"
RESULTS_KEY = "real_style"
#: The content whose real change the outputs are compared with (the bundles' sources walk).
CONTENT = "walk"


class RealStyleSectionError(MotionsError):
    """A bundle argument, a character file or the section's inputs are wrong."""


@dataclass(frozen=True)
class BundleSpec:
    """A bundle directory and the character file it is sampled on (its training clip's file).

    ``engine``: "diffusion" samples the bundle's denoiser; "matching" makes the clips with the
    runtime's training-free engine (``matching.matching_motions``: GenMM variations of the
    bundle's training clip restyled in the character's body parts), the style being the
    top-1 style the prompt reaches in the bundle's bank and its profile the fitted real
    profile for a real style (``real_styles.real_profiles``), else the operator's;
    "matching-init" samples the denoiser from matching-engine variations of the training
    clip noised to ``stylizer.INIT_STRENGTH`` (``stylize --init matching``)."""

    path: Path
    character: Path
    engine: str = "diffusion"


@dataclass(frozen=True)
class SectionConfig:
    """What the section samples.

    Attributes:
        seeds: variations per prompt (one batch, seed 0).
        styles: the non-normal styles scored (default all six; ranks are always among all six).
        frames: output length in frames (None: the bundle's default, 2 x its training clip).
        steps: sampler steps (None: the manifest's ``sampler_defaults``).
        plant_feet: finish clips with planted feet, as ``motions-runtime stylize`` does.
        retrieval_contents: contents of the held-out takes used as retrieval prompts (None: all).
        sheets: write the contact sheets.
        motion_traits: how the matching engine reads motion prompts
            (``matching.MOTION_TRAITS``; "transfer", stylize's default, or "nearest").
    """

    seeds: int = 8   # with 4, a neutral prompt's mean cadence has a standard error of 0.3 SD (docs/training.md)
    styles: tuple[str, ...] = SCORED_STYLES
    frames: int | None = None
    steps: int | None = None
    plant_feet: bool = True
    retrieval_contents: tuple[str, ...] | None = None
    sheets: bool = True
    motion_traits: str = "transfer"

    def __post_init__(self) -> None:
        from motions_runtime.matching import MOTION_TRAITS

        if self.motion_traits not in MOTION_TRAITS:
            raise RealStyleSectionError(f"motion_traits must be one of {list(MOTION_TRAITS)}, got {self.motion_traits!r}")
        bad = [s for s in self.styles if s not in SCORED_STYLES]
        if bad or not self.styles:
            raise RealStyleSectionError(f"styles must be some of {list(SCORED_STYLES)}, got {list(self.styles)}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise RealStyleSectionError(f"seeds must be an integer >= 1, got {self.seeds!r}")


def parse_bundle_arg(arg: str, engine: str = "diffusion") -> BundleSpec:
    """``DIR[:CHARACTER_FILE]`` -> ``BundleSpec``; without a character file, the manifest's
    ``character.source_file`` found under the sample data's ``characters`` folder.

    Raises:
        RealStyleSectionError: no such directory or character file (naming it).
    """
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.paths import data_dir

    head, sep, tail = str(arg).partition(":")
    if sep and not Path(head).is_dir() and Path(arg).is_dir():   # a directory whose name holds ':'
        head, tail = arg, ""
    path = Path(head)
    if not path.is_dir():
        raise RealStyleSectionError(f"{path}: no such bundle directory (--bundle DIR[:CHARACTER_FILE])")
    if tail:
        char = Path(tail)
    else:
        m = load_bundle_manifest(path)
        name = str(m.character.get("source_file") or "")
        hits = sorted((data_dir() / "characters").rglob(name)) if name else []
        if not hits:
            raise RealStyleSectionError(f"{path / 'manifest.json'}: character.source_file {name!r} is not under "
                                        f"{data_dir() / 'characters'}; name it (--bundle {path}:CHARACTER_FILE)")
        char = hits[0]
    if not char.is_file():
        raise RealStyleSectionError(f"{char}: character file not found (--bundle {path}:CHARACTER_FILE)")
    if engine not in ENGINES:
        raise RealStyleSectionError(f"engine must be one of {ENGINES}, got {engine!r}")
    return BundleSpec(path, char, engine)


#: how a bundle's clips are made (``BundleSpec.engine``)
ENGINES = ("diffusion", "matching", "matching-init")


# --------------------------------------------------------------------------- sampling
class _Sampler:
    """One bundle loaded once: its prompt encoder, denoiser and settings (module docstring)."""

    def __init__(self, spec: BundleSpec, cfg: SectionConfig) -> None:
        from motions_runtime.bundle import verify_bundle
        from motions_runtime.formats import load_motion
        from motions_runtime.formats.gltf import read_gltf
        from motions_runtime.onnx_session import Graph
        from motions_runtime.stylize import find_bundle, resolve_settings

        character = read_gltf(spec.character)
        find_bundle(character.skeleton, spec.character.name, dirs=[spec.path])   # StylizeError: no fit
        self.manifest = m = verify_bundle(spec.path)
        self.settings = resolve_settings(m, frames=cfg.frames, variations=cfg.seeds, seed=0, alpha=None,
                                         steps=cfg.steps, sampler=None, eta=None, in_place=False)
        self.encoder = PromptEncoder(m)
        self.denoiser = Graph.from_manifest_entry(m.path, m.graphs["denoiser"])
        bundle_sk = m.build_skeleton()
        self.skeleton = character.skeleton if character.skeleton.names == bundle_sk.names else bundle_sk
        anim = m.character.get("animation")
        self.source = load_motion(spec.character, anim).resample(float(m.fps)).replace(name=f"{m.name} source")
        self.plant = cfg.plant_feet
        self.engine = spec.engine
        self._codes: dict[Prompt, StyleCode] = {}

    def code(self, prompt: Prompt) -> StyleCode:
        if prompt not in self._codes:
            self._codes[prompt] = self.encoder.encode(prompt)
        return self._codes[prompt]

    def sample(self, prompt: Prompt) -> list[Motion]:
        """``settings.variations`` finished clips of ``prompt`` (what ``stylize`` returns)."""
        from motions_runtime.footplant import RootMotion, finish_clip
        from motions_runtime.stylize import default_name, sample_motions

        base = default_name(prompt)
        init, strength = None, 1.0
        if self.engine == "matching-init":
            from motions_runtime.stylizer import INIT_STRENGTH, matching_init

            init = matching_init(self.manifest, self.source, self.skeleton, self.settings.frames,
                                 self.settings.variations, self.settings.seed)
            strength = INIT_STRENGTH
        clips = sample_motions(self.manifest, self.denoiser, self.code(prompt), self.skeleton, self.settings,
                               names=[f"{base}_{i}" for i in range(self.settings.variations)], init=init,
                               strength=strength)
        return [finish_clip(c, plant=self.plant, root_motion=RootMotion.KEEP) for c in clips]


class _MatchingSampler(_Sampler):
    """The matching engine beside a bundle: the bundle's prompt encoder and training clip,
    clips by ``matching.matching_motions`` (``BundleSpec.engine``)."""

    def __init__(self, spec: BundleSpec, cfg: SectionConfig) -> None:
        super().__init__(spec, cfg)
        from motions_runtime.char_styles import PROFILES
        from motions_training.real_styles import real_profiles

        self.profiles = dict(PROFILES)
        if any(x in REAL_STYLES for x in self.encoder.bank.styles):
            self.profiles.update(real_profiles())
        self.frames = cfg.frames or 2 * int(self.manifest.character.get("source_frames") or self.source.num_frames)
        self.motion_traits, self.spec_path, self._carried_cache = cfg.motion_traits, spec.path, {}

    def _carried(self, prompt: Prompt, code: StyleCode):
        """``matching.MatchingStyle`` of a motion prompt's carried traits (``stylize
        --motion-traits transfer``, cached per prompt), or None (a text prompt, no trait
        table, a quadruped, or ``SectionConfig.motion_traits == "nearest"``)."""
        from motions_runtime.matching import transfer_style

        if self.motion_traits != "transfer" or prompt.kind is not PromptKind.MOTION or code.traits is None:
            return None
        if prompt not in self._carried_cache:
            self._carried_cache[prompt] = transfer_style(code, self.encoder.bank.traits, self.source, self.spec_path)
        return self._carried_cache[prompt]

    def sample(self, prompt: Prompt) -> list[Motion]:
        from motions_runtime.footplant import RootMotion, finish_clip
        from motions_runtime.matching import matching_motions
        from motions_runtime.stylize import default_name

        code = self.code(prompt)
        style = code.report.styles[0][0] if code.report is not None and code.report.styles else NEUTRAL_STYLE
        profile = self.profiles.get(style)
        carried = self._carried(prompt, code)
        if carried is not None:                             # a motion prompt's own traits (stylize's default)
            style, profile, intensity = carried.style, carried.profile, 1.0
        elif style == NEUTRAL_STYLE or profile is None:     # normal (the source's own style) or no profile
            style, profile, intensity = "neutral", None, 0.0
        else:
            intensity = 1.0
        base = default_name(prompt)
        clips = matching_motions(self.source, style, frames=self.frames, variations=self.settings.variations,
                                 seed=0, intensity=intensity, names=[f"{base}_{i}" for i in range(self.settings.variations)],
                                 fps=float(self.manifest.fps), profile=profile)
        return [finish_clip(c, plant=self.plant, root_motion=RootMotion.KEEP) for c in clips]


# --------------------------------------------------------------------------- scoring
def _shown(p: str | os.PathLike) -> str:
    """``p`` relative to the project root when it lies beside it (``../shared/...``), else as given."""
    from motions_runtime.paths import project_root

    rel = os.path.relpath(Path(p).resolve(), project_root().resolve())
    return str(p) if rel.startswith(os.path.join(os.pardir, os.pardir)) else rel


def _sd(v: np.ndarray, scale: np.ndarray) -> dict[str, float]:
    return {k: round(float(x), 4) for k, x in zip(TRAIT_NAMES, np.asarray(v) / scale)}


def _score(deltas: list[np.ndarray], style: str, real: RealChange) -> dict:
    ours = np.mean(deltas, axis=0)
    return {"cosine": round(style_change_cosine(ours, real.change[style], real.scale), 4),
            "rank": rank_of_style(ours, real.change, real.scale, style), "ours_sd": _sd(ours, real.scale),
            "clips": len(deltas)}


def _scored_styles(s: _Sampler, prompts: dict[str, list[tuple[str, Prompt]]], real: RealChange, base: np.ndarray,
                   tick: Callable[[], None], keep: dict[str, Motion] | None = None) -> dict[str, dict]:
    """Per style: pooled score over its prompts (and each prompt's own score)."""
    out = {}
    for style, plist in prompts.items():
        pooled, per = [], {}
        for label, prompt in plist:
            clips = s.sample(prompt)
            d = [traits(c).vector() - base for c in clips]
            pooled += d
            per[label] = {k: v for k, v in _score(d, style, real).items() if k in ("cosine", "rank")}
            if keep is not None and style not in keep:
                keep[style] = clips[0]
            tick()
        out[style] = {"prompts": [lb for lb, _ in plist], **_score(pooled, style, real), "per_prompt": per}
    return out


def _accepted(style: str, real_bank: bool) -> set[str]:
    """The bank styles that count as ``style`` (module docstring, "retrieval")."""
    if real_bank:
        return {style}
    return {style} | {x for x in (REAL_STYLES[style].replaces, NEAREST_PROFILE.get(style)) if x}


def _top(code: StyleCode, real_bank: bool) -> str | None:
    """The heaviest style of the code's lookup report (only real styles when the bank has them)."""
    if code.report is None:
        return None
    for name, _ in code.report.styles:
        if not real_bank or name in REAL_STYLES:
            return name
    return None


def _retrieval(s: _Sampler, held: Sequence[StyleRecord], styles: Sequence[str], real_bank: bool,
               tick: Callable[[], None]) -> dict:
    takes = []
    for r in held:
        code = s.code(Prompt.motion(r.path))
        top = _top(code, real_bank)
        takes.append({"file": r.path.name, "content": r.content, "style": r.style, "reached": top,
                      "hit": top in _accepted(r.style, real_bank),
                      "match": None if code.report is None else round(code.report.match, 4)})
        tick()
    phrases, by_style = [], {}
    for style in styles:
        for text in REAL_STYLES[style].held_out_labels:
            top = _top(s.code(Prompt.text(text)), real_bank)
            phrases.append({"text": text, "style": style, "reached": top, "hit": top in _accepted(style, real_bank)})
        by_style[style] = all(p["hit"] for p in phrases if p["style"] == style)
    hits = sum(t["hit"] for t in takes)
    return {"motion": {"hits": hits, "total": len(takes), "share": round(hits / max(len(takes), 1), 4),
                       "takes": takes},
            "text": {"styles_hit": sum(by_style.values()), "styles": len(by_style), "by_style": by_style,
                     "phrases_hit": sum(p["hit"] for p in phrases), "phrases": len(phrases), "detail": phrases}}


def _gate(count: int, total: int, share: float) -> dict:
    need = math.ceil(share * total - 1e-9)
    return {"value": count, "of": total, "need": need, "pass": bool(total and count >= need)}


def _gates(b: dict) -> dict[str, dict]:
    t, m = b["text"], b["motion"]
    mr, tr = b["retrieval"]["motion"], b["retrieval"]["text"]
    return {"text_cosine": _gate(sum(v["cosine"] >= COSINE_PASS for v in t.values()), len(t), GATES["text_cosine"][1]),
            "text_rank1": _gate(sum(v["rank"] == 1 for v in t.values()), len(t), GATES["text_rank1"][1]),
            "motion_cosine": _gate(sum(v["cosine"] >= COSINE_PASS for v in m.values()), len(m),
                                   GATES["motion_cosine"][1]),
            "motion_rank1": _gate(sum(v["rank"] == 1 for v in m.values()), len(m), GATES["motion_rank1"][1]),
            "motion_retrieval": _gate(mr["hits"], mr["total"], GATES["motion_retrieval"][1]),
            "text_retrieval": _gate(tr["styles_hit"], tr["styles"], GATES["text_retrieval"][1]),
            "neutral": _gate(sum(v["within"] for v in b["neutral"].values()), len(b["neutral"]), GATES["neutral"][1])}


def _measure_bundle(spec: BundleSpec, cfg: SectionConfig, records: Sequence[StyleRecord], real: RealChange,
                    docs: Path | None, tick: Callable[[], None]) -> dict:
    from motions_training.evaluation.real_style import real_vs_ours_sheet

    t0 = time.perf_counter()
    s = (_MatchingSampler if spec.engine == "matching" else _Sampler)(spec, cfg)
    m = s.manifest
    real_bank = any(x in REAL_STYLES and x != NEUTRAL_STYLE for x in s.encoder.bank.styles)
    base = traits(s.source).vector()
    held = split(records)[1]
    held_walk = {st: [r for r in held if r.content == CONTENT and r.style == st] for st in cfg.styles}
    text_prompts = {st: [(p, Prompt.text(p)) for p in (REAL_STYLES[st].labels[0], *REAL_STYLES[st].held_out_labels)]
                    for st in cfg.styles}
    motion_prompts = {st: [(r.path.name, Prompt.motion(r.path)) for r in held_walk[st]] for st in cfg.styles}
    first: dict[str, Motion] = {}
    text = _scored_styles(s, text_prompts, real, base, tick, keep=first)
    motion = _scored_styles(s, motion_prompts, real, base, tick)
    neutral = {}
    for p in NEUTRAL_PROMPTS:
        mean = np.mean([traits(c).vector() for c in s.sample(Prompt.text(p))], axis=0)
        sd = np.abs(mean - base) / real.scale
        neutral[p] = {"max_sd": round(float(sd.max()), 4), "worst": TRAIT_NAMES[int(sd.argmax())],
                      "within": bool(sd.max() <= NEUTRAL_SD), "delta_sd": _sd(mean - base, real.scale)}
        tick()
    wanted = set(cfg.styles) | {NEUTRAL_STYLE}
    ret_takes = [r for r in held if r.style in wanted
                 and (cfg.retrieval_contents is None or r.content in cfg.retrieval_contents)]
    retrieval = _retrieval(s, ret_takes, [st for st in sorted(REAL_STYLES) if st in wanted], real_bank, tick)
    sheets = {}
    if cfg.sheets and docs is not None:
        for st in cfg.styles:
            if not held_walk[st]:
                continue
            ours = first[st]
            take = held_walk[st][0].motion
            n = min(take.num_frames, int(round(ours.num_frames / ours.fps * take.fps)))
            mid = (take.num_frames - n) // 2
            # fitting_form folds Bandai-Namco's static joint_Root into the pelvis (same world positions)
            real_take = fitting_form(take.slice(mid, mid + n)).replace(name=f"{held_walk[st][0].path.stem} (real)")
            png = docs / f"real-style-{m.name}{'-' + spec.engine if spec.engine != 'diffusion' else ''}-{st}.png"
            real_vs_ours_sheet(real_take, ours.replace(name=f"{m.name}: {REAL_STYLES[st].labels[0]!r}"), png,
                               source=s.source, labels=("real", "ours", "source"))
            sheets[st] = png.name
    b = {"path": _shown(spec.path), "character": _shown(spec.character), "animation": m.character.get("animation"),
         "bundle_id": m.sha256, "license": m.character.get("license"),
         "bank": "real styles" if real_bank else "operators", "bank_styles": sorted(set(s.encoder.bank.styles)),
         "engine": spec.engine,
         "settings": {"frames": s.settings.frames, "seeds": s.settings.variations, "seed": s.settings.seed,
                      "sampler": s.settings.sampler.value, "steps": s.settings.steps, "alpha": s.settings.alpha,
                      "plant_feet": cfg.plant_feet},
         "source_traits": dict(zip(TRAIT_NAMES, (round(float(x), 5) for x in base))),
         "text": text, "motion": motion, "neutral": neutral, "retrieval": retrieval, "sheets": sheets}
    b["gates"] = _gates(b)
    b["seconds"] = round(time.perf_counter() - t0, 1)
    return b


def measure_real_styles(bundles: Sequence[BundleSpec], cfg: SectionConfig = SectionConfig(), *,
                        folder: str | os.PathLike | None = None, docs: str | os.PathLike | None = None,
                        progress: Callable[[int, int], None] | None = None) -> dict:
    """The section for each bundle (module docstring): ``results.json``'s ``real_style``
    value, without its header fields (``write_section`` adds them).

    Args:
        bundles: the bundles and their character files (``parse_bundle_arg``).
        cfg: what is sampled.
        folder: the Bandai-Namco folder (default ``real_styles.default_folder()``).
        docs: where the contact sheets go (None: no sheets).
        progress: ``progress(done, total)`` after every prompt.

    Returns:
        ``{"data": ..., "config": ..., "real_change_sd": style -> trait -> change in units of
        scale, "scale": trait -> scale, "bundles": bundle name -> result}``; a bundle's result
        has ``text`` / ``motion`` (style -> cosine, rank 1..6, ours_sd, per_prompt),
        ``neutral`` (prompt -> max_sd, within), ``retrieval``, ``sheets`` and ``gates``
        (gate -> value, of, need, pass).

    Raises:
        MotionsError subclasses: no bundle, a missing Bandai folder, a bad bundle or
        character (naming the file), a prompt that cannot be encoded.
    """
    if not bundles:
        raise RealStyleSectionError("measure_real_styles needs at least one bundle")
    folder = Path(default_folder() if folder is None else folder)
    wanted = set(cfg.styles) | {NEUTRAL_STYLE}
    # every walk take (scale is over all styles' takes) and the wanted styles' held-out takes of other contents
    contents = None if cfg.retrieval_contents is None else {CONTENT, *cfg.retrieval_contents}
    records = [r for r in read_real_styles(folder, contents=contents)
               if r.content == CONTENT or r.style in wanted]
    real = real_change(records, CONTENT)
    missing = [st for st in SCORED_STYLES if st not in real.change]
    if missing:
        raise FormatError(folder, f"no held-out {CONTENT} take of {missing}")
    held = split(records)[1]
    n_ret = sum(r.style in wanted and (cfg.retrieval_contents is None or r.content in cfg.retrieval_contents)
                for r in held)
    per_bundle = 3 * len(cfg.styles) + sum(r.content == CONTENT and r.style in cfg.styles for r in held) \
        + len(NEUTRAL_PROMPTS) + n_ret
    total, done = per_bundle * len(bundles), [0]

    def tick() -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0], total)

    ddir = None if docs is None else Path(docs)
    out: dict[str, dict] = {}
    for spec in bundles:
        b = _measure_bundle(spec, cfg, records, real, ddir, tick)
        tag = f" ({spec.engine})" if spec.engine != "diffusion" else ""
        name = Path(spec.path).name + tag
        out[name if name not in out else str(spec.path) + tag] = b
        log.info("%s: %s", spec.path, {k: v["pass"] for k, v in b["gates"].items()})
    return {"data": {"folder": _shown(folder), "license": "CC BY-NC 4.0", "content": CONTENT,
                     "held_out_takes": dict(real.takes), "takes": sum(r.content == CONTENT for r in records)},
            "config": {**dataclasses.asdict(cfg), "neutral_prompts": list(NEUTRAL_PROMPTS), "neutral_sd": NEUTRAL_SD,
                       "cosine_pass": COSINE_PASS},
            "scale": dict(zip(TRAIT_NAMES, (round(float(x), 5) for x in real.scale))),
            "real_change_sd": {st: _sd(v, real.scale) for st, v in real.change.items()},
            "bundles": out}


# --------------------------------------------------------------------------- report
def _yes(p: bool) -> str:
    return "pass" if p else "**fail**"


def _motion_traits_note(how: str) -> str:
    if how == "transfer":
        return ("each take carries its own measured traits, a profile fitted on the training clip to the take's "
                "traits minus the normal takes' (`--motion-traits transfer`, stylize's default; where the bank has "
                "a trait table and the character is a biped)")
    return "the profile of the style the take's lookup reached (`--motion-traits nearest`)"


def section_markdown(res: dict) -> str:
    """The ``## Real styles`` section of ``results.md`` from ``res`` (``results.json``'s
    ``real_style``, header fields included)."""
    mach = res.get("machine", {})
    L = [SECTION_TITLE, "",
         "Does our output move the way real people move a style? Produced by:", "", "```", res.get("command", ""),
         "```", "",
         f"Run on {res.get('date', '')}; machine: {mach.get('cpus', '?')} CPU cores, load average "
         f"{mach.get('load_before', float('nan')):.2f} at the start and {mach.get('load_after', float('nan')):.2f} at "
         f"the end (other work shared the cores); wall time {res.get('seconds', 0) / 60:.1f} min.", "",
         f"The truth is Bandai-Namco-Research-Motiondataset-2 (`{res['data']['folder']}`, "
         f"{res['data']['license']}): a style's real change is the mean of its held-out {res['data']['content']} "
         f"takes' traits (`runtime/style_traits.py`) minus the normal takes', in units of the per-trait standard "
         f"deviation over all {res['data']['takes']} {res['data']['content']} takes (SD). Ours is the mean over "
         f"prompts and seeds of traits(output) − traits(source), the source being the bundle's training clip; a "
         f"style scores the cosine of ours with its real change and the rank of that cosine among the six styles' "
         f"(1 = nearest the right style). Text prompts: the style's first training phrase and its held-out "
         f"paraphrases; motion prompts: its held-out walk takes as `--style-motion` reads them (the matching rows: "
         f"{_motion_traits_note(res['config'].get('motion_traits', 'nearest'))}). Retrieval: is a "
         f"held-out take's (or paraphrase's) style the top-1 style of the prompt's lookup report (only the real "
         f"styles are read from a bank that has them; an operator bank hits on the operator the real style "
         f"replaces or stands nearest to: elderly→old, exhausted→sad, active→energetic, youthful→bouncy, "
         f"normal→neutral). Sampled through the runtime with each bundle's sampler defaults; "
         f"`training/evaluation/real_style_section.py` says how.", "",
         "| bundle | bank | license | text cosine ≥ 0.6 | text rank 1 | motion cosine ≥ 0.6 | motion rank 1 | "
         "motion retrieval | text retrieval | neutral within 0.5 SD |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    order = list(GATES)
    for name, b in res["bundles"].items():
        g = b["gates"]
        cells = [f"{g[k]['value']}/{g[k]['of']} ({_yes(g[k]['pass'])})" for k in order]
        L.append(f"| {name} | {b['bank']} | {b.get('license') or 'not named (permissive)'} | " + " | ".join(cells) + " |")
    L += ["", f"Gates, per bundle (`GATES`): {COSINE_PASS} cosine or more for 5 of 6 styles and rank 1 for 4 of 6, "
          f"text and motion prompts separately; 70 % of the held-out takes retrieve their style; 6 of 7 styles are "
          f"retrieved by all their held-out paraphrases; both neutral prompts keep every trait within {NEUTRAL_SD} SD "
          f"of the source.", ""]
    for name, b in res["bundles"].items():
        st = b["settings"]
        L += [f"### {name} ({b['bank']} bank)", "",
              f"`{b['character']}` ({b['animation']}); {st['seeds']} seeds per prompt, {st['frames']} frames, "
              f"{st['sampler']} {st['steps']} steps, α = {st['alpha']:g}, feet planted: {st['plant_feet']}; "
              f"{b['seconds'] / 60:.1f} min.", "",
              "| style | text cosine | text rank | motion cosine | motion rank | real change (SD) | ours, text (SD) |",
              "|---|---|---|---|---|---|---|"]
        for style, t in b["text"].items():
            mo = b["motion"].get(style, {})
            real = res["real_change_sd"][style]
            top = sorted(real, key=lambda k: -abs(real[k]))[:3]
            L.append(f"| {style} | {t['cosine']:.2f} | {t['rank']} | "
                     f"{mo.get('cosine', float('nan')):.2f} | {mo.get('rank', '–')} | "
                     + ", ".join(f"{k} {real[k]:+.1f}" for k in top) + " | "
                     + ", ".join(f"{k} {t['ours_sd'][k]:+.1f}" for k in top) + " |")
        missed = [f"{p!r} ({style}) {v['cosine']:.2f}/{v['rank']}" for style, t in b["text"].items()
                  for p, v in t["per_prompt"].items() if v["rank"] != 1]
        L += ["", "Text prompts not ranked first (cosine / rank; every prompt is in results.json): "
              + ("; ".join(missed) if missed else "none") + ".", ""]
        L += ["Neutral: " + "; ".join(f"{p!r} largest change {v['max_sd']:.2f} SD ({v['worst']}, "
                                      f"{'within' if v['within'] else 'outside'})" for p, v in b["neutral"].items())
              + ".", ""]
        mr, tr = b["retrieval"]["motion"], b["retrieval"]["text"]
        contents = sorted({t["content"] for t in mr["takes"]})
        missing = sorted({t["style"] for t in mr["takes"] if not t["hit"]})
        L += [f"Retrieval: {mr['hits']} of {mr['total']} held-out takes reach their style (top-1 style of the "
              f"lookup report per take" + ("; the styles with a miss, what each take reached, – none):" if missing
                                           else ")."), ""]
        if missing:
            L += ["| style | hits | " + " | ".join(contents) + " |", "|---|---|" + "---|" * len(contents)]
            for style in missing:
                mine = [t for t in mr["takes"] if t["style"] == style]
                cells = [", ".join(str(t["reached"] or "–") for t in mine if t["content"] == c) for c in contents]
                L.append(f"| {style} | {sum(t['hit'] for t in mine)}/{len(mine)} | " + " | ".join(cells) + " |")
            L.append("")
        wrong = [d for d in tr["detail"] if not d["hit"]]
        L += [f"Held-out paraphrases: {tr['phrases_hit']} of {tr['phrases']} reach their style; the others: "
              + ("; ".join(f"{d['text']!r} → {d['reached'] or '–'}" for d in wrong) if wrong else "none") + ".", ""]
        for style, png in b["sheets"].items():
            L += [f"{style}: ![{name} {style}]({png})", ""]
    return "\n".join(L).rstrip() + "\n"


def merge_section(md: str, section: str) -> str:
    """``md`` with its ``## Real styles`` section (to the next ``## `` heading or the end)
    replaced by ``section``, or ``section`` appended when there is none."""
    lines = md.splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.strip() == SECTION_TITLE), None)
    new = section.rstrip("\n").splitlines()
    if start is None:
        return "\n".join(lines + ([""] if lines and lines[-1].strip() else []) + new) + "\n"
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    tail = lines[end:]
    return "\n".join(lines[:start] + new + ([""] + tail if tail else [])) + "\n"


def write_section(res: dict, docs: str | os.PathLike, *, command: str, started: float | None = None,
                  load_before: float | None = None, stem: str = "results") -> tuple[Path, Path]:
    """Merge ``res`` (``measure_real_styles``) into ``docs/<stem>.json`` (key ``real_style``;
    every other key kept) and ``docs/<stem>.md`` (``merge_section``), atomically; the
    header fields (command, date, machine load, seconds) are added to ``res``. Returns the
    (md, json) paths.

    Raises:
        FormatError: an existing ``<stem>.json`` that is not a JSON object (naming it).
    """
    from motions_runtime.errors import read_json_file
    from motions_runtime.fileio import atomic_write_text

    docs = Path(docs)
    docs.mkdir(parents=True, exist_ok=True)
    jpath, mpath = docs / f"{stem}.json", docs / f"{stem}.md"
    doc = read_json_file(jpath, "evaluation results") if jpath.exists() else {}
    if not isinstance(doc, dict):
        raise FormatError(jpath, "not a JSON object (the evaluation's results)")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    res = {"command": command, "date": datetime.date.today().isoformat(),
           "machine": {"cpus": os.cpu_count(), "load_before": round(load if load_before is None else load_before, 2),
                       "load_after": round(load, 2)},
           "seconds": round(time.perf_counter() - started, 1) if started is not None else 0.0, **res}
    doc[RESULTS_KEY] = res
    md = mpath.read_text(encoding="utf-8") if mpath.exists() else ""
    atomic_write_text(jpath, json.dumps(doc, indent=1) + "\n")
    atomic_write_text(mpath, merge_section(md, section_markdown(res)))
    return mpath, jpath
