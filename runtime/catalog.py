"""The bundled sample data: what is there, with joints, frames, fps and durations, and which
bundle (a trained model, ``stylize.find_bundle``) each character has."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from motions_runtime import paths
from motions_runtime.errors import MotionsError
from motions_runtime.formats import MOTION_SUFFIXES, _suffix, load_motions

log = logging.getLogger(__name__)


def bundled_data_dir() -> Path:
    """``$MOTIONS_DATA`` if set, else the sample data that ships with the package
    (:func:`motions_runtime.paths.data_dir`)."""
    return paths.data_dir()


@dataclass(frozen=True)
class ClipInfo:
    file: str          # relative to the data root
    kind: str          # "character" (skinned glTF) or "clip"
    clip: str
    joints: int
    frames: int
    fps: float
    bundle: str | None = None  # a character's trained bundle (its folder name), None: none fits


    @property
    def seconds(self) -> float:
        return (self.frames - 1) / self.fps


def _head(p: Path, n: int = 200) -> bytes:
    with open(p, "rb") as f:
        return f.read(n)


def _is_deepmimic(p: Path) -> bool:
    """Whether a .json / .txt file looks like a DeepMimic clip: a JSON object with a
    ``"Frames"`` key near its start (``{"Loop": ..., "Frames": [[...], ...]}``)."""
    head = _head(p, 4096)
    return head.lstrip().startswith(b"{") and b'"Frames"' in head


def list_data(root: Path | None = None, skipped: list[tuple[str, str]] | None = None) -> list[ClipInfo]:
    """Every readable motion in ``root`` (default: ``bundled_data_dir()``). Files that are
    not motions (licenses, model eggs without tables, URDFs) are skipped; a motion file
    that fails to load (any ``MotionsError`` or ``OSError``) is logged and skipped, and
    appended to ``skipped`` as (file relative to root, one-line reason) when given."""
    from motions_runtime.stylize import NoBundleError, find_bundle

    root = Path(root or bundled_data_dir())
    out: list[ClipInfo] = []
    for p in sorted(root.rglob("*")):
        if not p.is_file() or _suffix(p) not in MOTION_SUFFIXES:
            continue
        if _suffix(p) in (".egg", ".egg.pz") and "model" in p.name.lower():
            continue
        if _suffix(p) == ".txt" and p.name.upper().startswith(("LICENSE", "README")) or p.name.endswith("-api.txt"):
            continue
        rel = str(p.relative_to(root))
        try:
            if _suffix(p) in (".json", ".txt") and not _is_deepmimic(p) or p.name.endswith(("characters.json", "clips.json")):
                continue    # a description, a table of traits or profiles: not a DeepMimic clip
            clips = load_motions(p)
        except (MotionsError, OSError) as e:
            log.info("skipping %s: %s", p, e)
            if skipped is not None:
                skipped.append((rel, getattr(e, "problem", None) or str(e)))
            continue
        kind = "character" if _suffix(p) in (".glb", ".gltf") else "clip"
        bundle = None
        if kind == "character" and clips:
            try:
                bundle = find_bundle(next(iter(clips.values())).skeleton, p.name).name
            except NoBundleError:
                pass
        for name, m in clips.items():
            out.append(ClipInfo(rel, kind, name, m.skeleton.num_joints, m.num_frames, m.fps, bundle))
    return out
