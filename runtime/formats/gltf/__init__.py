"""glTF 2.0 / GLB reading and animation writing (DESIGN §9).

Reading (``read_gltf``) parses the GLB container and JSON itself and decodes accessors with
``numpy.frombuffer``: pygltflib's dataclass decoding takes ~40 s on the 32 MB 0 A.D.
infantry file (247 clips); this reader takes under a second (all 378 biped clips in about
1.3 s here). It returns the skeleton of one skin and every animation sampled on a common
frame grid as ``Motion`` clips.

Writing (``add_animations``) follows DESIGN §9: *add, never replace*. The output is a copy of
the input with one new named animation per motion; meshes, skins, materials and existing
animations are untouched (the exceptions, skin weights that the Khronos validator rejects
as non-normalised and matrix joint nodes, are documented at ``add_animations``). Each new
animation has one shared time accessor 0..(F-1)/fps with min/max, rotations as float VEC4
xyzw, renormalised and hemisphere-continuous, ``ANIM_LINEAR`` interpolation, channels only
on skin joints (plus the root translation on joint 0 and the animated translations of other
joints, ``Motion.translated``), one channel per (node, path). The
file is built with pygltflib (the input's JSON is turned into pygltflib objects directly,
~100x faster than its own decoder), saved with ``save_binary`` through
``motions_runtime.fileio.atomic_path`` (a temporary file in the destination folder, moved
into place). ``append_animation`` and
``save_glb`` are the one glTF writer, shared with ``motions_runtime.formats.glb_character``.

Conventions: glTF is Y-up, metres, right-handed; quaternions are xyzw (as in
``motions_runtime.rotations``); a node's local transform is ``T @ R @ S``.

The package, by job:

================  ==========================================================================
``container``     GLB chunks, JSON, buffers, confined uris, accessor decoding (``_Raw``)
``schema``        the declarative type / range check of the JSON (``_check_schema``)
``rig``           the skeleton of one skin (``_rig``)
``animation``     sampling every animation as a ``Motion`` (``read_gltf``)
``skin``          skin weights, their renormalisation (``read_skin_weights``)
``writer``        pygltflib conversion, ``append_animation``, ``save_glb``, ``add_animations``
================  ==========================================================================

Every public name is importable from ``motions_runtime.formats.gltf`` itself; all modules
log to the one logger ``motions_runtime.formats.gltf``.
"""

from __future__ import annotations

from motions_runtime.formats.gltf.animation import DEFAULT_FPS, GltfCharacter, animation_names, read_gltf
from motions_runtime.formats.gltf.container import confined_path, read_confined  # noqa: F401  (public helpers)
from motions_runtime.formats.gltf.skin import SkinWeights, read_skin_weights, renormalise_weights
from motions_runtime.formats.gltf.writer import add_animations, append_animation, save_glb

__all__ = [
    "GltfCharacter",
    "SkinWeights",
    "read_gltf",
    "read_skin_weights",
    "animation_names",
    "add_animations",
    "append_animation",
    "save_glb",
    "renormalise_weights",
    "DEFAULT_FPS",
]
