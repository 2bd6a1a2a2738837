"""From an armature's arrays to the runtime's ``stylize`` and back (numpy + the runtime, no
``bpy``): what ``bpy.ops.motions.stylize`` runs between reading and writing Blender data.

The armature and its clip become a runtime character (``convert.rig_from_armature`` in
the fitting bundle's joint frames, ``convert.motion_from_pose``), written as a small
temporary ``.glb`` by the runtime's own writer (``formats.glb_character.make_character_glb``)
and stylized by ``motions_runtime.stylize.stylize`` (the same path as ``motions-runtime
stylize``: bundle lookup by skeleton, the matching engine where none fits, feet planted);
the clips come back as Blender pose channels (``convert.pose_basis``).
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motions_runtime.bundle import load_bundle_manifest
from motions_runtime.errors import MotionsError
from motions_runtime.formats.glb_character import make_character_glb
from motions_runtime.prompt_encoding import Prompt
from motions_runtime.stylize import EngineChoice, NoBundleError, find_bundle, stylize

from .convert import ArmatureRest, Rig, motion_from_pose, pose_basis, rig_from_armature

log = logging.getLogger(__name__)

__all__ = ["Clip", "Result", "prompt_of", "stylize_armature"]


@dataclass(frozen=True)
class Clip:
    """One stylized clip as Blender pose channels.

    Attributes:
        name: the animation name (``stylize.default_name`` + ``_<i>``, as the CLI).
        rotation: (F, J, 4) ``rotation_quaternion`` **wxyz** per bone (``ArmatureRest`` order).
        location: (F, J, 3) ``location`` per bone, armature units.
        fps: the clip's frame rate (key ``i`` lies at ``i / fps`` seconds).
        translated: the bones (``ArmatureRest`` order) whose location is animated: the
            roots and the clip's translated joints.
    """

    name: str
    rotation: np.ndarray
    location: np.ndarray
    fps: float
    translated: tuple[int, ...]


@dataclass(frozen=True)
class Result:
    """The clips, the engine line (``EngineChoice.describe``) and the rig they were made on."""

    clips: list[Clip]
    engine: str
    rig: Rig


def prompt_of(text: str, motion_path: str = "") -> Prompt:
    """A motion prompt when ``motion_path`` is given (BVH, glTF, DeepMimic, egg file), else
    a text prompt (``PromptError`` when both are empty)."""
    if motion_path.strip():
        return Prompt("motion", os.fspath(Path(motion_path).expanduser()))
    return Prompt("text", text)


def _frames_of(rest: ArmatureRest, bundle_dir: str | None, engine: str):
    """The skeleton whose joint frames and order the rig takes: the given bundle's, the
    fitting default bundle's, or None (matching engine, or no bundle fits)."""
    if engine == "matching" and bundle_dir is None:
        return None
    if bundle_dir is not None:
        return load_bundle_manifest(bundle_dir).build_skeleton()
    try:
        return load_bundle_manifest(find_bundle(rig_from_armature(rest).skeleton)).build_skeleton()
    except NoBundleError:
        return None


def stylize_armature(rest: ArmatureRest, pose: np.ndarray, fps: float, prompt: Prompt, *, clip_name: str = "clip",
                     character_name: str = "armature", bundle_dir: str | None = None, engine: str = "auto",
                     variations: int = 1, seconds: float | None = None, frames: int | None = None, seed: int = 0,
                     alpha: float | None = None, in_place: bool = False, noise: np.ndarray | None = None) -> Result:
    """Stylize an armature's clip (module docstring).

    Args:
        rest: the armature at rest (``convert.ArmatureRest``).
        pose: (F, J, 4, 4) ``PoseBone.matrix`` per frame of the clip, ``rest.names`` order.
        fps: the clip's frame rate (the scene's).
        prompt: :func:`prompt_of`.
        clip_name, character_name: the clip's and the temporary character file's names
            (they appear in the runtime's messages).
        bundle_dir, engine, variations, seconds, frames, seed, alpha, in_place, noise: as
            ``motions_runtime.stylize.stylize`` (``noise``: x_T (variations, frames,
            features), e.g. ``--noise-out`` of the CLI).

    Returns:
        the :class:`Result`.

    Raises:
        MotionsError subclasses of the runtime (settings, no bundle, skeleton, prompt),
        before anything is returned.
    """
    frames_sk = _frames_of(rest, bundle_dir, engine)
    rig = rig_from_armature(rest)
    if frames_sk is not None and frames_sk.topology_diff(rig.skeleton) in ([], ["same joints in a different order"]):
        rig = rig_from_armature(rest, frames=frames_sk)
    clip = motion_from_pose(rig, pose, fps, name=clip_name)
    chosen: list[EngineChoice] = []
    stem = re.sub(r"[^A-Za-z0-9_-]+", "_", character_name).strip("_") or "armature"
    with tempfile.TemporaryDirectory(prefix="motions-blender-") as tmp:
        path = make_character_glb(rig.skeleton, [clip], Path(tmp) / f"{stem}.glb")
        motions = stylize(path, bundle_dir, prompt, frames=frames, seconds=seconds, variations=variations, seed=seed,
                          alpha=alpha, in_place=in_place, engine=engine, noise=noise, on_engine=chosen.append)
    roots = [int(rig.order[i]) for i, p in enumerate(rig.skeleton.parents) if p < 0]
    clips = []
    for m in motions:
        rotation, location = pose_basis(rig, m)
        moved = sorted({*roots, *(int(rig.order[rig.skeleton.index(m.skeleton.names[k])]) for k in m.translated)})
        clips.append(Clip(m.name, rotation, location, float(m.fps), tuple(moved)))
    log.info("stylized %s with %s: %d clip(s)", character_name, prompt.value, len(clips))
    return Result(clips, chosen[0].describe() if chosen else "", rig)

