"""A small software renderer for looking at clips: contact sheets and GIFs.

numpy + Pillow, no GPU, no torch. ``render_clip`` draws a ``Motion`` frame by frame:

- Mesh (``formats.gltf_mesh.SkinnedMesh``): linear-blend skinning (``SkinnedMesh.skin``
  on ``kinematics.fk_matrices``), an orthographic camera, flat (per-triangle) Lambert
  shading lit from the camera's upper left, two-sided, and the painter's algorithm
  (triangles sorted far to near, filled with ``ImageDraw.polygon``) at ``SUPERSAMPLE`` x
  the output size, then downsampled (anti-aliasing). Triangle colours are the mesh's
  (material / vertex colours) tinted by the body part of the triangle's heaviest joint
  (left limbs blue, right limbs red), so left and right can be told apart.
- Skeleton (no mesh, or ``skeleton=True`` as an overlay): one line per bone, coloured by
  body part (``PART_COLOURS``), depth-sorted.
- Camera (``Camera``): the character's forward and left axes come from ``view_axes`` (the
  travel direction, else the left-right body-part offset, else glTF's +Z forward). ``side``
  looks at the character's right side with forward to the right of the picture,
  ``front`` looks at its face, ``three-quarter`` (the default) turns the side view 35°
  towards the front and looks down 15°. The camera follows the character horizontally
  (the centroid of its joints per frame) so a long walk stays in view; a ground grid
  fixed in the world shows the travel. One scale for the whole clip.

``contact_sheet_image`` lays out evenly spaced frames of one or more clips (one row per
clip, a label band above each row, ``#frame time`` under each cell); ``animation_frames``
gives the frames of a GIF with several clips side by side (shorter clips loop).
``view_axes`` is the one implementation of the view direction: the training contact
sheets (``motions_training.contact_sheet``) use it too.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from motions_runtime.errors import MotionsError
from motions_runtime.kinematics import fk_matrices
from motions_runtime.motion import Motion

log = logging.getLogger(__name__)

__all__ = ["VIEWS", "PART_COLOURS", "Camera", "view_axes", "body_part_groups", "render_clip",
           "contact_sheet_image", "animation_frames"]

VIEWS: tuple[str, ...] = ("three-quarter", "side", "front")
SUPERSAMPLE = 2
TRAVEL_FRACTION = 0.25  # centroid travel (fraction of body size) that counts as moving
PART_COLOURS: dict[str, str] = {
    "torso": "#333333",
    "left_arm": "#1f5fbf",
    "left_leg": "#4fa3e0",
    "right_arm": "#c0281f",
    "right_leg": "#f08a3c",
}
PROP_COLOUR = "#b0b0b0"
PLAIN_COLOUR = "#333333"
BACKGROUND = (246, 246, 243)
GRID_COLOUR = (214, 214, 208)
TEXT_COLOUR = (70, 70, 70)
_LIGHT = np.array([-0.45, 0.65, 0.62])  # camera space (x right, y up, z toward the viewer)
_FIT_FRAMES = 16
_TINT = 0.3  # how much of the body-part colour goes into a mesh triangle's colour

Progress = Callable[[int, int], None]


def _hex(c: str) -> np.ndarray:
    return np.array([int(c[i:i + 2], 16) for i in (1, 3, 5)], np.float64) / 255.0


# ------------------------------------------------------------------------------ body parts
def body_part_groups(skeleton) -> dict[str, tuple[int, ...]] | None:
    """``body_parts(skeleton).groups``, or None when they cannot be found."""
    try:
        from motions_runtime.bodyparts import BODY_PARTS, body_parts

        groups = body_parts(skeleton).groups
    except MotionsError as e:
        log.debug("no body parts: %s", e)
        return None
    if not all(k in groups for k in BODY_PARTS):
        return None
    return groups


def joint_colours(skeleton) -> list[str]:
    """Hex colour (J,) of each joint's body part (props light grey, all dark grey when the
    body parts cannot be found)."""
    j = skeleton.num_joints
    groups = body_part_groups(skeleton)
    if groups is None:
        return [PLAIN_COLOUR] * j
    out = [PROP_COLOUR] * j
    for part, idx in groups.items():
        for i in idx:
            out[i] = PART_COLOURS.get(part, PLAIN_COLOUR)
    return out


# ------------------------------------------------------------------------------ camera
def view_axes(motion: Motion, positions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """The motion's horizontal forward and left axes and how they were found.

    Args:
        motion: the clip; ``positions`` (F, J, 3) its world joint positions if already
            computed.

    Returns:
        ``(forward, left, how)``: unit (3,) world vectors with zero Y, ``forward = left x
        up`` (left = +X gives forward = +Z), and ``how`` in ``"travel"`` (PCA of the joint
        centroid's XZ path, when it spans more than ``TRAVEL_FRACTION`` of the body size;
        signed along the travel), ``"left-right"`` (left-minus-right body-part offset of
        the rest pose under the clip's root rotation, averaged over the clip: the pose of
        the limbs does not turn it) or ``"default"`` (+X left).
    """
    pos = motion.positions() if positions is None else positions  # (F, J, 3)
    size = float(np.ptp(pos.reshape(-1, 3), axis=0).max()) or 1.0
    left = None
    how = "default"
    cent = pos.mean(axis=1)[:, [0, 2]]  # (F, 2) XZ centroid path
    if len(cent) >= 2:
        d = cent - cent.mean(axis=0)
        w, v = np.linalg.eigh(d.T @ d)
        axis = v[:, int(np.argmax(w))]
        proj = d @ axis
        if np.ptp(proj) > TRAVEL_FRACTION * size:
            if proj[-1] < proj[0]:
                axis = -axis
            fwd = np.array([axis[0], 0.0, axis[1]])
            left = np.array([fwd[2], 0.0, -fwd[0]])
            how = "travel"
    if left is None:
        groups = body_part_groups(motion.skeleton)
        if groups is not None:
            li = list(groups["left_arm"]) + list(groups["left_leg"])
            ri = list(groups["right_arm"]) + list(groups["right_leg"])
            if li and ri:
                # the rest pose carried by the clip's root (and the roots' translations): a
                # pose that spreads or crosses the legs must not turn the camera, so the
                # source and a restyled clip of it are seen from the same side
                sk = motion.skeleton
                q = np.broadcast_to(sk.rest_rot[None], motion.local_rot.shape).copy()
                q[:, 0] = motion.local_rot[:, 0]
                rest = fk_matrices(sk, q, motion.root_pos)[..., :3, 3]
                lr = (rest[:, li].mean(axis=1) - rest[:, ri].mean(axis=1)).mean(axis=0)
                lr[1] = 0.0
                if np.linalg.norm(lr) > 1e-3 * size:
                    left = lr
                    how = "left-right"
    if left is None:
        left = np.array([1.0, 0.0, 0.0])
    left = left / np.linalg.norm(left)
    fwd = np.array([-left[2], 0.0, left[0]])  # left x up
    return fwd, left, how


@dataclass(frozen=True)
class Camera:
    """An orthographic camera: ``rot`` (3, 3) rows are the picture's right, up and
    toward-the-viewer axes in world space."""

    rot: np.ndarray

    @classmethod
    def looking_at(cls, forward: np.ndarray, view: str = "three-quarter") -> "Camera":
        """A camera for a character facing ``forward`` (horizontal unit (3,)); see the
        module docstring for the views."""
        if view not in VIEWS:
            raise MotionsError(f"unknown view {view!r}; expected one of {', '.join(VIEWS)}")
        up = np.array([0.0, 1.0, 0.0])
        yaw, pitch = {"side": (0.0, 0.0), "front": (90.0, 0.0), "three-quarter": (35.0, 15.0)}[view]
        x = np.asarray(forward, np.float64)
        z = np.cross(x, up)  # the character's right side faces the viewer
        a = np.deg2rad(yaw)  # turn the picture's right away from forward, toward the viewer's z
        x, z = np.cos(a) * x + np.sin(a) * z, -np.sin(a) * x + np.cos(a) * z
        b = np.deg2rad(pitch)  # look down: tilt up and z about the picture's right axis
        y, z = np.cos(b) * up - np.sin(b) * z, np.sin(b) * up + np.cos(b) * z
        return cls(np.stack([x, y, z]))

    def project(self, p: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> camera coordinates (..., 3): right, up, depth (larger is
        nearer the viewer)."""
        return np.asarray(p, np.float64) @ self.rot.T


# ------------------------------------------------------------------------------ drawing
def _pil():
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as e:  # pragma: no cover - Pillow is in the [prompts] extra
        raise MotionsError("drawing previews needs Pillow: pip install 'motions[prompts]'") from e
    return Image, ImageDraw, ImageFont


def _font(size: int):
    _, _, ImageFont = _pil()
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font, one size
        return ImageFont.load_default()


@dataclass(frozen=True)
class _Scene:
    """Everything per clip that does not change per frame."""

    motion: Motion
    camera: Camera
    joints_cam: np.ndarray  # (F, J, 3) joint positions, camera space, recentred per frame
    verts_cam: np.ndarray | None  # (F, V, 3) mesh vertices, camera space, recentred
    centre: np.ndarray  # (F, 3) world centre followed by the camera
    scale: float  # world units -> cell pixels (before supersampling)
    offset: np.ndarray  # (2,) camera-space (right, up) point drawn at the cell centre
    ground_y: float
    unit: float  # a character length (grid spacing)
    helpers: frozenset[int] = frozenset()  # joints not drawn (``features.helper_joints``)


def _prepare(motion: Motion, mesh, view: str, cell: tuple[int, int], frames: np.ndarray) -> _Scene:
    """The scene of ``frames`` of ``motion``; the scale fits the drawn frames and up to
    ``_FIT_FRAMES`` others spread over the clip (so every picture of a clip shares it)."""
    from motions_runtime.features import character_length

    g = fk_matrices(motion.skeleton, motion.local_rot, motion.root_pos,
                    local_pos=motion.local_translations() if motion.translated else None)  # (F, J, 4, 4)
    pos = g[..., :3, 3]
    helpers = safe_helpers(motion.skeleton)
    real = figure_joints(motion.skeleton, helpers)
    fwd, _, how = view_axes(motion, pos)
    cam = Camera.looking_at(fwd, view)
    log.debug("render %r: %s view, forward %s (%s)", motion.name, view, np.round(fwd, 3), how)
    centre = pos[:, real].mean(axis=1)
    centre[:, 1] = 0.0  # follow horizontally only
    verts = None
    joints = cam.project(pos - centre[:, None])
    pts = joints[:, real]
    ground = float(pos[:, real, 1].min())
    if mesh is not None:
        fit = np.union1d(frames, np.round(np.linspace(0, motion.num_frames - 1, _FIT_FRAMES)).astype(np.int64))
        skinned = mesh.skin(g[fit])  # (n, V, 3)
        ground = float(skinned[..., 1].min())
        pts = cam.project(skinned - centre[fit, None])
        verts = np.zeros((motion.num_frames,) + pts.shape[1:])  # only the drawn frames are filled
        verts[fit] = pts
    lo = pts[..., :2].reshape(-1, 2).min(axis=0)
    hi = pts[..., :2].reshape(-1, 2).max(axis=0)
    try:
        unit = character_length(motion.skeleton)
    except MotionsError:
        unit = float(np.max(hi - lo)) or 1.0
    span = np.maximum(hi - lo, 1e-9)
    scale = 0.86 * min(cell[0] / span[0], cell[1] / span[1])
    return _Scene(motion, cam, joints, verts, centre, float(scale), 0.5 * (lo + hi), ground, float(unit), helpers)


def _to_px(scene: _Scene, p: np.ndarray, cell: tuple[int, int], s: int) -> np.ndarray:
    """Camera (right, up) -> pixel (x, y) in a cell of ``cell`` pixels times ``s``."""
    xy = (p[..., :2] - scene.offset) * scene.scale
    return np.stack([(0.5 * cell[0] + xy[..., 0]) * s, (0.5 * cell[1] - xy[..., 1]) * s], axis=-1)


def _draw_grid(draw, scene: _Scene, f: int, cell: tuple[int, int], s: int) -> None:
    """Lines on the ground every half character length, fixed in the world."""
    step = 0.5 * scene.unit
    reach = 0.5 * max(cell) / scene.scale * 1.5
    c = scene.centre[f]
    for axis in (0, 2):
        other = 2 - axis
        k0 = np.floor((c[axis] - reach) / step)
        for k in np.arange(k0, k0 + 2 * reach / step + 2):
            a = np.zeros((2, 3))
            a[:, axis] = k * step
            a[:, other] = c[other] + np.array([-reach, reach])
            a[:, 1] = scene.ground_y
            px = _to_px(scene, scene.camera.project(a - c), cell, s)
            draw.line([tuple(px[0]), tuple(px[1])], fill=GRID_COLOUR, width=max(1, s))


def _tri_colours(mesh, tint: bool) -> np.ndarray:
    """Base colour per triangle (T, 3): the mesh colour, tinted by body part."""
    col = 0.3 + 0.7 * mesh.colours  # lift dark materials (Wuson's 50 % grey)
    if tint:
        groups = body_part_groups(mesh.skeleton)
        if groups is not None:
            heavy = mesh.joints[np.arange(len(mesh.joints)), np.argmax(mesh.weights, axis=1)]  # (V,)
            part = np.full(mesh.skeleton.num_joints, -1)
            names = [k for k in groups if k != "torso"]
            for k, name in enumerate(names):
                part[list(groups[name])] = k
            tri_part = part[heavy[mesh.triangles[:, 0]]]
            for k, name in enumerate(names):
                sel = tri_part == k
                col[sel] = (1 - _TINT) * col[sel] + _TINT * _hex(PART_COLOURS[name])
    return col


def _draw_mesh(draw, scene: _Scene, mesh, base_col: np.ndarray, f: int, cell: tuple[int, int], s: int) -> None:
    v = scene.verts_cam[f]  # (V, 3)
    tri = v[mesh.triangles]  # (T, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 1e-12
    if mesh.winding:  # consistent outward winding: draw only the faces turned to the viewer
        keep &= mesh.winding * n[:, 2] > 0
    n = n[keep] / norm[keep, None]
    light = _LIGHT / np.linalg.norm(_LIGHT)
    shade = 0.35 + 0.65 * np.abs(n @ light)  # two-sided Lambert + ambient
    rgb = np.clip(base_col[keep] * shade[:, None] * 255.0, 0, 255).astype(np.uint8)
    px = _to_px(scene, tri[keep], cell, s)  # (T', 3, 2)
    order = np.argsort(tri[keep][:, :, 2].mean(axis=1), kind="stable")  # far to near
    px = px[order].tolist()
    rgb = [tuple(c) for c in rgb[order].tolist()]
    polygon = draw.polygon
    for p, c in zip(px, rgb):
        polygon([tuple(p[0]), tuple(p[1]), tuple(p[2])], fill=c)


def safe_helpers(skeleton) -> frozenset[int]:
    """``features.helper_joints``, or none for a skeleton whose joints all sit at one place
    (it has no size to measure the origin's distance by)."""
    from motions_runtime.features import helper_joints

    try:
        return helper_joints(skeleton)
    except MotionsError:
        return frozenset()


def figure_joints(skeleton, helpers: frozenset[int] | None = None) -> np.ndarray:
    """The joints (int64) a stick figure is centred and fitted on: all but the helpers."""
    helpers = safe_helpers(skeleton) if helpers is None else helpers
    return np.array([j for j in range(skeleton.num_joints) if j not in helpers], dtype=np.int64)


def drawn_bones(skeleton, helpers: frozenset[int] | None = None) -> np.ndarray:
    """The joints (int64) whose link to their parent a stick figure draws: every non-root
    joint but the helper joints (``features.helper_joints``: no rest pose, left at the world
    origin) and their children, whose links would cross the whole figure."""
    helpers = safe_helpers(skeleton) if helpers is None else helpers
    parents = np.asarray(skeleton.parents)
    return np.array([j for j in np.flatnonzero(parents >= 0) if j not in helpers and parents[j] not in helpers],
                    dtype=np.int64)


def _draw_skeleton(draw, scene: _Scene, f: int, cell: tuple[int, int], s: int, width: float) -> None:
    """The bones of frame f (:func:`drawn_bones`), a line from each joint to its parent,
    far ones first."""
    parents = np.asarray(scene.motion.skeleton.parents)
    child = drawn_bones(scene.motion.skeleton, scene.helpers)
    j = scene.joints_cam[f]
    colours = joint_colours(scene.motion.skeleton)
    px = _to_px(scene, j, cell, s)
    w = max(1, int(round(width * s)))
    if not child.size:
        x, y = px[0]
        draw.ellipse([x - 2 * w, y - 2 * w, x + 2 * w, y + 2 * w], fill=PLAIN_COLOUR)
        return
    depth = 0.5 * (j[child, 2] + j[parents[child], 2])
    for i in child[np.argsort(depth, kind="stable")]:
        a, b = px[i], px[parents[i]]
        draw.line([tuple(a), tuple(b)], fill=colours[i], width=w)
        r = 0.5 * w
        draw.ellipse([a[0] - r, a[1] - r, a[0] + r, a[1] + r], fill=colours[i])


def _frame_image(scene: _Scene, mesh, base_col, f: int, cell: tuple[int, int], skeleton: bool):
    Image, ImageDraw, _ = _pil()
    s = SUPERSAMPLE
    img = Image.new("RGB", (cell[0] * s, cell[1] * s), BACKGROUND)
    draw = ImageDraw.Draw(img)
    _draw_grid(draw, scene, f, cell, s)
    if scene.verts_cam is not None:
        _draw_mesh(draw, scene, mesh, base_col, f, cell, s)
    if scene.verts_cam is None or skeleton:
        _draw_skeleton(draw, scene, f, cell, s, width=max(1.5, 0.012 * min(cell)))
    return img.reduce(s) if s > 1 else img


def render_clip(motion: Motion, frames: Sequence[int], *, mesh=None, view: str = "three-quarter",
                size: tuple[int, int] = (256, 256), skeleton: bool = False, tint: bool = True,
                progress: Progress | None = None) -> list:
    """Draw ``frames`` (indices into the clip) of ``motion``.

    Args:
        motion: the clip (any skeleton).
        frames: frame indices, each in [0, F).
        mesh: a ``SkinnedMesh`` on the same skeleton (joint count), or None for a skeleton
            drawing.
        view: one of ``VIEWS``.
        size: (width, height) of each picture in pixels.
        skeleton: draw the skeleton over the mesh.
        tint: tint mesh triangles by body part.
        progress: called as ``progress(done, len(frames))`` after each picture.

    Returns:
        one RGB ``PIL.Image`` per frame index.

    Raises:
        MotionsError: a frame index out of range, an unknown view, a mesh for another
            skeleton, or Pillow missing.
    """
    idx = np.asarray(list(frames), dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= motion.num_frames):
        raise MotionsError(f"frame indices must be in [0, {motion.num_frames}), got {idx.min()}..{idx.max()}")
    if mesh is not None and mesh.skeleton.num_joints != motion.skeleton.num_joints:
        raise MotionsError(f"the mesh is skinned to {mesh.skeleton.num_joints} joints, the clip {motion.name!r} "
                           f"has {motion.skeleton.num_joints}")
    size = (int(size[0]), int(size[1]))
    if min(size) < 16:
        raise MotionsError(f"picture size must be at least 16 x 16 pixels, got {size}")
    scene = _prepare(motion, mesh, view, size, idx)
    base_col = _tri_colours(mesh, tint) if mesh is not None else None
    out = []
    for k, f in enumerate(idx.tolist()):
        out.append(_frame_image(scene, mesh, base_col, f, size, skeleton))
        if progress is not None:
            progress(k + 1, len(idx))
    return out


def _even_frames(n_frames: int, count: int) -> np.ndarray:
    return np.round(np.linspace(0, n_frames - 1, count)).astype(np.int64)


def contact_sheet_image(rows: Sequence[tuple[str, Motion]], *, mesh=None, frames: int = 8,
                        cell: int = 200, view: str = "three-quarter", skeleton: bool = False,
                        title: str | None = None, progress: Progress | None = None):
    """A contact sheet: ``frames`` evenly spaced poses of each labelled clip, one row each.

    Args:
        rows: ``(label, motion)`` pairs, drawn top to bottom.
        mesh: a ``SkinnedMesh`` for every row (same skeleton), or None (skeletons).
        frames: poses per row (>= 1), from the first to the last frame.
        cell: cell size in pixels (square).
        title: text above the sheet.
        progress: ``progress(done, total)`` over all cells.

    Returns:
        an RGB ``PIL.Image`` of width ``frames * cell`` and height ``title band + rows *
        (label band + cell + time band)``.
    """
    Image, ImageDraw, _ = _pil()
    rows = list(rows)
    if not rows:
        raise MotionsError("a contact sheet needs at least one clip")
    if isinstance(frames, bool) or int(frames) != frames or frames < 1:
        raise MotionsError(f"frames must be an integer >= 1, got {frames!r}")
    frames = int(frames)
    band = max(14, cell // 10)
    head = 2 * band if title else 0
    row_h = band + cell + band
    sheet = Image.new("RGB", (frames * cell, head + len(rows) * row_h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    font, small = _font(int(band * 0.8)), _font(int(band * 0.65))
    if title:
        draw.text((8, band // 2), title, fill=TEXT_COLOUR, font=_font(int(band * 1.1)))
    total = frames * len(rows)
    for r, (label, m) in enumerate(rows):
        idx = _even_frames(m.num_frames, frames)
        done0 = r * frames
        pics = render_clip(m, idx, mesh=mesh, view=view, size=(cell, cell), skeleton=skeleton,
                           progress=None if progress is None else (lambda d, _t, o=done0: progress(o + d, total)))
        y0 = head + r * row_h
        draw.text((6, y0 + 2), f"{label}  ({m.num_frames} frames, {m.duration:.2f} s)", fill=TEXT_COLOUR, font=font)
        for k, (pic, f) in enumerate(zip(pics, idx.tolist())):
            sheet.paste(pic, (k * cell, y0 + band))
            draw.text((k * cell + cell // 2, y0 + band + cell + band // 2), f"#{f}  {f / m.fps:.2f}s",
                      fill=TEXT_COLOUR, font=small, anchor="mm")
    return sheet


def animation_frames(clips: Sequence[tuple[str, Motion]], *, mesh=None, cell: int = 240,
                     view: str = "three-quarter", skeleton: bool = False, fps: float | None = None,
                     max_frames: int = 240, progress: Progress | None = None) -> tuple[list, float]:
    """Frames of an animation with the clips side by side (each labelled; shorter clips
    loop), at ``fps`` (default: the first clip's, at most 30).

    Returns:
        (frames as RGB ``PIL.Image``, frames per second). The animation is as long as the
        longest clip, at most ``max_frames`` pictures.
    """
    Image, ImageDraw, _ = _pil()
    clips = list(clips)
    if not clips:
        raise MotionsError("an animation needs at least one clip")
    out_fps = float(fps) if fps is not None else min(30.0, clips[0][1].fps)
    if not out_fps > 0:
        raise MotionsError(f"fps must be positive, got {fps}")
    seconds = max(m.duration for _, m in clips)
    n = max(1, min(int(max_frames), int(np.floor(seconds * out_fps + 1e-6)) + 1))
    band = max(14, cell // 12)
    panels = []
    total = n * len(clips)
    for c, (label, m) in enumerate(clips):
        t = (np.arange(n) / out_fps) % (m.duration + 1.0 / m.fps)
        idx = np.minimum(np.round(t * m.fps).astype(np.int64), m.num_frames - 1)
        uniq, inv = np.unique(idx, return_inverse=True)
        pics = render_clip(m, uniq, mesh=mesh, view=view, size=(cell, cell), skeleton=skeleton,
                           progress=None if progress is None else (lambda d, _t, o=c * n, u=len(uniq):
                                                                   progress(o + int(d * n / u), total)))
        panels.append((label, [pics[i] for i in inv], idx))
    font = _font(int(band * 0.75))
    frames = []
    for k in range(n):
        img = Image.new("RGB", (cell * len(clips), cell + band), (255, 255, 255))
        draw = ImageDraw.Draw(img)
        for c, (label, pics, idx) in enumerate(panels):
            img.paste(pics[k], (c * cell, band))
            draw.text((c * cell + 4, 2), f"{label}  #{idx[k]}", fill=TEXT_COLOUR, font=font)
        frames.append(img)
    return frames, out_fps
