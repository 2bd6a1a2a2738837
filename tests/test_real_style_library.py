"""Real styles in the style library and in stage 2: their phrases, their windows, the
operators they replace, the license a model trained on them carries."""

from __future__ import annotations

import numpy as np
import pytest

from synthetic import synthetic_walk

from motions_training import style_library as sl
from motions_training.style_ops import STYLES


def test_real_styles_are_the_dataset_styles_with_phrases_apart_from_their_held_out_ones():
    assert set(sl.REAL_STYLES) == {"active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful"}
    for name, r in sl.REAL_STYLES.items():
        assert len(r.labels) >= 5 and len(r.held_out_labels) >= 2
        assert not set(r.labels) & set(r.held_out_labels)
        assert r.replaces is None or r.replaces in STYLES
        assert sl.style_phrases(name) == r.labels and sl.held_out_phrases(name) == r.held_out_labels
    # an operator keeps its own phrases; an unknown style has none
    assert sl.style_phrases("zombie") == STYLES["zombie"].labels and sl.style_phrases("nothing") == ()


def test_real_style_samples_window_each_take_and_keep_its_source():
    clips = [(synthetic_walk(frames=150, name="a"), "walk", "elderly", "real:a"),
             (synthetic_walk(frames=20, name="b"), "walk", "normal", "real:b"),   # short, does not loop: skipped
             (synthetic_walk(frames=90, name="c"), "walk", "normal", "real:c" + sl.HELD_OUT_MARK)]
    out = sl.real_style_samples(clips, window=60, stride=30)
    assert {s.source for s in out} == {"real:a", "real:c" + sl.HELD_OUT_MARK}
    assert sum(s.source == "real:a" for s in out) == 4 and all(s.motion.num_frames == 60 for s in out)
    assert all(s.labels == sl.REAL_STYLES[s.style].labels and s.intensity == 1.0 for s in out)
    with pytest.raises(sl.StyleLibraryError, match="unknown real style 'sad'"):
        sl.real_style_samples([(synthetic_walk(frames=90), "walk", "sad", "real:x")])


def test_stage2_config_names_its_style_set_and_old_runs_read_as_operators():
    from motions_runtime.errors import MotionsError
    from motions_training.train_character import CharacterTrainConfig

    assert CharacterTrainConfig().style_set == "operators"
    with pytest.raises(MotionsError, match="style_set must be one of"):
        CharacterTrainConfig(style_set="bandai")
    old = CharacterTrainConfig().to_dict()
    del old["style_set"]
    assert CharacterTrainConfig.from_dict(old).style_set == "operators"


def test_a_bundle_is_noncommercial_when_its_bank_or_stage1_model_holds_a_real_style():
    from motions_export.bundle import NONCOMMERCIAL_LICENSE, PERMISSIVE_LICENSE, bundle_license

    assert bundle_license(["old", "neutral", "zombie"], ["old", "combat_ready"]) == PERMISSIVE_LICENSE
    assert bundle_license(["old", "elderly"], []) == NONCOMMERCIAL_LICENSE
    assert bundle_license(["old"], ["exhausted", "zombie"]) == NONCOMMERCIAL_LICENSE
    assert "non-commercial" in NONCOMMERCIAL_LICENSE


def test_the_committed_default_bundles_are_permissive():
    import json

    from conftest import REPO

    for m in sorted((REPO / "models" / "bundles").glob("*/manifest.json")):
        d = json.loads(m.read_text())
        styles = d["style_bank"]["phrases"]
        assert not set(styles) & (set(sl.REAL_STYLES) - {"normal"}), m
        assert d["character"].get("license", "MIT") == "MIT", m


def test_fitted_profiles_carry_a_stronger_posture_on_four_legs():
    from motions_training.real_styles import STANDING_POSTURE_GAIN, real_profiles

    prof = real_profiles()
    assert set(prof) == set(sl.REAL_STYLES) - {"normal"}
    el = prof["elderly"]
    assert el.torso_pitch > 5  # real elderly walkers lean forward
    st = el.standing
    assert st["torso_pitch"] == pytest.approx(el.torso_pitch * STANDING_POSTURE_GAIN)
    assert st["tail_pitch"] > 0 and st["ear_droop"] > 0  # a lowered neck tucks the tail, droops the ears


def test_resume_keeps_the_stage1_model_the_run_was_trained_with(tmp_path, capsys):
    """``motions-train character --resume`` once fell back to the default stage-1 model,
    swapping the frozen decoder of a run trained with another; it now keeps the recorded one
    and refuses a different --style-model by name."""
    import json

    from conftest import REPO
    from motions_training.cli import main
    from motions_training.train_character import CharacterTrainConfig

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({
        "train": CharacterTrainConfig().to_dict(), "source": {"file": "data/characters/zeroad/fox.glb",
                                                              "animation": "walk"},
        "style_model": "models/style-nc/model.safetensors"}))
    assert (REPO / "models/style-nc/model.safetensors").is_file()
    rc = main(["character", "x", "--out", str(run), "--resume", "--style-model", str(REPO / "models/style")])
    err = capsys.readouterr().err
    assert rc == 2 and "trained with the stage-1 model models/style-nc/model.safetensors" in err
    assert "cannot switch it" in err
