"""The runtime never imports torch, and every package folder is installed."""

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

from conftest import REPO

TORCHLESS = str(Path(__file__).with_name("torchless.py"))


def test_runtime_imports_without_torch():
    code = (
        "import importlib, pkgutil, sys\n"
        "import motions_runtime\n"
        "names = [m.name for m in pkgutil.walk_packages(motions_runtime.__path__, 'motions_runtime.')]\n"
        "for n in names:\n"
        "    importlib.import_module(n)\n"
        "assert 'torch' not in sys.modules\n"
        "print(len(names))\n"
    )
    out = subprocess.run([sys.executable, TORCHLESS, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) >= 5


def test_runtime_sources_never_mention_torch_imports():
    for path in (REPO / "runtime").rglob("*.py"):
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [node.module or ""]
            else:
                continue
            for m in mods:
                root = m.split(".")[0]
                assert root not in ("torch", "motions_training", "motions_export"), f"{path}: imports {m}"


def test_every_package_folder_is_listed_in_pyproject():
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    for import_name, folder in cfg["package-dir"].items():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / folder)
            name = ".".join((import_name,) + rel.parts)
            assert name in listed, f"{init.parent} is a package but {name!r} is not in pyproject.toml"


def test_the_wheel_ships_nothing_noncommercial(tmp_path):
    """`pip install .` is the permissive install: the wheel holds the default bundles and the
    sample data, never the non-commercial models or the profiles fitted to CC BY-NC data."""
    import subprocess
    import sys
    import zipfile

    import pytest

    # built without isolation (offline): needs the build backend in this venv (the dev
    # install has it; the torch-free runtime venvs of .ci/run do not)
    pytest.importorskip("setuptools", minversion="68", reason="no setuptools >= 68 (pyproject) in this venv")
    pytest.importorskip("wheel", reason="no wheel package in this venv to build the wheel with")
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(tmp_path), str(REPO)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("motions-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert any(n.startswith("motions_models/bundles/") for n in names)
    assert any(n.startswith("motions_data/") for n in names)
    bad = [n for n in names if "real_styles/" in n or "style-nc" in n or "bundles-nc" in n]
    assert not bad, bad[:5]
