"""Where shipped files come from (motions_runtime.paths): package data, the environment, a
checkout; and no library module assumes the repository's layout."""

from __future__ import annotations

import re

from conftest import REPO
from motions_runtime import paths


def test_shipped_files_are_found_as_package_data():
    assert (REPO / "models" / "bundles").resolve() in [p.resolve() for p in paths.bundle_dirs()]
    enc = paths.shipped_encoders_dir()
    assert enc is not None and (enc / "manifest.json").is_file()
    assert (paths.data_dir() / "characters" / "wuson" / "Testwuson.glb").is_file()
    for pkg in (paths.MODELS_PACKAGE, paths.ENCODERS_PACKAGE, paths.DATA_PACKAGE):
        assert paths.package_dir(pkg) is not None, pkg
    assert paths.checkout_root() == REPO


def test_environment_comes_first_and_missing_folders_are_dropped(tmp_path, monkeypatch):
    (tmp_path / "mine").mkdir()
    monkeypatch.setenv("MOTIONS_MODELS", f"{tmp_path / 'mine'}:{tmp_path / 'absent'}")
    monkeypatch.setenv("MOTIONS_ENCODERS", str(tmp_path / "mine"))
    monkeypatch.setenv("MOTIONS_DATA", str(tmp_path / "data"))
    b = paths.bundle_dirs()
    assert b[0] == tmp_path / "mine" and tmp_path / "absent" not in b and len(b) == 2
    assert paths.encoders_dirs()[0] == tmp_path / "mine"
    assert paths.data_dir() == tmp_path / "data"  # $MOTIONS_DATA replaces the shipped data


def test_no_library_module_assumes_the_repository_layout():
    pattern = re.compile(r"__file__\)\.resolve\(\)\.parents\[|parents\[1\]\s*/\s*\"(models|data|encoders)")
    for folder in ("runtime", "training", "export"):
        for path in (REPO / folder).rglob("*.py"):
            if path.name == "paths.py":
                continue
            assert not pattern.search(path.read_text()), f"{path}: use motions_runtime.paths"


def test_project_paths_are_taken_from_the_checkout(tmp_path):
    assert paths.project_path("models/bundles") == REPO / "models" / "bundles"
    assert paths.project_path(tmp_path) == tmp_path  # absolute paths are kept
    assert paths.shared_data_dir() == REPO.parent / "shared" / "data"


def test_library_modules_do_not_import_a_cli():
    """The CLIs import the library, never the other way round (no import circle)."""
    pattern = re.compile(r"from motions_\w+\.(?:evaluation\.)?cli import|import motions_\w+(?:\.evaluation)?\.cli\b")
    for folder in ("runtime", "training", "export"):
        for path in (REPO / folder).rglob("*.py"):
            if path.name != "cli.py":
                assert not pattern.search(path.read_text()), f"{path}: imports a CLI module"
