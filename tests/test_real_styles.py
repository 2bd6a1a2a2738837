"""Real style-labelled mocap (training/real_styles.py) and the real-style evaluation
(training/evaluation/real_style.py): the Bandai-Namco reader and split on the real files
(skipped when absent), real outcomes of the data, the fitted profiles, and the evaluation's
known answer on generated data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import shared
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.style_traits import TRAIT_NAMES, traits
from motions_training import real_styles as rs
from motions_training.char_styles import StyleProfile, stylize_character
from motions_training.evaluation.real_style import evaluate_real_styles, real_vs_ours_sheet
from synthetic import synthetic_walk

T = {n: i for i, n in enumerate(TRAIT_NAMES)}


@pytest.fixture(scope="module")
def walks() -> list[rs.StyleRecord]:
    return rs.read_real_styles(shared("human", "bandai-namco-2"), contents=["walk"])


def test_parse_name():
    assert rs.parse_name("x/dataset-2_walk-turn-left_elderly_002.bvh") == ("dataset-2", "walk-turn-left", "elderly", 2)
    assert rs.parse_name("README-dataset.md") is None and rs.parse_name("walk_normal.bvh") is None


def test_reader_on_the_real_files(walks):
    assert [r.style for r in walks[::10]] == list(rs.REAL_STYLES)          # 10 takes per style, sorted
    assert {r.take for r in walks} == set(range(1, 11)) and {r.content for r in walks} == {"walk"}
    r = walks[0]
    assert r.path.name == "dataset-2_walk_active_001.bvh" and r.set == "dataset-2" and r.motion.fps == 30.0
    assert r.motion.skeleton.unit == rs.UNIT and "Hips" in r.motion.skeleton.names


def test_reader_errors(tmp_path):
    with pytest.raises(FormatError, match="no such folder"):
        rs.read_real_styles(tmp_path / "missing")
    (tmp_path / "notes.bvh").write_text("not named by the layout")
    with pytest.raises(FormatError, match="no <set>_<content>_<style>_<take>.bvh"):
        rs.read_real_styles(tmp_path)
    (tmp_path / "s_walk_normal_001.bvh").write_text("HIERARCHY\nROOT a\n{\n")
    with pytest.raises(FormatError, match="s_walk_normal_001.bvh"):
        rs.read_real_styles(tmp_path)


def test_split_is_disjoint_by_take(walks):
    train, held = rs.split(walks)
    assert len(train) + len(held) == len(walks) == 70
    for style in rs.REAL_STYLES:
        tr = {r.take for r in train if r.style == style}
        ho = {r.take for r in held if r.style == style}
        assert ho == {9, 10} and tr == set(range(1, 9)) and not tr & ho
    assert rs.is_held_out("run", 6) and not rs.is_held_out("run", 5)
    assert rs.is_held_out("jump", 4, [1, 2, 4]) and not rs.is_held_out("jump", 1, [1])


def test_elderly_walk_real_outcomes(walks):
    """Measured on every walk take: elderly people lean forward, walk slower, on shorter
    steps that are not slower ones (their cadence is no lower than normal)."""
    def mean(style, trait):
        return float(np.mean([r.traits[T[trait]] for r in walks if r.style == style]))

    assert mean("elderly", "torso_pitch") > mean("normal", "torso_pitch") + 4.0            # degrees
    assert mean("elderly", "travel_speed") < 0.8 * mean("normal", "travel_speed")
    step = lambda s: mean(s, "travel_speed") / mean(s, "cadence")  # noqa: E731  (H per step)
    assert step("elderly") < 0.75 * step("normal")
    assert mean("elderly", "cadence") >= mean("normal", "cadence")
    assert mean("elderly", "limb_speed") < 0.8 * mean("normal", "limb_speed")


def test_real_change_and_cosines(walks):
    rc = rs.real_change(walks, "walk")
    assert sorted(rc.change) == sorted(set(rs.REAL_STYLES) - {"normal"}) and rc.takes["normal"] == 2
    assert np.all(rc.scale > 0) and rc.change["elderly"][T["torso_pitch"]] > 0
    v = rc.change["elderly"]
    assert rs.style_change_cosine(2 * v, v, rc.scale) == pytest.approx(1.0)
    assert rs.style_change_cosine(-v, v, rc.scale) == pytest.approx(-1.0)
    assert rs.style_change_cosine(np.zeros_like(v), v, rc.scale) == 0.0
    assert rs.rank_of_style(v, rc.change, rc.scale, "elderly") == 1
    assert rs.rank_of_style(-v, rc.change, rc.scale, "elderly") > 1
    with pytest.raises(MotionsError, match="no take of 'run'"):
        rs.real_change(walks, "run")


def test_fitting_form_keeps_world_positions(walks):
    m = walks[50].motion                                  # a normal take
    f = rs.fitting_form(m)
    assert f.skeleton.names == m.skeleton.names[1:] and f.translated == ()   # joint_Root folded into Hips
    np.testing.assert_allclose(f.positions(), m.positions()[:, 1:], atol=1e-6)
    rest = f.skeleton.rest_global()[0]
    head, toe = f.skeleton.index("Head"), f.skeleton.index("Toes_L")
    assert rest[head, 1] - rest[toe, 1] > 100             # the rest pose stands (cm), not a line
    np.testing.assert_allclose(traits(f).vector(), traits(m).vector(), atol=1e-9)


def test_committed_profiles_beat_the_operator_on_held_out_elderly(walks):
    profiles = rs.real_profiles()
    assert sorted(profiles) == sorted(set(rs.REAL_STYLES) - {"normal"})
    assert all(isinstance(p, StyleProfile) for p in profiles.values())
    rc = rs.real_change(walks, "walk")
    src = rs.fitting_form(next(r.motion for r in walks if r.style == "normal" and r.take == 9))
    base = traits(src).vector()
    fitted = traits(stylize_character(src, "elderly", profile=profiles["elderly"])).vector() - base
    op = traits(stylize_character(src, "old")).vector() - base
    c_fit = rs.style_change_cosine(fitted, rc.change["elderly"], rc.scale)
    assert c_fit > 0.8 and c_fit > rs.style_change_cosine(op, rc.change["elderly"], rc.scale)


def test_real_profiles_bad_files(tmp_path):
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"format": rs.PROFILES_FORMAT, "profiles": {"elderly": {"tempo": 9.0}}}))
    with pytest.raises(FormatError, match="p.json.*fields"):
        rs.real_profiles(p)
    good = rs.profile_to_dict(StyleProfile())
    p.write_text(json.dumps({"format": rs.PROFILES_FORMAT, "profiles": {"elderly": dict(good, tempo=9.0)}}))
    with pytest.raises(FormatError, match="tempo must be a number in"):
        rs.real_profiles(p)
    p.write_text("{}")
    with pytest.raises(FormatError, match="not a motions-real-profiles/1 file"):
        rs.real_profiles(p)
    assert rs.profile_from_dict(good) == StyleProfile(amplitude={"arms": 1.0, "legs": 1.0, "torso": 1.0})


# --------------------------------------------------------------------------- evaluation
STYLES = ("old", "proud", "energetic")


@pytest.fixture(scope="module")
def synthetic_set():
    """Generated 'real' data: normal takes are synthetic walks, each style's takes are the
    operator profile applied to them (takes 9 and 10 held out, as for walk)."""
    recs, held_src = [], []
    for take, (speed, cycle) in zip((1, 2, 9, 10), ((1.1, 1.05), (1.3, 1.15), (1.2, 1.1), (1.25, 1.0))):
        m = synthetic_walk(90, speed=speed, cycle_seconds=cycle)
        if take >= 9:
            held_src.append(m)
        for style in ("normal",) + STYLES:
            out = m if style == "normal" else stylize_character(m, style)
            recs.append(rs.StyleRecord(Path(f"syn_walk_{style}_{take:03d}.bvh"), "syn", "walk", style, take, out))
    return recs, held_src


def test_evaluation_known_answer(synthetic_set):
    recs, sources = synthetic_set
    real = rs.real_change(recs, "walk")
    rep = evaluate_real_styles(lambda src, prompt: stylize_character(src, prompt), sources, real)
    for s in STYLES:
        assert rep.scores[s].cosine == pytest.approx(1.0, abs=1e-9) and rep.scores[s].rank == 1
    assert rep.top1 == 1.0 and "| old | old | 1.000 | 1 |" in rep.table()
    # the prompts swapped: old's clips are proud, and the other way round
    swap = {"old": "proud", "proud": "old", "energetic": "energetic"}
    bad = evaluate_real_styles(lambda src, prompt: stylize_character(src, swap[prompt]), sources, real)
    assert bad.scores["old"].rank > 1 and bad.scores["old"].cosine < 0.5 and bad.scores["energetic"].rank == 1
    # unchanged output: no change, cosine 0
    assert evaluate_real_styles(lambda src, prompt: [src, src], sources, real).mean_cosine == 0.0
    with pytest.raises(MotionsError, match="must return a Motion"):
        evaluate_real_styles(lambda src, prompt: [], sources, real)


def test_real_vs_ours_sheet(tmp_path, synthetic_set):
    pytest.importorskip("matplotlib")
    import matplotlib.image

    from motions_training.contact_sheet import sheet_size

    recs, sources = synthetic_set
    real_take = next(r.motion for r in recs if r.style == "old" and r.take == 9)
    out = real_vs_ours_sheet(real_take, stylize_character(sources[1], "proud"), tmp_path / "s.png",
                             source=sources[1], frames=4)
    img = matplotlib.image.imread(out)
    w, h = sheet_size(3, 4, True)
    assert img.shape[:2] == (round(h * 100), round(w * 100))
