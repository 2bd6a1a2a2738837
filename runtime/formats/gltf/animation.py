"""Reading: every animation of a glTF character sampled on one frame grid as ``Motion``
clips (``read_gltf``), with the key interpolation glTF specifies (LINEAR, STEP,
CUBICSPLINE) and the frame-rate detection from key spacing.

Part of ``motions_runtime.formats.gltf`` (see the package docstring).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motions_runtime import limits
from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.formats.gltf.container import _load, _Raw
from motions_runtime.formats.gltf.rig import _rig, _Rig
from motions_runtime.formats.gltf.skin import _skin_weights
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

logger = logging.getLogger(__package__)  # one logger for the package: "motions_runtime.formats.gltf"

DEFAULT_FPS = 30.0
"""Frame rate used when the key spacing of a file does not reveal one."""


# =============================================================================== skeleton
@dataclass(frozen=True, eq=False)
class GltfCharacter:
    """What ``read_gltf`` returns.

    Attributes:
        path: the file read.
        skeleton: the skin's joints, ``parents[i] < i`` (see ``read_gltf`` for the order).
        joint_nodes: glTF node index of each skeleton joint, (J,).
        animations: every animation of the file by name, sampled at ``fps``.
        mesh_vertex_count: vertices (sum of POSITION counts) of the meshes on nodes that use
            the chosen skin.
        skin_weights_renormalised: True when some skin weights of those meshes do not sum to
            1 within the Khronos validator's tolerance, so that ``read_skin_weights`` returns
            them renormalised and ``add_animations`` rewrites them (e.g. the assimp-converted
            Wuson GLB).
        skin: index of the chosen skin.
        fps: the common frame rate of ``animations``.
    """

    path: Path
    skeleton: Skeleton
    joint_nodes: tuple[int, ...]
    animations: dict[str, Motion]
    mesh_vertex_count: int
    skin_weights_renormalised: bool
    skin: int = 0
    fps: float = DEFAULT_FPS


# =============================================================================== sampling
def _interp_weights(x: np.ndarray, t: np.ndarray, tol: float, step: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key indices i0, i1 and blend w in [0, 1] for sample times ``t`` on key times ``x``
    (clamped outside the key range, as glTF specifies). A sample within ``tol`` of a key
    counts as on it (key times are float32). ``step``: i0 = i1 = the last key at or before t."""
    k = x.shape[0]
    n = t.shape[0]
    if k == 1:
        z = np.zeros(n, np.int64)
        return z, z, np.zeros(n)
    if step:
        i = np.clip(np.searchsorted(x, t + tol, side="right") - 1, 0, k - 1)
        return i, i, np.zeros(n)
    i1 = np.clip(np.searchsorted(x, t + tol, side="right"), 1, k - 1)
    i0 = i1 - 1
    dx = x[i1] - x[i0]
    w = np.where(dx > 0, (t - x[i0]) / np.where(dx > 0, dx, 1.0), 1.0)
    w = np.clip(w, 0.0, 1.0)
    w[np.abs(t - x[i0]) <= tol] = 0.0
    w[np.abs(t - x[i1]) <= tol] = 1.0
    return i0, i1, w


def _hermite(v0, b0, v1, a1, s, dt) -> np.ndarray:
    """glTF CUBICSPLINE between keys (spec Appendix C): values v, out-tangent b0, in-tangent a1."""
    s = s[:, None]
    dt = dt[:, None]
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * v0 + (s3 - 2 * s2 + s) * dt * b0 + (-2 * s3 + 3 * s2) * v1 + (s3 - s2) * dt * a1


def _detect_fps(raw: _Raw, anims: list[dict]) -> float:
    """Most common key spacing over all animation inputs, as a frame rate (snapped to an
    integer when within 1 %); ``DEFAULT_FPS`` when no input has two keys."""
    inputs = {s.get("input") for a in anims for s in a.get("samplers") or []}
    diffs = []
    for i in inputs:
        if isinstance(i, int):
            x = raw.accessor(i)[:, 0]
            if x.shape[0] > 1:
                diffs.append(np.diff(x))
    if not diffs:
        return DEFAULT_FPS
    d = np.round(np.concatenate(diffs), 5)
    d = d[np.isfinite(d) & (d > 0)]          # spacings under 5e-6 s round to 0: no frame rate
    if d.size == 0:
        return DEFAULT_FPS
    vals, counts = np.unique(d, return_counts=True)
    fps = 1.0 / float(vals[np.argmax(counts)])
    r = round(fps)
    if r > 0 and abs(fps - r) < 0.01 * r:
        fps = float(r)
    if not 1.0 <= fps <= 1000.0:
        logger.warning("%s: key spacing gives %.3g fps; using %g", raw.path, fps, DEFAULT_FPS)
        return DEFAULT_FPS
    return fps


def _sample_animation(raw: _Raw, rig: _Rig, anim: dict, ai: int, fps: float, name: str,
                      warned: dict[str, set], interp_cache: dict) -> Motion:
    """One animation on the frame grid ``k / fps`` (see ``read_gltf``)."""
    sk = rig.skeleton
    jnode = rig.node_to_joint

    def fail(msg: str) -> FormatError:
        return raw.fail(f"animation {ai} ({name!r}): {msg}")

    targets, tmax = _channel_targets(raw, rig, anim, fail, warned)
    f = int(round(tmax * fps)) + 1
    j = sk.num_joints
    limits.check_clip(raw.path, f, j, f"animation {ai} ({name!r}) at {fps:g} fps")
    t = np.arange(f) / fps
    local = np.array(np.broadcast_to(sk.rest_rot, (f, j, 4)))
    root = np.array(np.broadcast_to(sk.offsets[0], (f, 3)))
    lin_j, lin_q0, lin_q1, lin_w = [], [], [], []
    size = max(float(np.max(np.linalg.norm(sk.offsets, axis=1))), 1e-9)
    trans: dict[int, np.ndarray] = {}  # joint (not 0) -> (F, 3) animated local translation
    quiet: set[str] = set()

    for (node, path), (smp, x) in targets.items():
        ji = jnode[node]
        out = raw.accessor(smp.get("output", -1))
        interp = smp.get("interpolation", "LINEAR")
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise fail(f"unknown interpolation {interp!r}")
        ncomp = 4 if path == "rotation" else 3
        k = x.shape[0]
        cubic = interp == "CUBICSPLINE"
        if out.shape != ((3 * k) if cubic else k, ncomp):
            raise fail(f"{path} output of node {node} has shape {out.shape}, expected "
                       f"({(3 * k) if cubic else k}, {ncomp}) for {k} keys ({interp})")
        if path == "scale":
            # A Motion holds no scale (no sample file animates one, docs/foundation.md): report it.
            vals = out[1::3] if cubic else out
            if np.max(np.abs(vals - sk.rest_scale[ji])) > 1e-4:
                warned.setdefault("joint scale", set()).add(sk.names[ji])
            continue
        if path == "translation" and ji != 0:
            vals = out[1::3] if cubic else out
            if np.max(np.abs(vals - sk.offsets[ji])) <= 1e-4 * size:
                quiet.add(sk.names[ji])  # constant at the rest offset: nothing to learn
                continue
            dest = trans.setdefault(ji, np.array(np.broadcast_to(sk.offsets[ji], (f, 3))))
        else:
            dest = root
        if k > 1 and np.any(x[1:] < x[:-1]):
            raise fail(f"key times of the {path} sampler of node {node} are not increasing")
        i0, i1, w, exact = _frame_weights(x, t, fps, interp == "STEP", interp_cache)
        if cubic:
            a, v, b = out[0::3], out[1::3], out[2::3]
            val = _hermite(v[i0], b[i0], v[i1], a[i1], w, x[i1] - x[i0])
            if path == "rotation":
                local[:, ji] = rot.q_normalize(val)
            else:
                dest[:] = val
        elif exact:
            if path == "rotation":
                local[:, ji] = out[i0]
            else:
                dest[:] = out[i0]
        elif path == "rotation":
            lin_j.append(ji)
            lin_q0.append(out[i0])
            lin_q1.append(out[i1])
            lin_w.append(w)
        else:
            dest[:] = out[i0] * (1.0 - w[:, None]) + out[i1] * w[:, None]
    if lin_j:
        q = rot.q_slerp(np.stack(lin_q0), np.stack(lin_q1), np.stack(lin_w)[..., None])  # (C, F, 4)
        local[:, lin_j] = np.swapaxes(q, 0, 1)
    if quiet:
        logger.debug("%s: animation %r: translation channels of %d joints hold their rest offset (ignored): %s",
                     raw.path, name, len(quiet), sorted(quiet)[:8])
    tr = tuple(sorted(trans))
    return Motion(sk, local, root, fps, name, tr, np.stack([trans[i] for i in tr], axis=1) if tr else None)


def _channel_targets(raw: _Raw, rig: _Rig, anim: dict, fail, warned: dict[str, set]
                     ) -> tuple[dict[tuple[int, str], tuple[dict, np.ndarray]], float]:
    """The channels of ``anim`` on skin joints, as (node, path) -> (sampler, key times), and
    the last key time over all channels. Key times are checked (finite, within
    ``limits.MAX_SECONDS``); channels that move a node above the skeleton are noted in
    ``warned``; ``fail(msg)`` makes the animation's ``FormatError``."""
    jnode = rig.node_to_joint
    samplers = anim.get("samplers") or []
    channels = anim.get("channels") or []
    targets: dict[tuple[int, str], tuple[dict, np.ndarray]] = {}
    tmax = 0.0
    for ci, c in enumerate(channels):
        tgt = c.get("target") or {}
        s = c.get("sampler")
        if not isinstance(s, int) or not 0 <= s < len(samplers):
            raise fail(f"channel {ci} names missing sampler {s}")
        smp = samplers[s]
        x = raw.accessor(smp.get("input", -1))[:, 0]
        if x.size == 0:
            raise fail(f"sampler {s} has no keys")
        if not np.all(np.isfinite(x)):
            raise fail(f"sampler {s} has key times that are NaN or infinite")
        if float(x[-1]) > limits.MAX_SECONDS:
            raise fail(f"sampler {s} has a key at {float(x[-1]):.6g} s, over the limit of {limits.MAX_SECONDS:g} s")
        tmax = max(tmax, float(x[-1]))
        node, path = tgt.get("node"), tgt.get("path")
        if node in jnode and path in ("rotation", "translation", "scale"):
            targets[(node, path)] = (smp, x)  # a repeated (node, path): the last one wins
        elif node in rig.above_nodes and path in ("rotation", "translation", "scale"):
            # a node above the skeleton (its transform is Skeleton.base): report if it moves
            ref = rig.above_nodes[node][("translation", "rotation", "scale").index(path)]
            vals = raw.accessor(smp.get("output", -1))
            if smp.get("interpolation") == "CUBICSPLINE":
                vals = vals[1::3]
            if vals.shape[1:] == ref.shape:
                dev = np.abs(vals - ref)
                if path == "rotation":
                    dev = np.minimum(dev, np.abs(vals + ref))
                if np.max(dev) > 1e-5 * max(1.0, float(np.max(np.abs(ref)))):
                    nm = raw.list("nodes")[node].get("name") or f"node_{node}"
                    warned.setdefault(f"{path} of node above the skeleton (base)", set()).add(str(nm))
    return targets, tmax


def _frame_weights(x: np.ndarray, t: np.ndarray, fps: float, step: bool, cache: dict
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """``_interp_weights`` of key times ``x`` on the frame times ``t``, cached per file by
    (frames, step, keys), and whether every frame falls on a key (``exact``: then ``i0`` is
    that key and no interpolation is needed)."""
    ck = (t.shape[0], step, x.tobytes())
    hit = cache.get(ck)
    if hit is None:
        i0, i1, w = _interp_weights(x, t, 1e-4 / fps, step=step)
        # keys on the frame grid: no interpolation needed (w is 0 or 1 everywhere)
        exact = not np.any((w > 0) & (w < 1))
        if exact:
            i0 = np.where(w >= 1, i1, i0)
        hit = (i0, i1, w, exact)
        cache[ck] = hit
    return hit


def read_gltf(path: str | os.PathLike, *, fps: float | None = None,
              skin: int | str | None = None) -> GltfCharacter:
    """Read a skinned character and all its animations from a ``.glb`` or ``.gltf`` file.

    Skeleton (DESIGN §2):
        * Skin: ``skin`` (index or name) if given, else the skin used by the mesh nodes with
          the most vertices (the first skin when no mesh node uses one).
        * Joints are that skin's ``joints``, kept in skin order when it is already
          topological (``parents[i] < i``), else in depth-first pre-order of the node tree
          (children in file order). A joint's parent is its nearest ancestor node that is a
          joint; several roots are allowed (0 A.D. wolf, Wuson).
        * Rest offsets / rotations / scales are the nodes' TRS (``matrix`` nodes are
          decomposed with ``rotations.matrix_to_trs``); ``base`` is the world matrix of the
          nodes above root joint 0; ``unit`` is 1 (glTF is metres).

    Animations: every animation becomes a ``Motion`` named as in the file (unnamed ones
    ``animation_<i>``, repeated names get ``.1``, ``.2``), sampled at ``t = k / fps`` for
    ``k = 0 .. round(t_last * fps)`` (glTF time starts at 0; before its first key and after
    its last a channel holds its end value). LINEAR rotations are slerped, translations
    lerped, STEP holds, CUBICSPLINE is evaluated as a Hermite spline (rotations then
    normalised). One-key channels hold; joints without a channel keep their rest rotation;
    sparse accessors are decoded. ``root_pos`` is the translation of joint 0 (animated, else
    its rest offset). Translation channels of other joints (other roots and non-root
    joints) that leave the rest offset by more than 1e-4 of the largest offset anywhere in
    the clip become ``Motion.translated`` / ``joint_pos`` (0 A.D. files animate many: pelvis,
    legs, ears, props, the wolf's extra roots; counts in docs/foundation.md); those that
    hold the rest offset are ignored (debug log). Scale channels do not fit a ``Motion``
    (no sample file animates one): they stay at rest, with one logged warning per file
    when they move by more than 1e-4 of the scale.
    Channels on non-joint nodes are ignored; when they animate a node above the skeleton
    (whose rest transform is ``base``, e.g. Wuson's 'Root' bob in Wuson_Run) a warning says
    so.

    Args:
        path: the file.
        fps: sampling rate of every clip; ``None`` detects it from the most common key
            spacing of the file (30 for 0 A.D. and the assimp files, 60 for Minetest),
            falling back to ``DEFAULT_FPS``.
        skin: which skin to read (index or name); ``None`` chooses as above.

    Raises:
        FormatError: the file is not glTF 2.0, has no skin, or holds malformed data; the
            message names the file and the problem.
    """
    raw = _load(path)
    rig = _rig(raw, skin)
    anims = raw.list("animations")
    if fps is None:
        fps = _detect_fps(raw, anims)
    elif not (np.isfinite(fps) and fps > 0):
        raise FormatError(raw.path, f"fps must be positive, got {fps}")
    out: dict[str, Motion] = {}
    warned: dict[str, set] = {}
    cache: dict = {}
    for ai, a in enumerate(anims):
        nm = str(a.get("name") or f"animation_{ai}")
        base, n = nm, 0
        while nm in out:
            n += 1
            nm = f"{base}.{n}"
        try:
            out[nm] = _sample_animation(raw, rig, a, ai, float(fps), nm, warned, cache)
        except MotionsError as e:
            if isinstance(e, FormatError):
                raise
            raise raw.fail(f"animation {ai} ({nm!r}): {e}") from None
    for kind, joints in warned.items():
        logger.warning("%s: animated %s of %s ignored (kept at rest)", raw.path, kind, sorted(joints)[:8])
    renorm = any(w.changed > 0 for w in _skin_weights(raw, rig))
    return GltfCharacter(raw.path, rig.skeleton, rig.joint_nodes, out, rig.vertex_count, renorm, rig.skin, float(fps))



def animation_names(path: str | os.PathLike) -> list[str]:
    """The names of the animations stored in a ``.glb`` / ``.gltf`` file (unnamed ones
    skipped), read from its JSON without sampling anything: what ``add_animations`` refuses
    to add again."""
    return [a["name"] for a in _load(path).list("animations") if isinstance(a, dict) and a.get("name")]
