"""How the torch-free runtime and its packages reach Blender's Python (no ``bpy`` here).

Search order, put on ``sys.path`` by :func:`activate` (front first):

1. ``<add-on>/vendor``: what "Install dependencies" wrote there
   (``python -m pip install --target <add-on>/vendor`` of :data:`REQUIREMENTS`);
2. the "site-packages" folder of the preferences (e.g. a Python 3.11 venv's
   ``lib/python3.11/site-packages`` that has them already: the offline way);
3. the motions checkout of the preferences: its ``runtime/`` folder is imported as
   ``motions_runtime`` (a checkout names the folder ``runtime``, the package
   ``motions_runtime``), so the bundles and encoders of that checkout are found too.

A ``motions`` package installed in 1 or 2 (``pip install <motions wheel>``) needs no
checkout. Folders are appended after Blender's own paths (``sys.path.append``), never in
front of them, so Blender's bundled modules win; ``.pth`` files are not run.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import os
import subprocess
import sys
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["REQUIREMENTS", "MODULES", "DependencyError", "vendor_dir", "activate", "missing", "pip_command",
           "install"]

#: what the runtime needs (pyproject.toml's ``dependencies``)
REQUIREMENTS = ("numpy>=1.24,<3", "onnxruntime>=1.17,<2", "pygltflib>=1.16,<2", "tokenizers>=0.15,<2")
#: their import names, in the order above
MODULES = ("numpy", "onnxruntime", "pygltflib", "tokenizers")


class DependencyError(RuntimeError):
    """The runtime or one of its packages cannot be imported or installed; the message
    says which and what to do, in one line."""


def vendor_dir() -> Path:
    """``<add-on folder>/vendor``, where "Install dependencies" writes."""
    return Path(__file__).resolve().parent / "vendor"


def _add_path(p: Path) -> None:
    s = os.fspath(p)
    if p.is_dir() and s not in sys.path:
        sys.path.append(s)


def activate(site_packages: str = "", checkout: str = "") -> None:
    """Put the dependency folders on ``sys.path`` (module docstring) and, if
    ``motions_runtime`` is not importable but ``checkout`` holds ``runtime/__init__.py``,
    import that folder as ``motions_runtime``.

    Raises:
        DependencyError: ``checkout`` is given and has no ``runtime/__init__.py``.
    """
    _add_path(vendor_dir())
    if site_packages.strip():
        _add_path(Path(site_packages).expanduser())
    importlib.invalidate_caches()
    if "motions_runtime" in sys.modules or importlib.util.find_spec("motions_runtime") is not None:
        return
    if not checkout.strip():
        return
    init = Path(checkout).expanduser() / "runtime" / "__init__.py"
    if not init.is_file():
        raise DependencyError(f"{checkout}: not a motions checkout (no runtime/__init__.py)")
    spec = importlib.util.spec_from_file_location("motions_runtime", init,
                                                  submodule_search_locations=[os.fspath(init.parent)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["motions_runtime"] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules["motions_runtime"]
        raise


def missing() -> list[str]:
    """The import names among :data:`MODULES` and ``motions_runtime`` that cannot be
    found on the current ``sys.path``."""
    out = [m for m in MODULES if importlib.util.find_spec(m) is None]
    if "motions_runtime" not in sys.modules and importlib.util.find_spec("motions_runtime") is None:
        out.append("motions_runtime")
    return out


def pip_command(python: str, target: Path, wheels: str = "") -> list[str]:
    """``python -m pip install --target TARGET`` of :data:`REQUIREMENTS`; with ``wheels``
    (a folder of ``.whl`` files) offline: ``--no-index --find-links WHEELS``."""
    cmd = [python, "-m", "pip", "install", "--disable-pip-version-check", "--upgrade", "--target", os.fspath(target)]
    if wheels.strip():
        cmd += ["--no-index", "--find-links", os.fspath(Path(wheels).expanduser())]
    return cmd + list(REQUIREMENTS)


def install(python: str | None = None, wheels: str = "", timeout: float = 900.0) -> Path:
    """Install :data:`REQUIREMENTS` into :func:`vendor_dir` with Blender's Python
    (``sys.executable``; pip is bootstrapped with ``ensurepip`` when absent).

    Raises:
        DependencyError: pip failed (offline without ``wheels``, a missing wheel, no pip);
            the message holds pip's last line and the two offline ways.
    """
    python = python or sys.executable
    target = vendor_dir()
    target.mkdir(parents=True, exist_ok=True)
    if subprocess.run([python, "-m", "pip", "--version"], capture_output=True).returncode != 0:
        subprocess.run([python, "-m", "ensurepip", "--user"], capture_output=True)
    cmd = pip_command(python, target, wheels)
    log.info("installing the runtime's packages: %s", " ".join(cmd))
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise DependencyError(f"{python}: could not run pip: {e}") from None
    if r.returncode != 0:
        last = next((ln for ln in reversed((r.stderr or r.stdout).splitlines()) if ln.strip()), "no output")
        raise DependencyError(f"pip could not install {', '.join(MODULES)} ({last.strip()[:200]}); offline, set "
                              f"'Wheel folder' to a folder of their wheels, or 'Site-packages' to a Python "
                              f"{sys.version_info.major}.{sys.version_info.minor} site-packages that has them")
    importlib.invalidate_caches()
    _add_path(target)
    return target
