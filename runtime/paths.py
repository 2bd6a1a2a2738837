"""Where the runtime's shipped files come from: default bundles, prompt encoders, sample data.

The one place that decides it; no other module assumes the repository's layout.

Each kind of file ships as package data of its own top-level package, so an installed
wheel, an editable install and a source checkout all find it the same way:

============  =====================  ==============================  =====================
what          package (folder)       environment                     search order
============  =====================  ==============================  =====================
bundles       ``motions_models``     ``$MOTIONS_MODELS``             env, package, checkout
              (``models/bundles``)   (``os.pathsep``-separated)
encoders      ``motions_encoders``   ``$MOTIONS_ENCODERS``           env, package, checkout
              (``encoders/``)        (``os.pathsep``-separated)
sample data   ``motions_data``       ``$MOTIONS_DATA`` (one folder)  env, else package, else
              (``data/``)                                            checkout
============  =====================  ==============================  =====================

The environment comes first so that a user's own bundle (say, a retrained Wuson) wins over
the shipped one of the same character; encoders are matched by their id, so their order
does not change which one is used. The *checkout* is the source tree this module was
imported from when it is a motions checkout (a folder above ``runtime/`` that holds this
project's ``pyproject.toml``); it covers running from a tree that was never installed.
Every function returns paths that exist; none of them creates anything.
"""

from __future__ import annotations

import importlib.util
import os
from functools import lru_cache
from pathlib import Path

MODELS_ENV = "MOTIONS_MODELS"
ENCODERS_ENV = "MOTIONS_ENCODERS"
DATA_ENV = "MOTIONS_DATA"

#: top-level packages that hold the shipped files (pyproject.toml maps them to folders)
MODELS_PACKAGE = "motions_models"
ENCODERS_PACKAGE = "motions_encoders"
DATA_PACKAGE = "motions_data"

__all__ = [
    "DATA_ENV", "ENCODERS_ENV", "MODELS_ENV", "bundle_dirs", "checkout_root", "data_dir", "data_dirs",
    "encoders_dirs", "package_dir", "project_path", "project_root", "shared_data_dir", "shipped_encoders_dir",
]


def package_dir(name: str) -> Path | None:
    """The folder of an installed (or editable) top-level package, or None if it is not
    importable. The package is not imported (its spec is enough)."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for loc in spec.submodule_search_locations:
        p = Path(loc)
        if p.is_dir():
            return p
    return None


@lru_cache(maxsize=1)
def checkout_root() -> Path | None:
    """The motions source checkout this module runs from (the folder whose ``runtime/``
    holds this very file, beside this project's ``pyproject.toml``), or None: an installed
    wheel lives in site-packages, even when that lies inside a checkout's venv."""
    here = Path(__file__).resolve()
    root = here.parent.parent
    py = root / "pyproject.toml"
    if here.parent.name != "runtime" or not py.is_file():
        return None
    try:
        text = py.read_text(encoding="utf-8")
    except OSError:
        return None
    return root if 'name = "motions"' in text else None


def project_root() -> Path:
    """Where a developer's relative paths (runs/, docs/, models/style, ../shared) are taken
    from: the checkout, else the current directory (training and export need a checkout)."""
    root = checkout_root()
    return root if root is not None else Path.cwd()


def project_path(p: str | os.PathLike) -> Path:
    """A path as stored in run configs and protocols: relative ones are taken from
    :func:`project_root`, absolute ones are returned unchanged."""
    q = Path(p)
    return q if q.is_absolute() else project_root() / q


def shared_data_dir() -> Path:
    """The developers' shared data folder, ``shared/data`` beside the project root (the
    larger style sources and characters that do not ship). May not exist: callers check."""
    return project_root().parent / "shared" / "data"


def _env_dirs(var: str) -> list[Path]:
    return [Path(p) for p in os.environ.get(var, "").split(os.pathsep) if p.strip()]


def _uniq(paths: list[Path]) -> list[Path]:
    out, seen = [], set()
    for p in paths:
        try:
            r = p.resolve()
            if not p.is_dir():  # a name too long for the file system raises here
                continue
        except (OSError, RuntimeError):  # RuntimeError: resolve() of a symbolic link loop (Python < 3.13)
            continue
        if r not in seen:
            seen.add(r)
            out.append(p)
    return out


def _shipped(package: str, *sub: str) -> list[Path]:
    out = []
    pkg = package_dir(package)
    if pkg is not None:
        out.append(pkg.joinpath(*sub))
    root = checkout_root()
    if root is not None:
        folder = {MODELS_PACKAGE: "models", ENCODERS_PACKAGE: "encoders", DATA_PACKAGE: "data"}[package]
        out.append(root.joinpath(folder, *sub))
    return out


def bundle_dirs() -> list[Path]:
    """Folders searched for default bundles, in order (module docstring); each is a bundle
    or holds bundles. Only existing folders are listed."""
    return _uniq(_env_dirs(MODELS_ENV) + _shipped(MODELS_PACKAGE, "bundles"))


def encoders_dirs() -> list[Path]:
    """Folders searched for an encoders directory with a bundle's id, in order (module
    docstring). Only existing folders are listed."""
    return _uniq(_env_dirs(ENCODERS_ENV) + _shipped(ENCODERS_PACKAGE))


def shipped_encoders_dir() -> Path | None:
    """The encoders directory that ships with this package (None if it is missing)."""
    dirs = _uniq(_shipped(ENCODERS_PACKAGE))
    return dirs[0] if dirs else None


def data_dirs() -> list[Path]:
    """The shipped sample-data folder(s) (package, then checkout), existing only."""
    return _uniq(_shipped(DATA_PACKAGE))


def data_dir() -> Path:
    """The sample data: ``$MOTIONS_DATA`` if set (it replaces the shipped data), else the
    shipped folder. May not exist when neither is there (callers report it)."""
    env = os.environ.get(DATA_ENV, "").strip()
    if env:
        return Path(env)
    dirs = data_dirs()
    return dirs[0] if dirs else Path(DATA_PACKAGE)
