"""Skin weights: reading them per primitive, renormalising the float ones that the Khronos
validator rejects (``renormalise_weights``), and rewriting those into a copy being written.

Part of ``motions_runtime.formats.gltf`` (see the package docstring and ``add_animations``).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np
import pygltflib

from motions_runtime.formats.gltf.container import _load, _Raw
from motions_runtime.formats.gltf.rig import _rig, _Rig

logger = logging.getLogger(__package__)  # one logger for the package: "motions_runtime.formats.gltf"

_WEIGHT_TOL = 2e-7  # per non-zero weight: the Khronos validator's tolerance on sum(weights) - 1


@dataclass(frozen=True, eq=False)
class SkinWeights:
    """Skin weights of one mesh primitive.

    Attributes:
        mesh, primitive: where they are.
        accessors: the WEIGHTS_n accessor indices, in set order.
        joints: (V, 4 * sets) joint indices into the skin's ``joints``.
        weights: (V, 4 * sets) float32 weights, renormalised by ``renormalise_weights``
            (bit-identical to the file where the file's sums already pass the validator).
        max_error: the largest |sum of file weights - 1| over vertices.
        changed: number of vertices whose weights were renormalised.
    """

    mesh: int
    primitive: int
    accessors: tuple[int, ...]
    joints: np.ndarray
    weights: np.ndarray
    max_error: float
    changed: int


def renormalise_weights(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Renormalise float32 skin weights so that every vertex passes the Khronos validator.

    The validator adds a vertex's non-zero weights in float32, in component order, and
    requires ``|sum - 1| <= 2e-7 * (number of non-zero weights)``. Vertices that pass are
    returned bit-identical; the others are divided by their sum (float64), rounded to
    float32, and the float32 residual is put on their largest weight.

    Args:
        w: (V, C) weights (C = 4 per WEIGHTS_n set; components of set s are columns 4s..4s+3).

    Returns:
        (V, C) float32 weights, and a (V,) bool mask of the vertices that were changed.
    """
    w = np.asarray(w, np.float32)
    v, c = w.shape
    sets = c // 4
    order = [s * 4 + k for k in range(4) for s in range(sets)]  # validator: component-major

    def sum32(a: np.ndarray) -> np.ndarray:
        acc = np.zeros(a.shape[0], np.float32)
        for col in order:
            acc = acc + np.where(a[:, col] > 0, a[:, col], np.float32(0))
        return acc

    tol = _WEIGHT_TOL * np.maximum((w != 0).sum(axis=1), 1)
    bad = (np.abs(sum32(w).astype(np.float64) - 1.0) > tol) & (w.sum(axis=1, dtype=np.float64) > 0) & np.all(w >= 0, axis=1)
    out = w.copy()
    if np.any(bad):
        sub = w[bad].astype(np.float64)
        sub = (sub / sub.sum(axis=1, keepdims=True)).astype(np.float32)
        big = np.argmax(sub, axis=1)
        rows = np.arange(sub.shape[0])
        for _ in range(4):
            resid = 1.0 - sum32(sub).astype(np.float64)
            if np.all(np.abs(resid) <= 0.5 * _WEIGHT_TOL):
                break
            sub[rows, big] = (sub[rows, big].astype(np.float64) + resid).astype(np.float32)
        out[bad] = sub
    return out, bad


def _skin_weights(raw: _Raw, rig: _Rig) -> list[SkinWeights]:
    nodes = raw.list("nodes")
    meshes = sorted({nodes[n]["mesh"] for n in rig.skinned_nodes})
    accs = raw.list("accessors")
    out = []
    for m in meshes:
        for pi, prim in enumerate(raw.list("meshes")[m].get("primitives") or []):
            att = prim.get("attributes") or {}
            ws = [att[f"WEIGHTS_{s}"] for s in range(8) if f"WEIGHTS_{s}" in att]
            js = [att[f"JOINTS_{s}"] for s in range(8) if f"JOINTS_{s}" in att]
            if not ws:
                continue
            if any(int(accs[a].get("componentType", 0)) != 5126 for a in ws):
                continue  # integer (normalised) weights are left as they are
            w = np.concatenate([raw.accessor(a, as_float=False) for a in ws], axis=1)
            jj = np.concatenate([raw.accessor(a, as_float=False) for a in js], axis=1) if len(js) == len(ws) else np.zeros(w.shape, np.int64)
            err = float(np.max(np.abs(w.sum(axis=1, dtype=np.float64) - 1.0))) if w.size else 0.0
            new, changed = renormalise_weights(w)
            out.append(SkinWeights(m, pi, tuple(ws), jj, new, err, int(changed.sum())))
    return out


def read_skin_weights(path: str | os.PathLike, *, skin: int | str | None = None) -> list[SkinWeights]:
    """Float skin weights of every primitive of the meshes using the chosen skin (see
    ``read_gltf``), renormalised with ``renormalise_weights``. Primitives with integer
    (normalised) weights are skipped."""
    raw = _load(path)
    return _skin_weights(raw, _rig(raw, skin))



def _renormalise_into(raw: _Raw, g: pygltflib.GLTF2, blob: bytearray, rig: _Rig) -> int:
    """Rewrite float skin weights that fail the validator, in place in ``blob``."""
    changed = 0
    done: set[tuple[int, ...]] = set()
    for sw in _skin_weights(raw, rig):
        if not sw.changed or sw.accessors in done:
            continue
        done.add(sw.accessors)
        if any(raw.list("accessors")[a].get("sparse") for a in sw.accessors):
            logger.warning("%s: sparse skin weights are not renormalised", raw.path)
            continue
        for s, a in enumerate(sw.accessors):
            view = g.bufferViews[raw.list("accessors")[a]["bufferView"]]
            start = view.byteOffset + int(raw.list("accessors")[a].get("byteOffset", 0))
            count = int(raw.list("accessors")[a]["count"])
            stride = view.byteStride or 16
            dst = np.ndarray((count, 4), np.float32, buffer=blob, offset=start, strides=(stride, 4))
            dst[...] = sw.weights[:, 4 * s : 4 * s + 4]
        changed += sw.changed
    return changed
