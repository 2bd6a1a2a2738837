"""A character from any supported file, and the stylized clips written back in the form
asked for.

The character a user brings is a skinned glTF (``.glb`` / ``.gltf``: ``read_gltf``) or a
skeleton-only motion file: BVH, DeepMimic (``.txt`` / ``.json`` beside its URDF) or a
Panda3D egg animation (``.egg`` / ``.egg.pz`` beside its model egg); ``load_character``
reads either into something with ``skeleton``, ``animations`` (name → ``Motion``) and
``fps``. The outputs (``write_character_outputs``):

==================  ===========================================================================
input → ``-o``      what is written
==================  ===========================================================================
glTF → ``.glb``     a copy of the character with the new animations added (``add_animations``)
file → ``.glb``     a new skeleton GLB (``make_character_glb``: bone boxes as the mesh) holding
                    the file's own clips and the new ones, all at the output rate
any → ``.bvh``      one BVH per clip (``write_bvh``): ``OUT.bvh`` for one, ``OUT_<i>.bvh`` for more
==================  ===========================================================================

Frame rate: the clips are written at ``fps`` when given, else at the input's own rate
(:func:`output_fps`): a BVH, DeepMimic or egg character's rate, or a glTF character's key
rate for BVH output. A glTF copy keeps the model's rate (glTF stores key times, which every
reader samples at its own rate), so its animations are not resampled unless asked.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from motions_runtime.errors import FormatError
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton


#: character files with a mesh and skin (written back as a copy)
GLTF_SUFFIXES = (".glb", ".gltf")
#: what ``-o`` may end in
OUTPUT_SUFFIXES = (".glb", ".bvh")

__all__ = ["GLTF_SUFFIXES", "OUTPUT_SUFFIXES", "MotionCharacter", "character_clip_names", "check_fps", "is_gltf",
           "load_character", "output_files", "output_fps", "write_character_outputs"]


@dataclass(frozen=True, eq=False)
class MotionCharacter:
    """A skeleton-only character read from a motion file (BVH, DeepMimic, egg).

    Attributes:
        path: the file read.
        skeleton: the skeleton of its clips.
        animations: its clips by name (a BVH or DeepMimic file: one, named by the stem).
        fps: the frame rate of its (first) clip, frames per second.
    """

    path: Path
    skeleton: Skeleton
    animations: dict[str, Motion]
    fps: float


def is_gltf(path: str | os.PathLike) -> bool:
    """True for a ``.glb`` / ``.gltf`` path (by its suffix)."""
    return Path(path).suffix.lower() in GLTF_SUFFIXES


def load_character(path: str | os.PathLike):
    """The character in ``path``: a ``GltfCharacter`` (``read_gltf``) for a glTF file, else
    a :class:`MotionCharacter` of the motion file's clips (``formats.load_motions``).

    Raises:
        FormatError: naming the file: not found, an unsupported type, or unreadable.
    """
    from motions_runtime.formats import MOTION_SUFFIXES, _suffix, load_motions

    p = Path(path)
    if not p.is_file():
        raise FormatError(p, "character file not found")
    if is_gltf(p):
        from motions_runtime.formats.gltf import read_gltf

        return read_gltf(p)
    if _suffix(p) not in MOTION_SUFFIXES:
        raise FormatError(p, f"unsupported character file type {_suffix(p)!r} (a .glb / .gltf character, or a "
                             f"BVH, DeepMimic .txt or Panda3D .egg motion file)")
    clips = load_motions(p)
    first = next(iter(clips.values()))
    return MotionCharacter(p, first.skeleton, clips, float(first.fps))


def character_clip_names(path: str | os.PathLike, character=None) -> list[str]:
    """The clip names the output keeps, which new clips must not take: a glTF file's
    animation names (read from its JSON), or the motion file's clip names."""
    if is_gltf(path):
        from motions_runtime.formats.gltf import animation_names

        return animation_names(path)
    ch = character if character is not None else load_character(path)
    return list(ch.animations)


def output_files(out_path: str | os.PathLike, variations: int) -> list[Path]:
    """The files ``-o OUT`` stands for: ``[OUT]`` for a ``.glb`` or a single ``.bvh``;
    ``OUT_0.bvh .. OUT_<n-1>.bvh`` for ``variations`` > 1 BVH clips.

    Raises:
        FormatError: ``out_path`` ends in neither ``.glb`` nor ``.bvh``.
    """
    out = Path(out_path)
    suf = out.suffix.lower()
    if suf not in OUTPUT_SUFFIXES:
        raise FormatError(out, "the output must be a .glb (the character with the new animations) or a .bvh "
                               "(one file per clip)")
    if suf == ".glb" or variations == 1:
        return [out]
    return [out.with_name(f"{out.stem}_{i}{out.suffix}") for i in range(variations)]


def check_fps(fps: float | None, where: str | os.PathLike) -> float | None:
    """``fps`` as a float (None stays None).

    Raises:
        FormatError: naming ``where``: not a number in (0, 1000].
    """
    import math

    if fps is None:
        return None
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= 1000):
        raise FormatError(where, f"--fps must be a number in (0, 1000], got {fps!r}")
    return float(fps)


def output_fps(character, out_path: str | os.PathLike, fps: float | None) -> float | None:
    """The frame rate the clips are written at (module docstring): ``fps`` when given; else
    None (the model's rate, unchanged) for a glTF character written to ``.glb``; else the
    input's own rate (``character.fps``).

    Raises:
        FormatError: ``fps`` is not a positive finite number (names ``out_path``).
    """
    if fps is not None:
        return check_fps(fps, out_path)
    if is_gltf(character.path) and Path(out_path).suffix.lower() == ".glb":
        return None
    return float(character.fps)


def write_character_outputs(character, motions: Sequence[Motion], out_path: str | os.PathLike,
                            names: Sequence[str], *, fps: float | None = None) -> list[Path]:
    """Write ``motions`` (named ``names``) for ``character`` (:func:`load_character`) to
    ``out_path`` in its form (module docstring), at :func:`output_fps`.

    Every file is written atomically (the writers' own temporary file and rename); the
    caller removes what was written when a later file fails.

    Returns:
        the written paths, in :func:`output_files` order.

    Raises:
        FormatError: a bad output suffix or ``fps``, or a writer's refusal (names the file).
    """
    from motions_runtime.formats.bvh import write_bvh

    motions = list(motions)
    rate = output_fps(character, out_path, fps)
    if rate is not None:
        motions = [m.resample(rate) for m in motions]
    files = output_files(out_path, len(motions))
    out = Path(out_path)
    if out.suffix.lower() == ".bvh":
        written = []
        for p, m, n in zip(files, motions, names):
            write_bvh(p, m.replace(name=n))
            written.append(p)
        return written
    if is_gltf(character.path):
        from motions_runtime.formats.gltf import add_animations

        return [add_animations(character.path, out, motions, list(names), root_motion=True)]
    from motions_runtime.formats.glb_character import make_character_glb

    # one rate for every clip of the new file (a glTF reader samples them all at one rate)
    own = [(n, m if rate is None else m.resample(rate)) for n, m in character.animations.items()]
    make_character_glb(character.skeleton, [m for _, m in own] + motions, out,
                       names=[n for n, _ in own] + list(names))
    return [out]
