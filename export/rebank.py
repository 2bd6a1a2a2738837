"""A bundle's style bank, computed with exactly the text encoder the runtime runs.

The bank (``style_bank.npz``, :class:`motions_runtime.style_bank.StyleBank`) compares a
prompt's 384-d vector z with two views of every entry: ``proj`` (the style model's
text-aligned projection of f_p, fixed by training) and ``label`` (the mean text embedding
of the entry's style phrases). ``label`` is text-encoder output, so it must come from the
very graph that embeds the prompt at run time: :func:`bank_with_labels` recomputes it with
:class:`motions_runtime.prompt_encoding.TextEncoder` on the encoders' ``text_encoder.onnx``.

:func:`rebank` does that for an existing bundle, in place: new ``style_bank.npz``, the
manifest's ``encoders.sha256`` set to the encoders' id, ``style_bank.phrases`` to the
phrases used and each graph's ``ops`` filled in when missing, the file sha256s updated; the bundle is rewritten beside itself, verified and
renamed into place. ``motions-export bundle`` calls :func:`bank_with_labels` too, so an
export and a rebank give the same bank.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import numpy as np

from motions_runtime import bundle as B
from motions_runtime.errors import FormatError
from motions_runtime.prompt_encoding import TextEncoder
from motions_runtime import style_bank
from motions_runtime.style_bank import StyleBank

log = logging.getLogger(__name__)

BANK_FILE = "style_bank.npz"

#: How far two machines' label vectors of the same phrases may differ (max abs per
#: component of a unit 384-d vector). The int8 text graph's integer kernels differ by CPU:
#: measured 2026-12-21, a bank made on one x86 machine and re-encoded on an AMD EPYC with
#: AVX512-VNNI differ by up to 2.2e-3 (cosine > 0.9999), far below what moves a lookup.
#: Within it, :func:`rebank` keeps the bank as it is (its bytes do not depend on the CPU).
LABEL_ATOL = 5e-3


def style_phrases_for(styles: list[str] | tuple[str, ...]) -> dict[str, list[str]]:
    """The training phrases of each style name (a real style's ``REAL_STYLES[name].labels``,
    else the operator's ``STYLES[name].labels``), in sorted order of the names; a style
    without phrases maps to []."""
    from motions_training.style_library import style_phrases

    return {n: list(style_phrases(n)) for n in sorted(set(styles))}


def label_vectors(text: TextEncoder, phrases: dict[str, list[str]]) -> dict[str, np.ndarray]:
    """Per style, the unit mean of its phrases' embeddings (384,); zeros without phrases
    (the same rule as ``motions_training.train_character.style_label_embeddings``)."""
    flat = [(n, p) for n, ps in phrases.items() for p in ps]
    emb = text.embed([p for _, p in flat]) if flat else np.zeros((0, text.dim), np.float32)
    out = {}
    for n in phrases:
        rows = emb[[i for i, (m, _) in enumerate(flat) if m == n]]
        v = rows.mean(0) if len(rows) else np.zeros(text.dim, np.float32)
        out[n] = (v / max(float(np.linalg.norm(v)), 1e-8)).astype(np.float32)
    return out


def bank_with_labels(bank: StyleBank, text: TextEncoder,
                     phrases: dict[str, list[str]] | None = None) -> tuple[StyleBank, dict[str, list[str]]]:
    """``bank`` with its ``label`` rows recomputed by ``text`` (module docstring); returns
    (the new bank, the phrases used: ``phrases`` or :func:`style_phrases_for`)."""
    phrases = style_phrases_for(bank.styles) if phrases is None else phrases
    missing = sorted(set(bank.styles) - set(phrases))
    if missing:
        raise FormatError(None, f"style bank: no phrases for styles {missing}")
    vec = label_vectors(text, phrases)
    label = np.stack([vec[s] for s in bank.styles])  # (N, 384)
    return StyleBank(bank.proj, bank.f_p, bank.mu, bank.sigma, bank.styles, label, bank.text_weight), phrases


def bank_with_traits(bank: StyleBank, license: str) -> StyleBank:
    """``bank`` with the real styles' trait table (``real_styles.real_trait_table``, derived
    from CC BY-NC 4.0 data) when the bundle is non-commercial already (``license`` is
    ``bundle.NONCOMMERCIAL_LICENSE``) and its bank holds the real styles; else ``bank``
    without one. A permissive bundle never carries it."""
    from motions_export.bundle import NONCOMMERCIAL_LICENSE
    from motions_training.real_styles import real_trait_table

    if license != NONCOMMERCIAL_LICENSE:
        return bank.with_traits(None)
    try:
        table = real_trait_table()
    except FormatError as e:  # an install without the checkout's data/real_styles
        log.warning("no trait table for the style bank: %s", e)
        return bank.with_traits(None)
    if not set(table.styles) <= set(bank.styles):
        log.info("style bank lacks the real styles %s: no trait table", sorted(set(table.styles) - set(bank.styles)))
        return bank.with_traits(None)
    return bank.with_traits(table)


#: The file a non-commercial bundle carries its styles' fitted profiles in (``style_bank.profiles``
#: names it; ``motions_runtime.style_profiles``): the matching engine's profiles of the real styles.
PROFILES_FILE = "style_profiles.json"


def bundle_profiles_text(bank: StyleBank, license: str) -> str | None:
    """The text of the bundle's ``style_profiles.json``: the committed fitted profiles
    (``real_styles.PROFILES_FILE``, derived from CC BY-NC 4.0 data) for a non-commercial
    bundle whose bank holds the real styles, else None (a permissive bundle never has one)."""
    from motions_export.bundle import NONCOMMERCIAL_LICENSE
    from motions_runtime.paths import project_path
    from motions_runtime.style_profiles import read_profiles
    from motions_training import real_styles as rs

    if license != NONCOMMERCIAL_LICENSE:
        return None
    path = project_path(rs.PROFILES_FILE)
    if not path.is_file():  # an install without the checkout's data/real_styles
        log.warning("%s: not found; the bundle carries no fitted profiles", path)
        return None
    if not set(read_profiles(path)) <= set(bank.styles):
        return None
    return path.read_text(encoding="utf-8")


def _same_traits(a: StyleBank, b: StyleBank) -> bool:
    if a.traits is None or b.traits is None:
        return a.traits is b.traits
    return (a.traits.styles == b.traits.styles and a.traits.contents == b.traits.contents
            and np.allclose(a.traits.mean, b.traits.mean, atol=1e-6) and np.allclose(a.traits.scale, b.traits.scale, atol=1e-6))


def graph_ops(path: Path) -> dict[str, int]:
    """Node count per operator of an ONNX file (the manifest's ``graphs.<name>.ops``)."""
    import onnx

    from motions_export.onnx_rules import check_model

    return dict(sorted(check_model(onnx.load(str(path))).op_histogram.items()))


def save_bank(bank: StyleBank, path: Path) -> None:
    """``style_bank.npz`` (uncompressed, :meth:`StyleBank.to_arrays`)."""
    np.savez(path, **bank.to_arrays())


def load_bank(path: Path) -> StyleBank:
    return style_bank.load_bank(path)


def rebank(bundle: str | os.PathLike, encoders: str | os.PathLike | None = None, *,
           library_phrases: bool = False) -> B.Manifest:
    """Recompute an existing bundle's style bank with the encoders ``encoders`` (default:
    the first encoders directory found, :func:`motions_runtime.bundle.default_encoders_dirs`,
    i.e. the shipped ones) and point the bundle at them (module docstring). The phrases are
    the ones the bundle names (``style_bank.phrases``), or with ``library_phrases`` the
    style library's now (:func:`style_phrases_for`): the labels only steer which entries a
    text prompt reaches, so a trained bundle takes new phrases without retraining.

    Raises:
        BundleError: the bundle or the encoders fail verification.
    """
    from motions_export.bundle import _tmp_dir_beside, publish_dir, resolve_encoders, write_json

    src = Path(bundle)
    m = B.verify_bundle(src)
    enc = resolve_encoders(encoders)
    text = TextEncoder.from_encoders(enc, int(m.encoders["text_dim"]))
    old = load_bank(m.file(m.style_bank["file"]))
    phrases = None if library_phrases else (m.style_bank.get("phrases") or None)
    new, phrases = bank_with_labels(old, text, phrases)
    license = str(m.character.get("license", ""))
    new = bank_with_traits(new, license)
    profiles = bundle_profiles_text(new, license)
    old_profiles = m.style_bank.get("profiles")
    same_profiles = (profiles is None and old_profiles is None) or (
        old_profiles == PROFILES_FILE and profiles is not None
        and (src / PROFILES_FILE).read_text(encoding="utf-8") == profiles)
    if np.allclose(new.label, old.label, atol=LABEL_ATOL, rtol=0):
        same_traits = _same_traits(new, old)
        new = old.with_traits(new.traits)  # the same labels up to this CPU's int8 kernels: they stay
        if (m.encoders.get("sha256") == enc.sha256 and m.style_bank.get("phrases") == phrases and same_traits
                and same_profiles):
            log.info("%s: already banked with encoders %s (labels within %.0e here)", src, enc.sha256[:12], LABEL_ATOL)
            return m
    d = json.loads((src / B.MANIFEST_NAME).read_text(encoding="utf-8"))
    tmp = _tmp_dir_beside(src)
    try:
        for f in d["files"]:
            if f not in (m.style_bank["file"], PROFILES_FILE):
                shutil.copy2(src / f, tmp / f)
        save_bank(new, tmp / m.style_bank["file"])
        names = set(d["files"]) - {PROFILES_FILE}
        sb = {k: v for k, v in d["style_bank"].items() if k != "profiles"}
        if profiles is not None:
            (tmp / PROFILES_FILE).write_text(profiles, encoding="utf-8")
            names.add(PROFILES_FILE)
            sb["profiles"] = PROFILES_FILE
        d["files"] = {f: B.sha256_file(tmp / f) for f in sorted(names)}
        d["style_bank"] = {**sb, "phrases": phrases}
        d["encoders"] = {**d["encoders"], "sha256": enc.sha256}
        for g, spec in d["graphs"].items():  # bundles exported before the manifest listed each graph's ops
            spec.setdefault("ops", graph_ops(src / spec["file"]))
        write_json(tmp / B.MANIFEST_NAME, d)
        B.verify_bundle(tmp)
        publish_dir(tmp, src, force=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    out = B.verify_bundle(src)
    log.info("rebanked %s with encoders %s (id %s)", src, enc.path, enc.sha256[:12])
    return out
