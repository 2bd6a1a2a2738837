"""What a prompt reached: ``StyleBank.report`` (style weights, match strength, weak bound)
and the one line ``motions-runtime stylize`` prints, on the bundled Wuson bundle with the
shipped encoders (text, motion) and on generated banks and clips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from motions_runtime.style_bank import (REPORT_MIN_WEIGHT, REPORT_TOP, WEAK_MATCH, WEAK_MOTION_MATCH, LookupReport,
                                        StyleBank)

WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
WALK = REPO / "data" / "human" / "deepmimic" / "humanoid3d_walk.txt"
FAST = ["--frames", "8", "--steps", "1", "--variations", "1"]


# --------------------------------------------------------------------------- the report
def test_report_sums_the_lookup_weights_by_style(rng):
    """Entries 0-2 are style a, 3-4 b, 5 c, 6 d; z is entry 0's vector: the report's
    weights are the lookup's softmax weights summed per style, heaviest first, at most
    REPORT_TOP of them and none under REPORT_MIN_WEIGHT; match is the best score."""
    proj = rng.normal(size=(7, 16))
    styles = ("a", "a", "a", "b", "b", "c", "d")
    f_p = rng.normal(size=(7, 4))
    bank = StyleBank(proj, f_p, f_p, np.abs(f_p) + 1, styles)
    z = bank.proj[0]
    top, w, cos = bank.lookup_weights(z, k=7, temperature=0.5)
    want: dict[str, float] = {}
    for i, wi in zip(top, w):
        want[styles[i]] = want.get(styles[i], 0.0) + float(wi)
    r = bank.report(z, k=7, temperature=0.5)
    assert r.styles[0][0] == "a" and r.match == pytest.approx(1.0, abs=1e-5) == pytest.approx(float(cos.max()))
    assert len(r.styles) <= REPORT_TOP and all(wi >= REPORT_MIN_WEIGHT for _, wi in r.styles)
    assert [wi for _, wi in r.styles] == sorted((wi for _, wi in r.styles), reverse=True)
    for s, wi in r.styles:
        assert wi == pytest.approx(want[s], rel=1e-6)
    # the lookup is the weights' average of the entries
    np.testing.assert_allclose(bank.lookup(z, k=7, temperature=0.5)[0], w @ bank.f_p[top], rtol=1e-6)
    # a sharp lookup reaches one style with all the weight; a flat one drops styles under the minimum
    assert bank.report(z, k=7, temperature=1e-4).styles == (("a", pytest.approx(1.0)),)
    flat = bank.report(z, k=7, temperature=1e3)
    assert len(flat.styles) == 3 and {s for s, _ in flat.styles} <= {"a", "b", "c", "d"}
    assert flat.styles[0] == ("a", pytest.approx(3 / 7, abs=1e-3))
    assert bank.report(-z).match == pytest.approx(float(np.max(bank.proj @ -z)), abs=1e-6)  # the best, not entry 0


def test_weak_bound_and_describe():
    r = LookupReport((("old", 0.824), ("sad", 0.1)), 0.2)
    assert r.weak and r.describe() == "old 0.82, sad 0.10"
    assert not LookupReport((("old", 1.0),), WEAK_MATCH).weak  # the bound itself is not weak


# --------------------------------------------------------------------------- calibration
@pytest.fixture(scope="module")
def encoder():
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.prompt_encoding import PromptEncoder

    return PromptEncoder(load_bundle_manifest(BUNDLE))


def test_weak_bound_separates_training_phrases_from_gibberish(encoder):
    """Every training phrase of the bank (the manifest's phrases) is at or above WEAK_MATCH
    and reaches its own style first but for one; gibberish and off-topic strings are under it."""
    phrases = encoder.manifest.style_bank["phrases"]
    items = [(s, t) for s, ts in phrases.items() for t in ts]
    z = encoder.text_encoder.embed([t for _, t in items])  # (75, 384)
    reports = [encoder.bank.report(v) for v in z]
    assert min(r.match for r in reports) >= WEAK_MATCH
    assert sum(r.styles[0][0] == s for (s, _), r in zip(items, reports)) >= len(items) - 2
    off = ["asdfgh qwerty", "the quarterly tax report", "blue", "zxcv", "hello", "purple monkey dishwasher",
           "banana keyboard lamp seventeen", "lorem ipsum dolor sit amet"]
    for t, v in zip(off, encoder.text_encoder.embed(off)):
        assert encoder.bank.report(v).weak, t


def test_motion_report_and_its_weak_bound(tmp_path, encoder):
    """A real human clip matches the bank above WEAK_MOTION_MATCH; the same clip with random
    joint rotations (not a human motion) is under it. The code is still E's own."""
    from motions_runtime.formats.bvh import write_bvh
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.prompt_encoding import Prompt
    from motions_runtime.retarget import retarget_to_canonical

    code = encoder.encode(Prompt.motion(WALK))
    assert code.report is not None and code.report.match >= WEAK_MOTION_MATCH and not code.report.weak
    assert code.report.weak_below == WEAK_MOTION_MATCH and code.nearest == ()
    walk = retarget_to_canonical(read_deepmimic(WALK))
    q = np.random.default_rng(0).normal(size=walk.local_rot.shape)
    noise = tmp_path / "noise.bvh"
    write_bvh(noise, walk.replace(local_rot=(q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)))
    assert encoder.encode(Prompt.motion(noise)).report.weak


# --------------------------------------------------------------------------- the CLI line
def _stylize(tmp_path: Path, capsys, *prompt: str) -> tuple[list[str], str]:
    from motions_runtime.cli import main

    out = tmp_path / "out.glb"
    assert main(["stylize", str(WUSON), "--bundle", str(BUNDLE), *prompt, *FAST, "-o", str(out)]) == 0
    assert out.is_file()
    cap = capsys.readouterr()
    return [ln for ln in cap.out.splitlines() if ln.startswith("style:")], cap.err


def test_cli_prints_the_styles_once_and_no_warning_for_a_clear_prompt(tmp_path, capsys):
    lines, err = _stylize(tmp_path, capsys, "--style", "an old man walking")
    assert len(lines) == 1, lines
    assert lines[0].startswith("style: old ") and "(text 'an old man walking', match 0." in lines[0]
    assert "warning" not in err


def test_cli_warns_for_gibberish_not_for_a_paraphrase(tmp_path, capsys):
    lines, err = _stylize(tmp_path, capsys, "--style", "asdfgh qwerty")
    assert len(lines) == 1 and "asdfgh qwerty" in lines[0]
    warn = [ln for ln in err.splitlines() if "warning:" in ln]
    assert len(warn) == 1 and "matches no style well" in warn[0] and f"weak below {WEAK_MATCH:.2f}" in warn[0]
    lines, err = _stylize(tmp_path, capsys, "--style", "a gloomy, weary walk")  # held-out paraphrase of sad
    assert len(lines) == 1 and lines[0].startswith("style: sad ") and "warning" not in err


def test_cli_prints_the_line_for_a_motion_prompt(tmp_path, capsys):
    lines, err = _stylize(tmp_path, capsys, "--style-motion", str(WALK))
    assert len(lines) == 1 and f"(motion {WALK}, nearest bank styles, match 0." in lines[0], lines
    assert "warning: the motion prompt" not in err
