"""Does style show on a species nobody tuned on? A probe of bundles through the runtime,
with contact sheets to look at.

    python benchmarks/species_styles.py --bundle models/bundles/horse-walk --bundle ... --seeds 4
        [--character FILE ...] [--prompt TEXT ...] [--json benchmarks/results/species_styles.json]
        [--sheets docs/species-{name}.png]

Everything is sampled the way a user samples: ``motions_runtime.stylize.stylize`` on the
bundle and its character file (the manifest's ``character.source_file``, found under the
shipped sample data unless ``--character`` names it), with the bundle's default sampler
settings and α, clips of 2× the source length, feet planted. Text prompts go through the
runtime's text encoder and style bank (``prompt_encoding``). The default prompts are
unseen paraphrases: a prompt that is a training phrase (the bundle's style-bank phrases,
``style_ops.STYLES`` / ``style_library.REAL_STYLES`` labels and held-out labels) is refused.

Every prompt is sampled with the same seed, so clip i of one prompt starts from the same
noise x_T as clip i of every other: what differs between them is the prompt alone.

Per bundle:

- per pair of prompts, the phase-blind posture separation (``probe.style_separation(...,
  distance="posture")`` over the two prompts: the mean angle between the per-joint mean
  poses of clip i of one and clip i of the other, over the same between the clips of one
  prompt), and the same over all prompts;
- per prompt: the styles its text reached in the bank (``StyleCode.report``) and the match
  strength; the tempo, the main cycle (``char_styles.gait_period``) of each clip over the
  source's (measured on the source looped to the clip's length, so a one-cycle source shows
  its cycle), averaged over the clips where a cycle stands out (how many did is given); the
  bounce, the standard deviation of the root's world height over the character length
  (``features.character_length``), and over the source's where the source's root moves up
  and down (at least :data:`BOUNCE_FLOOR`; the Wuson's and the horse's walks hold joint 0 at
  one height, so theirs is no ratio);
- a contact sheet (``render.contact_sheet_image``, the drawing of ``motions-runtime
  preview``): the source looped to the clip length, then the first clip of every prompt,
  drawn with the character's skinned mesh where the file has one.

numpy and the runtime only; the training modules used (``probe``, ``char_styles``,
``style_ops``, ``style_library``) import no torch.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import sys
import time
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Sequence

import numpy as np

from motions_runtime import diffusion as dif
from motions_runtime import paths
from motions_runtime.bundle import Manifest, load_bundle_manifest
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.features import character_length
from motions_runtime.fileio import atomic_path, atomic_write_text
from motions_runtime.formats import load_motion
from motions_runtime.motion import Motion
from motions_runtime.prompt_encoding import Prompt, StyleCode
from motions_runtime.stylize import resolve_settings, stylize
from motions_training import probe as pr
from motions_training.char_styles import gait_period
from motions_training.style_library import REAL_STYLES
from motions_training.style_ops import STYLES

log = logging.getLogger(__name__)

#: Unseen paraphrases of four styles the bank holds (old, exhausted / sad, youthful / bouncy,
#: proud); none is a training or held-out phrase (:func:`check_unseen`).
PROMPTS = ("a frail old grandmother shuffling along", "dead tired after a marathon",
           "a bouncy little kid skipping about", "strutting like a proud champion")

RESULT_FORMAT = "motions-species-styles/1"

#: a source root bounce (character lengths) below this is "does not bob": no bounce ratio
BOUNCE_FLOOR = 5e-4


class SpeciesStylesError(MotionsError):
    """A probe that cannot be run: a prompt that is a training phrase, too few prompts or
    seeds, a character file that cannot be found."""


# --------------------------------------------------------------------------- prompts
def _norm_phrase(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", " ", text.lower()).strip()


def known_phrases(manifest: Manifest) -> set[str]:
    """Every phrase a bundle's model saw or is checked with, normalised (lower case, runs
    of other characters as one space): the bundle's style-bank phrases, and the labels and
    held-out labels of ``style_ops.STYLES`` and ``style_library.REAL_STYLES``."""
    out: set[str] = set()
    for phrases in (manifest.style_bank.get("phrases") or {}).values():
        out.update(phrases)
    for op in STYLES.values():
        out.update(op.labels + op.held_out_labels)
    for st in REAL_STYLES.values():
        out.update(st.labels + st.held_out_labels)
    return {_norm_phrase(p) for p in out}


def check_unseen(prompts: Sequence[str], manifest: Manifest) -> None:
    """SpeciesStylesError naming the bundle and the prompt when a prompt is a known phrase
    (:func:`known_phrases`), or when fewer than two distinct prompts are given."""
    if len({_norm_phrase(p) for p in prompts}) < 2:
        raise SpeciesStylesError(f"{manifest.path}: need at least two different prompts, got {list(prompts)}")
    known = known_phrases(manifest)
    for p in prompts:
        if _norm_phrase(p) in known:
            raise SpeciesStylesError(f"{manifest.path}: prompt {p!r} is a training or held-out phrase; "
                                     f"write an unseen paraphrase")


# --------------------------------------------------------------------------- inputs
def find_character(manifest: Manifest, data_dirs: Sequence[Path] | None = None) -> Path:
    """The bundle's character file: ``character.source_file`` searched (by file name) in
    ``data_dirs`` (default: the shipped sample data, ``paths.data_dirs()``), first match
    in sorted order."""
    name = Path(str(manifest.character.get("source_file", ""))).name
    if not name:
        raise SpeciesStylesError(f"{manifest.path / 'manifest.json'}: character.source_file is empty; pass --character")
    dirs = list(paths.data_dirs() if data_dirs is None else data_dirs)
    for d in dirs:
        hits = sorted(Path(d).rglob(name))
        if hits:
            return hits[0]
    raise SpeciesStylesError(f"{manifest.path / 'manifest.json'}: character file {name!r} not found in "
                             f"{', '.join(map(str, dirs)) or 'no data folder'}; pass --character")


def source_clip(manifest: Manifest, character: Path) -> Motion:
    """The bundle's training clip: the manifest's ``character.animation`` of ``character``
    at the bundle's fps (F = ``character.source_frames``, within a frame)."""
    src = load_motion(character, animation=manifest.character.get("animation")).resample(float(manifest.fps))
    want = int(manifest.character["source_frames"])
    if abs(src.num_frames - want) > 1:
        raise SpeciesStylesError(f"{character}: animation {manifest.character.get('animation')!r} has "
                                 f"{src.num_frames} frames at {float(manifest.fps):g} fps, the bundle was trained "
                                 f"on {want}: not the bundle's character file?")
    return src


def looped(motion: Motion, frames: int) -> Motion:
    """The clip played on a loop for ``frames`` frames: rotations and joint translations
    repeat; each repetition's root starts where the last one would have gone on to
    (the horizontal step of the clip's net travel plus one frame), its height repeats."""
    n = motion.num_frames
    idx, rep = np.arange(frames) % n, np.arange(frames) // n          # (frames,) each
    root = np.asarray(motion.root_pos, np.float64)                      # (n, 3)
    step = (root[-1] - root[0] + (root[-1] - root[-2] if n > 1 else 0.0)) * np.array([1.0, 0.0, 1.0])
    jp = None if motion.joint_pos is None else np.asarray(motion.joint_pos)[idx]
    return motion.replace(local_rot=np.asarray(motion.local_rot)[idx], root_pos=root[idx] + rep[:, None] * step,
                          joint_pos=jp)


# --------------------------------------------------------------------------- figures
def root_bounce(motion: Motion) -> float:
    """Standard deviation of the root's (joint 0's) world height over the clip, in
    character lengths (``features.character_length``)."""
    y = motion.positions()[:, 0, 1]  # (F,) file units
    return float(np.std(y)) / character_length(motion.skeleton)


def cycle_period(motion: Motion) -> float | None:
    """The main cycle in frames (``char_styles.gait_period``), None when none stands out
    (gait_period then returns the clip length)."""
    p = gait_period(motion)
    return None if p >= motion.num_frames else float(p)


@dataclass(frozen=True)
class PromptFigures:
    """One prompt's clips on one bundle (ratios are clip / source)."""

    prompt: str
    reached: tuple[tuple[str, float], ...]   # (style, summed lookup weight), heaviest first
    match: float                             # best bank score of the prompt's text vector
    weak: bool                               # match below the bank's weak bound
    periods: tuple[float | None, ...]        # per clip, frames; None: no cycle stands out
    tempo_ratio: float | None                # mean found period / source period
    bounce: float                            # mean clip bounce, character lengths
    bounce_ratio: float | None               # bounce / source bounce; None: the source does not bob

    def to_dict(self) -> dict:
        return {"prompt": self.prompt, "reached": [[s, round(w, 3)] for s, w in self.reached],
                "match": round(self.match, 3), "weak": self.weak, "periods": list(self.periods),
                "cycles_found": sum(p is not None for p in self.periods),
                "tempo_ratio": None if self.tempo_ratio is None else round(self.tempo_ratio, 3),
                "bounce": round(self.bounce, 5),
                "bounce_ratio": None if self.bounce_ratio is None else round(self.bounce_ratio, 3)}


def prompt_figures(text: str, clips: Sequence[Motion], rep, s_period: float | None,
                   s_bounce: float) -> PromptFigures:
    """One prompt's figures (:class:`PromptFigures`) from its clips and its lookup report."""
    periods = tuple(cycle_period(c) for c in clips)
    found = [p for p in periods if p is not None]
    tempo = float(np.mean(found)) / s_period if found and s_period else None
    bounce = float(np.mean([root_bounce(c) for c in clips]))
    return PromptFigures(text, tuple((s, float(w)) for s, w in rep.styles) if rep else (),
                         float(rep.match) if rep else float("nan"), bool(rep.weak) if rep else True,
                         periods, tempo, bounce, bounce / s_bounce if s_bounce >= BOUNCE_FLOOR else None)


@dataclass(frozen=True)
class BundleProbe:
    """The probe of one bundle (module docstring). ``clips``: prompt → its clips, and
    ``source`` the training clip looped to the clips' length (not in :meth:`to_dict`)."""

    bundle: str
    path: str
    bundle_id: str
    character: str
    animation: str | None
    fps: float
    frames: int
    seeds: int
    sampler: dict
    source_period: float | None
    source_bounce: float
    prompts: tuple[PromptFigures, ...]
    pairs: tuple[tuple[str, str, float], ...]   # (prompt a, prompt b, posture separation)
    separation: float                           # posture separation over all prompts
    seconds: float                              # wall seconds of sampling and measuring
    source: Motion = field(repr=False, compare=False)
    clips: dict[str, list[Motion]] = field(repr=False, compare=False)

    def to_dict(self) -> dict:
        return {"bundle": self.bundle, "path": self.path, "id": self.bundle_id, "character": self.character,
                "animation": self.animation, "fps": self.fps, "frames": self.frames, "seeds": self.seeds,
                "sampler": self.sampler, "source_period": self.source_period,
                "source_bounce": round(self.source_bounce, 5),
                "posture_separation": round(self.separation, 3),
                "pairs": [{"a": a, "b": b, "posture_separation": round(s, 3)} for a, b, s in self.pairs],
                "prompts": [p.to_dict() for p in self.prompts], "seconds": round(self.seconds, 1)}


def probe_bundle(bundle_dir: str | os.PathLike, character: str | os.PathLike | None = None, *,
                 prompts: Sequence[str] = PROMPTS, seeds: int = 4, steps: int | None = None,
                 frames: int | None = None, encoders_dir: str | os.PathLike | None = None,
                 plant_feet: bool = True) -> BundleProbe:
    """Sample ``seeds`` clips per prompt on one bundle and measure them (module docstring).

    Args:
        bundle_dir: the bundle.
        character: its character file (default :func:`find_character`).
        prompts: at least two unseen text prompts (:func:`check_unseen`).
        seeds: clips per prompt (>= 2), one batch from seed 0 for every prompt.
        steps, frames: None for the bundle's defaults (sampler steps; 2× the source).
        encoders_dir: the prompt encoders (default: the shipped ones).
        plant_feet: lock the feet as ``stylize`` does by default (False only to save time
            where the figures are not read, e.g. a structural test).

    Raises:
        SpeciesStylesError, and the MotionsError subclasses of ``stylize``.
    """
    t0 = time.perf_counter()
    manifest = load_bundle_manifest(bundle_dir)
    prompts = list(prompts)
    check_unseen(prompts, manifest)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 2:
        raise SpeciesStylesError(f"{manifest.path}: seeds must be an integer >= 2 (the within-prompt distance), "
                                 f"got {seeds!r}")
    character = Path(character) if character is not None else find_character(manifest)
    if not character.is_file():
        raise FormatError(character, "character file not found")
    settings = resolve_settings(manifest, frames=frames, variations=seeds, seed=0, alpha=None, steps=steps,
                                sampler=None, eta=None, in_place=False)
    src = source_clip(manifest, character)
    source = looped(src, settings.frames)  # as many frames as the clips
    s_period = cycle_period(source)
    s_bounce = root_bounce(src)
    clips: dict[str, list[Motion]] = {}
    figures = []
    for text in prompts:
        codes: list[StyleCode] = []
        clips[text] = stylize(character, manifest.path, Prompt.text(text), frames=settings.frames, variations=seeds,
                              seed=0, steps=settings.steps, encoders_dir=encoders_dir, on_style=codes.append,
                              plant_feet=plant_feet)
        rep = codes[0].report
        figures.append(prompt_figures(text, clips[text], rep, s_period, s_bounce))
        log.info("%s: %r reached %s", manifest.name, text, rep.describe() if rep else "nothing")
    pairs = tuple((a, b, pr.style_separation({a: clips[a], b: clips[b]}, distance="posture"))
                  for a, b in combinations(prompts, 2))
    return BundleProbe(manifest.name, str(manifest.path), manifest.sha256, str(character),
                       manifest.character.get("animation"), float(manifest.fps), settings.frames, seeds,
                       {"sampler": settings.sampler.value, "steps": settings.steps, "eta": settings.eta,
                        "alpha": settings.alpha, "guidance": settings.guidance},
                       s_period, s_bounce, tuple(figures), pairs,
                       pr.style_separation(clips, distance="posture"), time.perf_counter() - t0, source, clips)


def probe_matching(character: str | os.PathLike, bank_dir: str | os.PathLike | None = None, *,
                   prompts: Sequence[str] = PROMPTS, seeds: int = 4, frames: int | None = None,
                   encoders_dir: str | os.PathLike | None = None, plant_feet: bool = True) -> BundleProbe:
    """The same probe of the training-free matching engine on a character
    (``stylize(engine="matching")``): its clip ``matching.pick_clip``, the styles of
    ``bank_dir``'s bank and fitted profiles (default: the permissive bank,
    ``matching.style_bank_bundle``); ``frames`` None: 2x the clip at 30 fps."""
    from motions_runtime.formats.character import load_character
    from motions_runtime.matching import pick_clip, style_bank_bundle
    from motions_runtime.spec import CANONICAL_FPS

    t0 = time.perf_counter()
    character = Path(character)
    if not character.is_file():
        raise FormatError(character, "character file not found")
    bank = Path(bank_dir) if bank_dir is not None else style_bank_bundle()
    manifest = load_bundle_manifest(bank)
    prompts = list(prompts)
    check_unseen(prompts, manifest)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 2:
        raise SpeciesStylesError(f"seeds must be an integer >= 2 (the within-prompt distance), got {seeds!r}")
    ch = load_character(character)
    src = pick_clip(ch.animations, None, character).resample(CANONICAL_FPS)
    frames = frames or 2 * src.num_frames
    source = looped(src, frames)
    s_period, s_bounce = cycle_period(source), root_bounce(src)
    clips: dict[str, list[Motion]] = {}
    figures = []
    for text in prompts:
        codes: list[StyleCode] = []
        clips[text] = stylize(character, bank, Prompt.text(text), frames=frames, variations=seeds, seed=0,
                              encoders_dir=encoders_dir, on_style=codes.append, plant_feet=plant_feet,
                              engine="matching")
        figures.append(prompt_figures(text, clips[text], codes[0].report, s_period, s_bounce))
    pairs = tuple((a, b, pr.style_separation({a: clips[a], b: clips[b]}, distance="posture"))
                  for a, b in combinations(prompts, 2))
    name = f"{character.stem}-{re.sub(r'[^a-z0-9]+', '-', src.name.lower()).strip('-')} (matching, {bank.name} bank)"
    return BundleProbe(name, str(bank), manifest.sha256, str(character), src.name, CANONICAL_FPS, frames, seeds,
                       {"sampler": "matching", "steps": 0, "eta": None, "alpha": dif.DEFAULT_ALPHA, "guidance": None},
                       s_period, s_bounce, tuple(figures), pairs, pr.style_separation(clips, distance="posture"),
                       time.perf_counter() - t0, source, clips)


# --------------------------------------------------------------------------- sheets
def draw_sheet(result: BundleProbe, out: str | os.PathLike, *, poses: int = 8, cell: int = 200,
               mesh: bool = True) -> Path:
    """A PNG contact sheet of one probe (module docstring): row 0 the source, then the first
    clip of every prompt; ``poses`` evenly spaced poses per row, ``cell`` pixels square;
    the character's skinned mesh unless ``mesh`` is False or the file has none."""
    from motions_runtime import render
    from motions_runtime.formats.gltf_mesh import read_skinned_mesh

    out = Path(out)
    skinned = read_skinned_mesh(result.character) if mesh else None
    rows = [("source (looped)", result.source)] + [(f'"{p.prompt}"', result.clips[p.prompt][0]) for p in result.prompts]
    img = render.contact_sheet_image(rows, mesh=skinned, frames=poses, cell=cell,
                                     title=f"{result.bundle}: source and the first clip of each prompt")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(out) as tmp, open(tmp, "wb") as fh:
            img.save(fh, format="PNG")
    except OSError as e:
        raise FormatError(out, f"cannot write the contact sheet: {e.strerror or e}") from None
    return out


# --------------------------------------------------------------------------- report
def _fmt(v: float | None, nd: int = 2) -> str:
    return "–" if v is None else f"{v:.{nd}f}"


def markdown(results: Sequence[BundleProbe]) -> str:
    """Two markdown tables: per bundle and prompt (reached style, match, tempo, bounce in
    thousandths of the character length and over the source's),
    and per bundle the posture separation of every pair of prompts (P1.. in prompt order)
    and over all of them."""
    lines = ["| bundle | prompt | reached (weight) | match | tempo × (cycles found) | bounce ‰ (×) |",
             "|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.bundle} | source | – | – | {_fmt(r.source_period, 0)} frames | {1e3 * r.source_bounce:.1f} |")
        for k, p in enumerate(r.prompts):
            reached = ", ".join(f"{s} {w:.2f}" for s, w in p.reached[:2]) or "–"
            found = sum(x is not None for x in p.periods)
            lines.append(f"| {r.bundle} | P{k + 1} {p.prompt} | {reached} | {p.match:.2f}{' (weak)' if p.weak else ''} "
                         f"| {_fmt(p.tempo_ratio)} ({found}/{len(p.periods)}) | {1e3 * p.bounce:.1f} ({_fmt(p.bounce_ratio)}) |")
    if not results:
        return "\n".join(lines) + "\n"
    names = [f"P{i + 1}-P{j + 1}" for i, j in combinations(range(len(results[0].prompts)), 2)]
    lines += ["", "| bundle | " + " | ".join(names) + " | all |", "|---|" + "---|" * (len(names) + 1)]
    for r in results:
        lines.append(f"| {r.bundle} | " + " | ".join(f"{s:.2f}" for _, _, s in r.pairs) + f" | {r.separation:.2f} |")
    return "\n".join(lines) + "\n"


def run(bundles: Sequence[str | os.PathLike], characters: Sequence[str | os.PathLike] | None = None, *,
        prompts: Sequence[str] = PROMPTS, seeds: int = 4, steps: int | None = None, frames: int | None = None,
        sheets: str | None = None, json_path: str | os.PathLike | None = None, command: str = "",
        encoders_dir: str | os.PathLike | None = None, matching: Sequence[str | os.PathLike] = (),
        bank: str | os.PathLike | None = None) -> list[BundleProbe]:
    """:func:`probe_bundle` on every bundle (``characters`` in the same order, or None to
    find each), a sheet per bundle where ``sheets`` is a path pattern with ``{name}`` (the
    bundle's name), and the JSON of all of them at ``json_path`` (written atomically once
    every bundle is done)."""
    if characters and len(characters) != len(bundles):
        raise SpeciesStylesError(f"{len(characters)} character files for {len(bundles)} bundles: give one per bundle "
                                 f"or none")
    if sheets is not None and "{name}" not in sheets:
        raise SpeciesStylesError(f"--sheets {sheets!r} must hold {{name}} (one sheet per bundle)")
    out = []
    for i, b in enumerate(bundles):
        r = probe_bundle(b, characters[i] if characters else None, prompts=prompts, seeds=seeds, steps=steps,
                         frames=frames, encoders_dir=encoders_dir)
        if sheets is not None:
            draw_sheet(r, sheets.format(name=r.bundle))
        out.append(r)
    for c in matching:
        r = probe_matching(c, bank, prompts=prompts, seeds=seeds, frames=frames, encoders_dir=encoders_dir)
        if sheets is not None:
            draw_sheet(r, sheets.format(name=f"matching-{Path(c).stem}"))
        out.append(r)
    if json_path is not None:
        doc = {"format": RESULT_FORMAT, "date": time.strftime("%Y-%m-%d"), "command": command,
               "prompts": list(prompts), "seeds": seeds, "bundles": [r.to_dict() for r in out]}
        atomic_write_text(json_path, json.dumps(doc, indent=1) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", action="append", default=[], help="a bundle directory (repeat for several)")
    ap.add_argument("--matching", action="append", default=[], metavar="CHARACTER",
                    help="also probe the training-free matching engine on this character file (repeat)")
    ap.add_argument("--bank", default=None, help="with --matching: the bundle whose bank and fitted profiles give the "
                                                 "styles (default: the permissive bank)")
    ap.add_argument("--character", action="append", default=None,
                    help="the character file of each --bundle, in order (default: the manifest's source_file, "
                         "found in the sample data)")
    ap.add_argument("--prompt", action="append", default=None, help=f"a text prompt (repeat; default {list(PROMPTS)})")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=None, help="sampler steps (default: the bundle's)")
    ap.add_argument("--frames", type=int, default=None, help="clip length (default: 2x the source)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--sheets", default=None, help="contact sheet path pattern with {name}, e.g. docs/species-{name}.png")
    ap.add_argument("--encoders", default=None, help="prompt encoders directory (default: the shipped ones)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    command = "python benchmarks/species_styles.py " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        results = run(args.bundle, args.character, prompts=args.prompt or PROMPTS, seeds=args.seeds, steps=args.steps,
                      frames=args.frames, sheets=args.sheets, json_path=args.json, command=command,
                      encoders_dir=args.encoders, matching=args.matching, bank=args.bank)
    except MotionsError as e:
        print(f"species_styles: {e}", file=sys.stderr)
        return 2
    print(markdown(results))
    for r in results:
        print(f"{r.bundle}: {r.seeds} seeds x {len(r.prompts)} prompts x {r.frames} frames, "
              f"{r.sampler['sampler']} {r.sampler['steps']} steps, alpha {r.sampler['alpha']:g}: {r.seconds:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
