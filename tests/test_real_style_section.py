"""The "Real styles" section (motions-eval real-style) on the committed spearman bundle:
two seeds, two styles, short clips, two sampler steps; skipped without the Bandai-Namco data."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from motions_runtime.errors import FormatError
from motions_runtime.paths import project_root

from motions_training.real_styles import default_folder

pytestmark = pytest.mark.skipif(not default_folder().is_dir(), reason="no Bandai-Namco data in ../shared/data")

ROOT = project_root()
BUNDLE = ROOT / "models" / "bundles" / "spearman-walk"
CHARACTER = ROOT / "data" / "characters" / "zeroad" / "human_male_spearman.glb"
STYLES = ("active", "elderly")
ARGS = ["real-style", "--bundle", f"{BUNDLE}:{CHARACTER}", "--seeds", "2", "--styles", *STYLES, "--frames", "16",
        "--steps", "2", "--no-plant-feet", "--retrieval-contents", "walk"]
OTHER = {"command": "motions-eval --quick", "rows": [{"a": 1}], "mean_rank": {"motions": 1.5}}
MD = "# Evaluation\n\n## Human (canonical) sources\n\ntable\n\n## Discussion\n\ntext\n"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from motions_training.evaluation.cli import main

    docs = tmp_path_factory.mktemp("docs")
    (docs / "results.json").write_text(json.dumps(OTHER))
    (docs / "results.md").write_text(MD)
    assert main(ARGS + ["--docs", str(docs)]) == 0
    return docs, json.loads((docs / "results.json").read_text())


def test_section_json(run):
    from motions_training.evaluation.real_style_section import GATES, NEUTRAL_PROMPTS
    from motions_training.style_library import REAL_STYLES

    docs, doc = run
    for k, v in OTHER.items():                       # the merge keeps every other key as it was
        assert doc[k] == v
    res = doc["real_style"]
    assert {"command", "date", "machine", "data", "config", "scale", "real_change_sd", "bundles"} <= set(res)
    assert res["command"].startswith("motions-eval real-style --bundle")
    assert len(res["real_change_sd"]) == 6 and res["data"]["takes"] == 70
    b = res["bundles"]["spearman-walk"]
    assert b["bank"] == "operators" and b["settings"]["seeds"] == 2 and b["settings"]["frames"] == 16
    for kind, n_prompts in (("text", 1 + len(REAL_STYLES["active"].held_out_labels)), ("motion", 2)):
        assert tuple(b[kind]) == STYLES
        for style, s in b[kind].items():
            assert -1.0 <= s["cosine"] <= 1.0 and s["rank"] in range(1, 7)
            assert len(s["per_prompt"]) == n_prompts and s["clips"] == 2 * n_prompts
            assert set(s["ours_sd"]) == set(res["scale"])
    assert [p for p in b["motion"]["elderly"]["prompts"]] == ["dataset-2_walk_elderly_009.bvh",
                                                              "dataset-2_walk_elderly_010.bvh"]
    assert set(b["neutral"]) == set(NEUTRAL_PROMPTS)
    assert all(v["max_sd"] >= 0 and v["within"] == (v["max_sd"] <= 0.5) for v in b["neutral"].values())
    mr, tr = b["retrieval"]["motion"], b["retrieval"]["text"]
    assert mr["total"] == 6 and {t["style"] for t in mr["takes"]} == {"active", "elderly", "normal"}
    assert tr["phrases"] == 3 * len(REAL_STYLES["active"].held_out_labels) and tr["styles"] == 3
    assert set(b["gates"]) == set(GATES)
    assert all(0 <= g["value"] <= g["of"] and g["pass"] == (g["value"] >= g["need"]) for g in b["gates"].values())
    for style in STYLES:
        png = docs / b["sheets"][style]
        assert png.name == f"real-style-spearman-walk-{style}.png" and png.read_bytes()[:4] == b"\x89PNG"


def test_section_md_replaced_not_duplicated(run):
    from motions_training.evaluation.real_style_section import SECTION_TITLE, write_section

    docs, doc = run
    md = (docs / "results.md").read_text()
    assert md.count(SECTION_TITLE) == 1 and md.startswith(MD.rstrip("\n"))
    assert "| spearman-walk | operators |" in md
    work = docs / "again"
    work.mkdir()
    shutil.copy(docs / "results.json", work / "results.json")
    (work / "results.md").write_text(md + "\n## Later\n\nkept\n")
    res = {k: v for k, v in doc["real_style"].items() if k not in ("command", "date", "machine", "seconds")}
    write_section(res, work, command="motions-eval real-style again")
    again = (work / "results.md").read_text()
    assert again.count(SECTION_TITLE) == 1 and "motions-eval real-style again" in again
    assert again.index("## Discussion") < again.index(SECTION_TITLE) < again.index("## Later")
    assert again.endswith("## Later\n\nkept\n") and json.loads((work / "results.json").read_text())["rows"] == OTHER["rows"]


def test_samples_are_what_stylize_gives():
    """The section's sampler (encoders and graphs loaded once) gives the bytes of stylize()."""
    from motions_runtime.prompt_encoding import Prompt
    from motions_runtime.stylize import stylize
    from motions_training.evaluation.real_style_section import SectionConfig, _Sampler, parse_bundle_arg

    spec = parse_bundle_arg(str(BUNDLE))
    assert spec.character.resolve() == CHARACTER.resolve()
    ours = _Sampler(spec, SectionConfig(seeds=2, frames=16, steps=2, plant_feet=False)).sample(Prompt.text("elderly"))
    ref = stylize(CHARACTER, BUNDLE, Prompt.text("elderly"), frames=16, variations=2, seed=0, steps=2,
                  plant_feet=False)
    for a, b in zip(ours, ref, strict=True):
        np.testing.assert_array_equal(a.local_rot, b.local_rot)
        np.testing.assert_array_equal(a.root_pos, b.root_pos)


def test_merge_section_and_bad_inputs(tmp_path):
    from motions_training.evaluation.real_style_section import (RealStyleSectionError, merge_section,
                                                                parse_bundle_arg, write_section)

    sec = "## Real styles\n\nnew\n"
    assert merge_section("# T\n\n## A\n\na\n", sec) == "# T\n\n## A\n\na\n\n## Real styles\n\nnew\n"
    assert merge_section("# T\n\n## Real styles\n\nold\n\n## B\n\nb\n", sec) == "# T\n\n## Real styles\n\nnew\n\n## B\n\nb\n"
    assert merge_section("", sec) == sec
    with pytest.raises(RealStyleSectionError, match="no such bundle directory"):
        parse_bundle_arg(str(tmp_path / "missing"))
    with pytest.raises(RealStyleSectionError, match="character file not found"):
        parse_bundle_arg(f"{BUNDLE}:{tmp_path / 'none.glb'}")
    (tmp_path / "results.json").write_text("[1, 2]")
    with pytest.raises(FormatError, match="not a JSON object"):
        write_section({"bundles": {}}, tmp_path, command="x")
    assert not (tmp_path / "results.md").exists()


def test_matching_engine_row_moves_the_real_way():
    """The training-free engine beside the non-commercial human bundle: elderly through its
    fitted real profile moves like the real elderly takes (the profiles' own held-out cosine
    is 0.61-0.99, docs/evaluation.md)."""
    from motions_training.evaluation import real_style_section as R

    spec = R.parse_bundle_arg(f"{ROOT / 'models/bundles-nc/canonical-human-walk'}:"
                              f"{ROOT / 'models/bundles-nc/characters/canonical_human_walk.glb'}", "matching")
    cfg = R.SectionConfig(seeds=2, styles=("elderly",), retrieval_contents=("walk",), sheets=False)
    res = R.measure_real_styles([spec], cfg)
    b = res["bundles"]["canonical-human-walk (matching)"]
    assert b["engine"] == "matching" and b["bank"] == "real styles"
    assert b["text"]["elderly"]["cosine"] > 0.6 and b["text"]["elderly"]["rank"] == 1
    assert b["retrieval"]["motion"]["hits"] == b["retrieval"]["motion"]["total"]   # by their traits
