"""The bundled data listing (``motions-runtime data``) and the extension-dispatching loader."""

import pytest

from motions_runtime.catalog import bundled_data_dir, list_data
from motions_runtime.cli import main
from motions_runtime.errors import FormatError
from motions_runtime.formats import load_motion, load_motions


def test_bundled_data_lists_every_family():
    rows = list_data()
    by = {(r.file, r.clip): r for r in rows}
    assert by[("human/cmu/01_01.bvh", "01_01")].frames == 2752
    assert by[("human/cmu/01_01.bvh", "01_01")].fps == 120
    assert by[("characters/wuson/Testwuson.glb", "Wuson_Walk")].joints == 37
    assert by[("characters/panda/panda-walk4.egg.pz", "panda-walk4")].frames == 61
    assert by[("quadruped/laikago/laikago_walk.txt", "laikago_walk")].frames == 21
    assert sum(r.file.startswith("human/deepmimic/") for r in rows) == 20
    assert len({r.file for r in rows if r.file.startswith("characters/zeroad/")}) == 13


def test_descriptions_and_trait_tables_are_not_read_as_clips(tmp_path):
    """A character's .txt description and the real styles' JSON tables are not DeepMimic
    clips: skipped without a word, while a broken DeepMimic clip is still reported."""
    skipped = []
    list_data(skipped=skipped)
    assert not [f for f, _ in skipped if f.startswith("real_styles/") or f.endswith("BCN_Epileptic.txt")]
    (tmp_path / "notes.txt").write_text("a character made of three meshes\n")
    (tmp_path / "table.json").write_text('{"format": "motions-real-traits/1", "styles": []}')
    (tmp_path / "broken.txt").write_text('{"Loop": "wrap", "Frames": [[0.1, 1.0]]}')
    skipped = []
    assert list_data(tmp_path, skipped=skipped) == []
    assert [f for f, _ in skipped] == ["broken.txt"]


def test_data_cli_prints_a_table(capsys):
    assert main(["data"]) == 0
    out = capsys.readouterr().out
    assert "Wuson_Walk" in out and "01_01" in out and "clips in" in out
    assert main(["data", "--root", "/nonexistent/folder"]) == 2


def test_load_motion_by_name_and_range():
    p = bundled_data_dir() / "characters" / "minetest" / "mt_character.glb"
    clips = load_motions(p)
    name = next(iter(clips))
    walk = load_motion(p, f"{name}[168:188]")
    assert walk.num_frames == 20
    with pytest.raises(FormatError, match="no animation named"):
        load_motion(p, "Dance")


def test_unsupported_and_missing_files(tmp_path):
    bad = tmp_path / "x.fbx"
    bad.write_bytes(b"\0")
    with pytest.raises(FormatError, match="unsupported"):
        load_motions(bad)
    with pytest.raises(FormatError, match="not found"):
        load_motions(tmp_path / "missing.bvh")
