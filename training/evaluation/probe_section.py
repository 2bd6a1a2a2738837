"""The motion probe of the evaluation (``motions_training.probe``; definitions in
docs/evaluation.md "The motion probe"): per (character, prompt) and method, the speed,
spread and root-travel ratios and the seed distance of the samples against the source clip, and per
(character, method) the style separation of the prompts."""

from __future__ import annotations

import logging
from pathlib import Path

from motions_runtime.errors import MotionsError
from motions_runtime.motion import Motion

from motions_training.evaluation.data import load_samples, load_source, sample_path
from motions_training.evaluation.methods import bundle_source
from motions_training.evaluation.protocol import PROBE_METHOD, SOURCES, EvalConfig, Prompt, probe_prompts

log = logging.getLogger(__name__)


def probe_group(source: Motion, clips_by_prompt: dict[str, list[Motion]], styles: dict[str, str] | None = None
                ) -> dict:
    """``{"prompts": {key: ProbeFigures.to_dict()}, "style_separation": float | None}`` of
    one (character, method), with ``style_separation_posture`` (the same ratio of
    ``probe.posture_distance``, blind to phase); the separation needs two prompts whose
    samples differ. With ``styles`` (prompt key → style name) also
    ``style_separation_targets``: ``probe.target_separation`` of the stylised branch's
    training targets (``char_styles.stylize_character`` of the source, intensity 1), as many
    seeds and frames as the samples have: what a perfect learner of the targets would score."""
    from motions_training.probe import probe, style_separation, target_separation

    out = {"prompts": {k: probe(source, ms).to_dict() for k, ms in clips_by_prompt.items()}, "style_separation": None,
           "style_separation_posture": None}
    if len(clips_by_prompt) >= 2:
        try:
            out["style_separation"] = round(style_separation(clips_by_prompt), 4)
            out["style_separation_posture"] = round(style_separation(clips_by_prompt, "posture"), 4)
        except MotionsError as e:
            log.warning("probe: no style separation (%s)", e)
    if styles is not None and len(clips_by_prompt) >= 2:
        from motions_training.char_styles import character_frame, stylize_character

        frame = character_frame(source.skeleton)
        targets = {k: stylize_character(source, styles[k], 1.0, frame) for k in clips_by_prompt}
        n = min(len(ms) for ms in clips_by_prompt.values())
        frames = min(m.num_frames for ms in clips_by_prompt.values() for m in ms)
        out["style_separation_targets"] = round(target_separation(targets, frames, max(n, 2)), 4)
    return out


def _clips(out: Path, source_key: str, method: str, prompts: list[str], motion: Motion) -> dict[str, list[Motion]]:
    return {pk: load_samples(sample_path(out, source_key, method, pk), motion.skeleton) for pk in prompts}


def probe_section(cfg: EvalConfig, out: Path, prompts: list[Prompt]) -> dict:
    """``results.json``'s ``probe``: ``methods`` (the Table-1 protocol's samples: source →
    method → group) and ``study`` (the committed bundles as shipped and the further species
    trained with the default preset, on the text prompts at the default α: name → group
    with ``kind``)."""
    methods: dict[str, dict] = {}
    for s_key in cfg.sources:
        motion = load_source(SOURCES[s_key])
        methods[s_key] = {m: probe_group(motion, _clips(out, s_key, m, [p.key for p in prompts], motion))
                          for m in cfg.methods}
    styles = {p.key: p.style for p in probe_prompts(cfg)}
    keys = list(styles)
    study: dict[str, dict] = {}
    for b in cfg.probe_bundles:
        motion = load_source(bundle_source(b))
        study[b] = {"kind": "committed bundle",
                    **probe_group(motion, _clips(out, b, "bundle", keys, motion), styles)}
    for s_key in cfg.probe_species:
        motion = load_source(SOURCES[s_key])
        study[s_key] = {"kind": "default preset",
                        **probe_group(motion, _clips(out, s_key, PROBE_METHOD, keys, motion), styles)}
    return {"definitions": "docs/evaluation.md, \"The motion probe\"", "methods": methods, "study": study}
