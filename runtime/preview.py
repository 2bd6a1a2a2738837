"""``motions-runtime preview``: a contact sheet (PNG) or an animation (GIF) of clips.

``preview(path, out)`` reads every clip of a motion file (any format ``load_motions``
reads), the skinned mesh where the file is glTF and has one (else the skeleton is drawn),
and writes ``out``:

- ``.png`` / ``.jpg``: a contact sheet, one row per clip, ``frames`` evenly spaced poses;
- ``.gif`` / ``.webp``: an animation with the clips side by side (shorter clips loop).

Which clips: ``clips`` (names, in that order), else every clip of the file (at most
``MAX_CLIPS``, a warning names the rest). The file is written to a temporary file beside
``out`` and moved into place. Drawing: ``motions_runtime.render``.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Callable, Sequence

from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.fileio import atomic_path

log = logging.getLogger(__name__)

__all__ = ["preview", "SHEET_SUFFIXES", "ANIMATION_SUFFIXES", "MAX_CLIPS"]

SHEET_SUFFIXES = (".png", ".jpg", ".jpeg")
ANIMATION_SUFFIXES = (".gif", ".webp")
MAX_CLIPS = 8


class PreviewError(MotionsError):
    """A preview that cannot be made (unknown clip, output type, bad size)."""


def _select(motions: dict, clips: Sequence[str] | None, path: Path) -> list[tuple[str, object]]:
    if clips:
        missing = [c for c in clips if c not in motions]
        if missing:
            raise PreviewError(f"{path}: no clip named {', '.join(map(repr, missing))}; clips are "
                               f"{', '.join(map(repr, motions))}")
        return [(c, motions[c]) for c in clips]
    names = list(motions)
    if len(names) > MAX_CLIPS:
        log.warning("%s: %d clips, showing the first %d (name others with --clip): %s ...", path, len(names),
                    MAX_CLIPS, ", ".join(names[MAX_CLIPS:MAX_CLIPS + 4]))
        names = names[:MAX_CLIPS]
    return [(n, motions[n]) for n in names]


def _palette(pics: list) -> list:
    """GIF frames on one shared 256-colour palette (fast octree quantisation of a few frames,
    no dithering): quantising every frame on its own is the slow part of writing a GIF."""
    from PIL import Image

    sample = pics[:: max(1, len(pics) // 4)][:4]
    w, h = sample[0].size
    strip = Image.new("RGB", (w, h * len(sample)))
    for k, p in enumerate(sample):
        strip.paste(p, (0, k * h))
    pal = strip.quantize(colors=255, method=Image.Quantize.FASTOCTREE)
    return [p.quantize(palette=pal, dither=Image.Dither.NONE) for p in pics]


def preview(path: str | os.PathLike, out: str | os.PathLike, *, clips: Sequence[str] | None = None,
            frames: int = 8, size: int | None = None, view: str = "three-quarter", skeleton: bool = False,
            mesh: bool = True, fps: float | None = None, title: str | None = None,
            progress: Callable[[int, int], None] | None = None) -> Path:
    """Draw clips of a motion file into a PNG contact sheet or a GIF (module docstring).

    Args:
        path: the motion file (.glb/.gltf with or without a mesh, .bvh, DeepMimic, egg).
        out: the picture to write; its suffix chooses sheet or animation.
        clips: clip names, or None for every clip.
        frames: poses per row of a sheet.
        size: cell size in pixels (default 200 for sheets, 240 for animations).
        view: ``"three-quarter"``, ``"side"`` or ``"front"`` (``render.VIEWS``).
        skeleton: draw the skeleton over the mesh.
        mesh: False draws the skeleton even where the file has a mesh.
        fps: animation frame rate (default the first clip's, at most 30).
        title: text above a sheet (default: the file name).
        progress: ``progress(done, total)`` while drawing.

    Returns:
        the written path.

    Raises:
        PreviewError: unknown clip names, an unknown output suffix, a bad size.
        FormatError: the file cannot be read, or ``out`` cannot be written.
    """
    from motions_runtime import render
    from motions_runtime.formats import load_motions

    path, out = Path(path), Path(out)
    suffix = out.suffix.lower()
    if suffix not in SHEET_SUFFIXES + ANIMATION_SUFFIXES:
        raise PreviewError(f"{out}: the output must end in one of {', '.join(SHEET_SUFFIXES + ANIMATION_SUFFIXES)}")
    if size is not None and not 16 <= int(size) <= 2048:
        raise PreviewError(f"size must be 16..2048 pixels, got {size}")
    if out.resolve() == path.resolve():
        raise PreviewError(f"{out}: the output would overwrite the input")
    motions = load_motions(path)
    chosen = _select(motions, clips, path)
    skinned = None
    if mesh and path.suffix.lower() in (".glb", ".gltf"):
        from motions_runtime.formats.gltf_mesh import read_skinned_mesh

        skinned = read_skinned_mesh(path)
        if skinned is None:
            log.info("%s: no skinned mesh; drawing the skeleton", path)
    if suffix in SHEET_SUFFIXES:
        img = render.contact_sheet_image(chosen, mesh=skinned, frames=frames, cell=int(size or 200), view=view,
                                         skeleton=skeleton, title=path.name if title is None else title,
                                         progress=progress)
        pics, kw = [img], {}
    else:
        pics, out_fps = render.animation_frames(chosen, mesh=skinned, cell=int(size or 240), view=view,
                                                skeleton=skeleton, fps=fps, progress=progress)
        if suffix == ".gif":
            pics = _palette(pics)
        kw = dict(save_all=True, append_images=pics[1:], duration=int(round(1000.0 / out_fps)), loop=0)
    fmt = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".gif": "GIF", ".webp": "WEBP"}[suffix]
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(out) as tmp, open(tmp, "wb") as fh:
            pics[0].save(fh, format=fmt, **kw)
    except OSError as e:
        raise FormatError(out, f"cannot write the preview: {e}") from e
    log.info("preview %s: %d clip(s) from %s", out, len(chosen), path)
    return out
