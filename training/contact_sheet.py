"""Contact sheets: a PNG of stick-figure poses, one row per labelled motion.

``contact_sheet(rows, path)`` draws ``frames`` poses evenly spaced over each clip, left to
right, one row per motion, the row's label on the left and ``#frame  time`` under each
pose. It is for looking at what a model produced next to its source (source / stylized /
content rows) without a 3-D viewer. numpy + matplotlib (Agg) only, no torch.

Drawing choices:

- Projection (``view``). Up is world +Y. The character's left-right axis ``L`` (unit,
  horizontal) is estimated per motion by ``view_axes`` (``motions_runtime.render``, the one
  implementation, shared with ``motions-runtime preview``): (1) if the per-frame centroid of
  the joints travels (its horizontal spread along the first principal axis exceeds
  ``TRAVEL_FRACTION`` of the body size), forward is that principal axis (PCA of the XZ
  travel), signed along the travel, and ``L`` is perpendicular to it; (2) else the
  left-minus-right offset of the ``body_parts`` limb groups, averaged over the clip's
  frames (the skeleton's left-right extent as posed; it follows a clip that turns the
  whole character); (3) else +X (glTF's convention: faces +Z, left = +X). Forward
  ``F = L x up``. ``"side"`` puts ``F`` to the right of the screen (a walk goes left to
  right, seen from its right side); ``"front"`` puts ``L`` to the right (seen from the
  front, the character's left on the viewer's right).
- Placement. Each pose is centred horizontally on its own joint centroid (the root travel
  is removed, so a long walk stays in its cell); the vertical position is the true world
  height, so jumps, crouches and bobbing show.
- Scale. One scale per row, from that motion's whole-clip extent (height range and the
  widest centred pose), so poses along a row are comparable; rows are scaled separately.
- Colour. Bones take the colour of their child joint's body part (``body_parts``): left
  limbs blue, right limbs red, torso dark grey, props light grey; one colour when the body
  parts cannot be found.

The PNG is written with ``motions_runtime.fileio.atomic_path`` (a temporary file in the
target directory, moved into place): an existing file is replaced only when the whole sheet
was rendered.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.fileio import atomic_path
from motions_runtime.motion import Motion
from motions_runtime.render import PART_COLOURS, PLAIN_COLOUR, PROP_COLOUR, TRAVEL_FRACTION, view_axes  # noqa: F401
from motions_runtime.render import drawn_bones, figure_joints, joint_colours

log = logging.getLogger(__name__)

VIEWS: tuple[str, ...] = ("side", "front")

# Layout, in inches (pixels = inches * dpi; ``savefig`` is called without a tight bbox).
CELL_IN = 1.25  # width and height of one pose cell
TEXT_IN = 0.25  # space under each row for the frame labels
LABEL_IN = 1.5  # row-label column on the left
TOP_IN = 0.1  # top margin without a title
TITLE_IN = 0.4  # top band with a title
MARGIN = 0.06  # fraction of a cell left empty on each side of a pose

def sheet_size(n_rows: int, frames: int, title: bool) -> tuple[float, float]:
    """Figure size (width, height) in inches of a sheet of ``n_rows`` x ``frames`` cells."""
    top = TITLE_IN if title else TOP_IN
    return LABEL_IN + frames * CELL_IN, top + n_rows * (CELL_IN + TEXT_IN)


def _check_rows(rows: Sequence[tuple[str, Motion]]) -> list[tuple[str, Motion]]:
    try:
        rows = list(rows)
    except TypeError:
        raise MotionsError(f"rows must be a sequence of (label, Motion), got {type(rows).__name__}") from None
    if not rows:
        raise MotionsError("a contact sheet needs at least one row")
    out = []
    for k, row in enumerate(rows):
        if not (isinstance(row, tuple) and len(row) == 2 and isinstance(row[1], Motion)):
            raise MotionsError(f"row {k} must be a (label, Motion) tuple, got {type(row).__name__}")
        out.append((str(row[0]), row[1]))
    return out


def _row_poses(motion: Motion, frames: int, view: str) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices (frames,) and the projected, centred, row-normalised poses
    (frames, J, 2) in cell units: x in [-0.5, 0.5] around the cell centre, y in [0, 1]."""
    pos = motion.positions()  # (F, J, 3)
    fwd, left, how = view_axes(motion)
    h_axis = fwd if view == "side" else left
    log.debug("contact sheet %r: %s view, forward %s (%s)", motion.name, view, np.round(fwd, 3), how)
    real = figure_joints(motion.skeleton)              # helpers are not drawn, so not fitted either
    h = pos @ h_axis  # (F, J)
    h = h - h[:, real].mean(axis=1, keepdims=True)  # centre each pose horizontally
    v = pos[..., 1]
    half_w = float(np.abs(h[:, real]).max())
    v0, v1 = float(v[:, real].min()), float(v[:, real].max())
    usable = 1.0 - 2.0 * MARGIN
    span = max(2.0 * half_w, v1 - v0, 1e-9)
    s = usable / span
    idx = np.unique(np.round(np.linspace(0, motion.num_frames - 1, frames)).astype(np.int64))
    if len(idx) < frames:  # fewer clip frames than cells: repeat frames, still evenly spaced
        idx = np.round(np.linspace(0, motion.num_frames - 1, frames)).astype(np.int64)
    y = MARGIN + (v[idx] - v0) * s + 0.5 * (usable - (v1 - v0) * s)  # vertically centred range
    x = h[idx] * s
    return idx, np.stack([x, y], axis=-1)


def contact_sheet(rows: Sequence[tuple[str, Motion]], path: str | os.PathLike, *, frames: int = 8,
                  title: str | None = None, view: str = "side", dpi: int = 100) -> Path:
    """Write a PNG contact sheet of stick-figure poses, one row per labelled motion.

    Args:
        rows: ``(label, motion)`` pairs, drawn top to bottom.
        path: the PNG to write (its parent directory is created; an existing file is
            replaced atomically, and only on success).
        frames: poses per row (>= 1), evenly spaced from the first to the last frame.
        title: optional text above the sheet.
        view: ``"side"`` (forward to the right) or ``"front"`` (character's left to the
            right); see the module docstring for how the axes are estimated.
        dpi: pixels per inch; the image is ``sheet_size(len(rows), frames, title) * dpi``.

    Returns:
        the written path.

    Raises:
        MotionsError: no rows, a row that is not ``(str, Motion)``, ``frames < 1``, an
            unknown ``view`` or a non-positive ``dpi``; ``FormatError`` when the file cannot
            be written.
    """
    rows = _check_rows(rows)
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise MotionsError(f"frames must be an integer >= 1, got {frames!r}")
    frames = int(frames)
    if view not in VIEWS:
        raise MotionsError(f"unknown view {view!r}; expected one of {', '.join(VIEWS)}")
    if isinstance(dpi, bool) or not isinstance(dpi, (int, float, np.integer, np.floating)) or not dpi > 0:
        raise MotionsError(f"dpi must be a positive number, got {dpi!r}")
    path = Path(path)

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:  # never switch a backend pyplot already runs on
        matplotlib.use("Agg")  # (the sheet is drawn on a bare Figure, so it needs no pyplot)
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    w_in, h_in = sheet_size(len(rows), frames, title is not None)
    top = TITLE_IN if title is not None else TOP_IN
    fig = Figure(figsize=(w_in, h_in), dpi=dpi, facecolor="white")  # no pyplot state to leak
    try:
        if title is not None:
            fig.text(0.5, 1.0 - 0.5 * TITLE_IN / h_in, title, ha="center", va="center", fontsize=12)
        for r, (label, motion) in enumerate(rows):
            idx, xy = _row_poses(motion, frames, view)
            parents = np.asarray(motion.skeleton.parents)
            child = drawn_bones(motion.skeleton)
            colours = joint_colours(motion.skeleton)
            y_top = top + r * (CELL_IN + TEXT_IN)
            ax = fig.add_axes(((LABEL_IN) / w_in, 1.0 - (y_top + CELL_IN) / h_in, frames * CELL_IN / w_in,
                               CELL_IN / h_in))
            ax.set_xlim(0.0, frames)
            ax.set_ylim(0.0, 1.0)
            ax.set_axis_off()
            segs, cols = [], []
            for k in range(frames):
                p = xy[k] + np.array([k + 0.5, 0.0])
                segs.append(np.stack([p[child], p[parents[child]]], axis=1))
                cols.extend(colours[i] for i in child)
                t = idx[k] / motion.fps
                ax.text(k + 0.5, -0.02, f"#{idx[k]}  {t:.2f}s", ha="center", va="top", fontsize=7,
                        color="#555555", clip_on=False)
            if child.size:
                ax.add_collection(LineCollection(np.concatenate(segs), colors=cols, linewidths=1.2,
                                                 capstyle="round"))
            else:  # a single joint: draw it as a dot
                ax.plot(xy[:, 0, 0] + np.arange(frames) + 0.5, xy[:, 0, 1], "o", color=PLAIN_COLOUR, ms=3)
            fig.text(0.1 / w_in, 1.0 - (y_top + 0.5 * CELL_IN) / h_in, label, ha="left", va="center",
                     fontsize=9, wrap=True)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(path) as tmp, open(tmp, "wb") as fh:
                fig.savefig(fh, format="png", dpi=dpi, facecolor="white")
        except OSError as e:
            raise FormatError(path, f"cannot write the contact sheet: {e}") from e
    finally:
        fig.clear()
    log.info("contact sheet %s: %d rows x %d poses (%s view)", path, len(rows), frames, view)
    return path
