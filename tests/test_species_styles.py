"""benchmarks/species_styles.py: the runtime probe of style on a bundle, on the committed
Wuson bundle with 2 seeds, 2 prompts, 2 sampler steps and 16-frame clips (feet not
planted, to stay fast: the figures are not read here, only their structure)."""

from __future__ import annotations

import importlib.util
import json
import sys

import numpy as np
import pytest

from conftest import REPO
from motions_runtime.bundle import load_bundle_manifest

BUNDLES = ("wuson-walk", "horse-walk", "spearman-walk")


def _module():
    spec = importlib.util.spec_from_file_location("species_styles", REPO / "benchmarks" / "species_styles.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["species_styles"] = mod
    spec.loader.exec_module(mod)
    return mod


S = _module()
PROMPTS = (S.PROMPTS[0], S.PROMPTS[2])  # old grandmother, bouncy kid


@pytest.fixture(scope="module")
def wuson():
    return S.probe_bundle(REPO / "models" / "bundles" / "wuson-walk", prompts=PROMPTS, seeds=2, steps=2, frames=16,
                          plant_feet=False)


def test_probe_structure(wuson):
    r = wuson
    assert r.bundle == "wuson-walk" and r.frames == 16 and r.seeds == 2
    assert r.character.endswith("data/characters/wuson/Testwuson.glb")  # found from the manifest's source_file
    assert [(a, b) for a, b, _ in r.pairs] == [PROMPTS]
    for _, _, s in r.pairs:
        assert np.isfinite(s) and s > 0
    assert np.isfinite(r.separation) and r.separation > 0
    assert [p.prompt for p in r.prompts] == list(PROMPTS)
    for p in r.prompts:
        assert p.reached and 0 < sum(w for _, w in p.reached) <= 1 + 1e-6
        assert len(p.periods) == 2 and np.isfinite(p.bounce) and p.bounce >= 0
        assert p.bounce_ratio is None  # the Wuson's walk holds joint 0 at one height: no ratio
    assert r.source.num_frames == 16 and r.source_bounce < S.BOUNCE_FLOOR
    # same noise, different prompt: clip 0 of one prompt is not clip 0 of the other
    a, b = (r.clips[p][0].local_rot for p in PROMPTS)
    assert a.shape == b.shape == (16, r.source.skeleton.num_joints, 4)
    assert np.abs(a - b).max() > 1e-3
    d = json.loads(json.dumps(r.to_dict()))
    assert d["pairs"][0]["a"] == PROMPTS[0] and d["sampler"]["steps"] == 2 and len(d["prompts"]) == 2
    table = S.markdown([r])
    assert "| wuson-walk | source |" in table and "P1-P2" in table


def test_sheet_has_the_source_row(wuson, tmp_path):
    from PIL import Image

    out = S.draw_sheet(wuson, tmp_path / "species-wuson.png", poses=3, cell=64)
    img = np.asarray(Image.open(out).convert("L"), np.float64)
    band = max(14, 64 // 10)
    row_h = band + 64 + band
    assert img.shape == (2 * band + 3 * row_h, 3 * 64)  # title, the source, one row per prompt
    for row in range(3):
        y0 = 2 * band + row * row_h + band
        cells = img[y0:y0 + 64]
        assert cells.std() > 5, f"row {row} is blank"
    # the source row is the source, not a copy of a prompt's clip
    src, first = (img[2 * band + k * row_h + band:2 * band + k * row_h + band + 64] for k in (0, 1))
    assert np.abs(src - first).mean() > 0.5


@pytest.mark.parametrize("bundle", BUNDLES)
def test_default_prompts_are_unseen(bundle):
    m = load_bundle_manifest(REPO / "models" / "bundles" / bundle)
    S.check_unseen(S.PROMPTS, m)  # raises on a training phrase
    with pytest.raises(S.SpeciesStylesError, match="training or held-out phrase"):
        S.check_unseen([S.PROMPTS[0], "Strutting like a champion!"], m)  # a training label of "proud"


def test_cli_refuses_a_training_phrase(capsys):
    rc = S.main(["--bundle", str(REPO / "models" / "bundles" / "wuson-walk"), "--prompt", "an old man walking",
                 "--prompt", S.PROMPTS[1]])
    assert rc == 2
    err = capsys.readouterr().err
    assert "'an old man walking' is a training or held-out phrase" in err and len(err.strip().splitlines()) == 1


def test_looped_source_keeps_joint_translations():
    """The horse's walk animates joint translations: the looped source repeats them with the
    rotations, and its root goes on travelling instead of jumping back."""
    m = load_bundle_manifest(REPO / "models" / "bundles" / "horse-walk")
    src = S.source_clip(m, S.find_character(m))
    assert src.joint_pos is not None and src.joint_pos.shape[1] > 0
    n = src.num_frames
    out = S.looped(src, 2 * n + 3)
    assert out.num_frames == 2 * n + 3
    np.testing.assert_allclose(out.local_rot[n:2 * n], src.local_rot, atol=1e-12)
    np.testing.assert_allclose(out.joint_pos[2 * n:], src.joint_pos[:3], atol=1e-12)
    np.testing.assert_allclose(out.root_pos[n:2 * n, 1], src.root_pos[:, 1], atol=1e-12)
    jump = np.linalg.norm(out.root_pos[n, [0, 2]] - out.root_pos[n - 1, [0, 2]])
    steps = np.linalg.norm(np.diff(src.root_pos[:, [0, 2]], axis=0), axis=1)
    assert jump <= steps.max() + 1e-9
