"""Body parts of any skeleton: torso, left/right arm, left/right leg (DESIGN §3).

The paper's energy loss (Eq. 9) compares motion energy per body part, so every character —
a human, a horse, a bird, a creature whose joints are called ``j0..jN`` — needs its joints
split into the five groups of ``BODY_PARTS``. Joints that are not part of the body (prop
bones such as shields, weapons, capes, sheaths, quivers; detached IK targets) go to
``props`` and to no group.

How (in this order; ``BodyParts.method`` says which one decided):

1. ``override``: a per-character JSON/dict ``{"left_arm": ["name", ...], ...}`` fixes the
   groups it names (joints it moves leave their automatic group; joints of a named group
   that it does not list go to the torso).
2. ``names``: a joint whose name has a side (``Left``/``Right``, ``L``/``R`` as a word,
   prefix or suffix in any spelling, ``l_``, ``_L``, ``.L``, ``lHand``, Panda3D's
   ``lf``/``rf``/``lr``/``rr`` = left/right front/rear) and a limb word (arm, hand,
   shoulder, clavicle, humerus, wing, fin, fore/front, ... -> arm; leg, thigh, shin, foot,
   hip, femur, hind/back/rear, ... -> leg; fore/front/hind/back qualifiers win) starts a
   limb; its whole subtree belongs to it. Face words (ear, eye, jaw, ...) never start a
   limb. A quadruped's forelegs are its arms, a bird's wings are arms. A second chain that
   claims an already found limb from a root of its own (Panda3D's ``Dummy_lf_foot_heel``
   IK target) is a helper and goes to ``props``.
3. ``geometry``: mirror-symmetric pairs of chains branching from the torso (same parent,
   similar length, mirror images about a vertical plane) are the limbs; the two longest
   pairs are kept. Up is +Y after ``Skeleton.base``; forward is found from the rest pose
   (the feet's last bones point forward; short symmetric torso pairs such as ears or eyes
   sit at the head end; the farthest torso joint is the head; with no clear cue, glTF's
   convention that characters face +Z decides); left = up x forward (a
   character facing +Z has its left at +X). Pairs that end near the ground are legs,
   higher ones arms; when both pairs stand on the ground (a quadruped) the front pair is
   the arms. A single pair is legs if it hangs below its attachment, else arms (wings).

``feet`` / ``hands`` are the end joints of the leg / arm chains (the end of the longest
path of each group, left first), used by foot-contact metrics.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motions_runtime.errors import FormatError, SkeletonError, read_json_file
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

BODY_PARTS: tuple[str, ...] = ("torso", "left_arm", "right_arm", "left_leg", "right_leg")


@dataclass(frozen=True, eq=False)
class BodyParts:
    """The five body-part groups of a skeleton.

    Attributes:
        groups: joint indices per part name of ``BODY_PARTS`` (every key present, possibly
            empty); together with ``props`` every joint appears exactly once.
        props: joints that belong to no body part (prop bones, detached IK helpers).
        feet: end joints of the leg chains (left leg first), for foot-contact metrics.
        hands: end joints of the arm chains (left arm first).
        method: ``"names"``, ``"geometry"`` or ``"override"``.
    """

    groups: dict[str, tuple[int, ...]]
    props: tuple[int, ...]
    feet: tuple[int, ...]
    hands: tuple[int, ...]
    method: str

    @property
    def num_joints(self) -> int:
        return sum(len(g) for g in self.groups.values()) + len(self.props)

    def labels(self) -> np.ndarray:
        """Part index (into ``BODY_PARTS``) of every joint, (J,) int; -1 for props."""
        out = np.full(self.num_joints, -1, dtype=np.int64)
        for k, name in enumerate(BODY_PARTS):
            out[list(self.groups[name])] = k
        return out

    def matrix(self) -> np.ndarray:
        """Averaging weights (5, J) float64: row g holds 1/|g| on the joints of part g
        (a zero row for an empty part), so ``matrix() @ values`` is ``group_average``."""
        w = np.zeros((len(BODY_PARTS), self.num_joints))
        for k, name in enumerate(BODY_PARTS):
            idx = list(self.groups[name])
            if idx:
                w[k, idx] = 1.0 / len(idx)
        return w

    def named(self, skeleton: Skeleton) -> dict[str, list[str]]:
        """The groups (and ``"props"``) as joint names, e.g. for writing an override."""
        d = {k: [skeleton.names[i] for i in v] for k, v in self.groups.items()}
        d["props"] = [skeleton.names[i] for i in self.props]
        return d


def group_average(values: np.ndarray, parts: BodyParts) -> np.ndarray:
    """Mean of per-joint ``values`` (..., J, D) over each body part -> (..., 5, D), in the
    order of ``BODY_PARTS`` (the per-part energies of the paper's Eq. 9). Props are
    ignored; an empty part averages to zeros."""
    values = np.asarray(values)
    if values.ndim < 2 or values.shape[-2] != parts.num_joints:
        raise SkeletonError(f"values must be (..., {parts.num_joints}, D), got {values.shape}")
    w = parts.matrix().astype(values.dtype if np.issubdtype(values.dtype, np.floating) else np.float64)
    return np.einsum("gj,...jd->...gd", w, values)


# --------------------------------------------------------------------------- names
_SPLIT = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")
_LEFT = {"l", "left", "lf", "lr", "lft"}
_RIGHT = {"r", "right", "rf", "rr", "rgt", "rt"}
_PROP_WORDS = ("shield", "weapon", "cape", "sheath", "scabbard", "quiver", "ammo", "projectile",
               "helmet", "guard", "rein", "prop", "sword", "spear", "arrow", "saddle", "attach",
               "socket", "holster", "backpack")
_PROP_EXACT = {"ik", "pole", "target", "ctrl", "control", "locator", "bow", "axe", "gun"}
_FACE = ("ear", "eye", "brow", "lid", "cheek", "lip", "mouth", "jaw", "horn", "antler", "tusk",
         "whisker", "tongue", "tooth", "teeth", "nostril", "nose", "mane", "hair", "breast")
_ARM_SUB = ("arm", "hand", "finger", "thumb", "wing", "shoulder", "shouder", "shldr", "clavicle",
            "collar", "elbow", "wrist", "humer", "ulna", "radius", "digit", "palm", "pinky",
            "index", "scapula", "knuckle", "flipper")
_ARM_EXACT = {"ring", "middle", "fin", "pectoral"}
_LEG_SUB = ("leg", "thigh", "shin", "calf", "knee", "ankle", "foot", "feet", "toe", "hip", "femur",
            "tibia", "hoof", "heel", "fibula", "hock", "paw", "talon")
_FRONT_SUB = ("fore", "front")
_HIND_SUB = ("hind", "rear", "back")
_TORSO_WORDS = ("spine", "neck", "head", "chest", "pelvis", "torso", "abdomen")


def name_tokens(name: str) -> list[str]:
    """Lower-case words of a joint name: split at non-alphanumerics and camel case
    (``LHipJoint`` -> ``["l", "hip", "joint"]``, ``ForeLeg_L_01`` -> ``["fore", "leg", "l",
    "01"]``, ``mixamorig:LeftUpLeg`` -> ``["mixamorig", "left", "up", "leg"]``)."""
    out: list[str] = []
    for part in re.split(r"[^A-Za-z0-9]+", name):
        out.extend(t.lower() for t in _SPLIT.findall(part))
    return out


def name_side(name: str) -> int:
    """+1 for a left joint, -1 for a right one, 0 when the name has no side."""
    toks = name_tokens(name)
    left = any(t in _LEFT for t in toks)
    right = any(t in _RIGHT for t in toks)
    return int(left) - int(right)


def _has(toks: list[str], subs: tuple[str, ...]) -> bool:
    return any(s in t for t in toks for s in subs)


def _starts(toks: list[str], words: tuple[str, ...]) -> bool:
    return any(t.startswith(w) for t in toks for w in words)


def _is_prop_name(toks: list[str]) -> bool:
    return _has(toks, _PROP_WORDS) or any(t in _PROP_EXACT for t in toks)


def _limb_kind(name: str) -> str | None:
    """"arm", "leg" or None from a joint name's words (sides are handled elsewhere)."""
    toks = name_tokens(name)
    if _starts(toks, _FACE):
        return None
    if any(t in ("lf", "rf") for t in toks):
        return "arm"
    if any(t in ("lr", "rr") for t in toks):
        return "leg"
    arm = _has(toks, _ARM_SUB) or any(t in _ARM_EXACT for t in toks)
    leg = _has(toks, _LEG_SUB)
    front = any(s in t and not t.startswith("forearm") for t in toks for s in _FRONT_SUB)
    hind = _has(toks, _HIND_SUB)
    if (leg or arm) and front and not hind:
        return "arm"
    if leg and hind:
        return "leg"
    if leg:
        return "leg"
    if arm:
        return "arm"
    return None


# --------------------------------------------------------------------------- structure
def child_lists(parents: np.ndarray, mask: np.ndarray) -> list[list[int]]:
    """Children of every joint, (J,) lists, keeping only links between joints in ``mask``."""
    ch: list[list[int]] = [[] for _ in parents]
    for i, p in enumerate(parents):
        if p >= 0 and mask[i] and mask[p]:
            ch[p].append(i)
    return ch


def _subtree(ch: list[list[int]], i: int) -> list[int]:
    out, stack = [], [i]
    while stack:
        k = stack.pop()
        out.append(k)
        stack.extend(ch[k])
    return sorted(out)


def longest_path(ch: list[list[int]], pos: np.ndarray, i: int) -> list[int]:
    """The longest path (by bone length, then by joint count) from ``i`` down to a leaf.
    Relies on the skeleton's order (children have larger indices than their parent)."""
    sub = _subtree(ch, i)
    best: dict[int, tuple[float, int, int]] = {}  # joint -> (length, count, next joint or -1)
    for k in reversed(sub):
        r = (0.0, 1, -1)
        for c in ch[k]:
            ln = best[c][0] + float(np.linalg.norm(pos[c] - pos[k]))
            if (ln, best[c][1] + 1) > (r[0], r[1]):
                r = (ln, best[c][1] + 1, c)
        best[k] = r
    path = [i]
    while best[path[-1]][2] >= 0:
        path.append(best[path[-1]][2])
    return path


def _props(sk: Skeleton, use_names: bool) -> np.ndarray:
    """Prop mask (J,): prop names (and their descendants) and detached helper joints (a
    root other than joint 0 with no children, e.g. IK targets and poles)."""
    j = len(sk)
    prop = np.zeros(j, dtype=bool)
    nchild = np.bincount(sk.parents[sk.parents >= 0], minlength=j)
    for i in range(j):
        p = sk.parents[i]
        if p >= 0 and prop[p]:
            prop[i] = True
        elif use_names and _is_prop_name(name_tokens(sk.names[i])):
            prop[i] = True
        elif p < 0 and i > 0 and nchild[i] == 0 and j > 1:
            prop[i] = True
    if prop.all():
        prop[:] = False
    return prop


def _finish(sk: Skeleton, label: np.ndarray, method: str) -> BodyParts:
    """Groups, feet and hands from a label array (index into BODY_PARTS, -1 = prop)."""
    pos, _ = sk.rest_global()
    groups = {name: tuple(int(i) for i in np.flatnonzero(label == k)) for k, name in enumerate(BODY_PARTS)}
    ends: dict[str, int] = {}
    for k, name in enumerate(BODY_PARTS[1:], start=1):
        idx = groups[name]
        if not idx:
            continue
        in_group = label == k
        tops = [i for i in idx if sk.parents[i] < 0 or not in_group[sk.parents[i]]]
        gch = child_lists(sk.parents, in_group)
        paths = [longest_path(gch, pos, t) for t in tops]
        path = max(paths, key=lambda pth: (sum(np.linalg.norm(np.diff(pos[pth], axis=0), axis=1)), len(pth)))
        ends[name] = path[-1]
    feet = tuple(ends[n] for n in ("left_leg", "right_leg") if n in ends)
    hands = tuple(ends[n] for n in ("left_arm", "right_arm") if n in ends)
    return BodyParts(groups, tuple(int(i) for i in np.flatnonzero(label < 0)), feet, hands, method)


# --------------------------------------------------------------------------- by names
def _by_names(sk: Skeleton, prop: np.ndarray) -> np.ndarray | None:
    j = len(sk)
    label = np.where(prop, -1, 0)
    sides = np.array([name_side(n) for n in sk.names])
    kinds = [_limb_kind(n) for n in sk.names]
    torso_word = np.array([_has(name_tokens(n), _TORSO_WORDS) and sides[i] == 0 for i, n in enumerate(sk.names)])
    ch = child_lists(sk.parents, ~prop)
    code = {("arm", 1): 1, ("arm", -1): 2, ("leg", 1): 3, ("leg", -1): 4}
    for i in range(j):
        if prop[i]:
            continue
        p = sk.parents[i]
        if p >= 0 and label[p] > 0:
            label[i] = label[p]
            continue
        if sides[i] == 0 or kinds[i] is None:
            continue
        sub = _subtree(ch, i)
        # A limb never contains the other side or the spine (e.g. a root called "Pelvis_L").
        if any(sides[k] == -sides[i] for k in sub) or any(torso_word[k] for k in sub if k != i):
            continue
        label[i] = code[(kinds[i], int(sides[i]))]
    # Extend a limb up through same-side, single-child joints the words missed
    # (the elephant's "Shouder_R" above "Arm_R").
    for i in range(j):
        if label[i] <= 0:
            continue
        p = sk.parents[i]
        while (p >= 0 and label[p] == 0 and sides[p] == sides[i] and sides[p] != 0
               and len(ch[p]) == 1 and kinds[p] is None and not _starts(name_tokens(sk.names[p]), _FACE)):
            label[p] = label[i]
            p = sk.parents[p]
    # A limb has one chain: a second, detached one (a root of its own) claiming the same
    # limb is a helper such as Panda3D's "Dummy_lf_foot_heel" IK target -> props.
    pos, _ = sk.rest_global()
    for code_ in range(1, 5):
        tops = [i for i in range(j) if label[i] == code_ and (sk.parents[i] < 0 or label[sk.parents[i]] != code_)]
        if len(tops) < 2:
            continue
        lengths = {t: _chain_length(pos, -1, longest_path(ch, pos, t)) for t in tops}
        keep = max(tops, key=lambda t: (sk.parents[t] >= 0, lengths[t]))
        for t in tops:
            if t != keep and sk.parents[t] < 0:
                label[_subtree(ch, t)] = -1
    counts = np.bincount(label[label > 0], minlength=5)
    if not ((counts[1] and counts[2]) or (counts[3] and counts[4])):
        return None
    return label


# --------------------------------------------------------------------------- by geometry
@dataclass
class _Pair:
    parent: int  # -1: both are roots
    a: int
    b: int
    length: float
    path_a: list[int]
    path_b: list[int]
    lateral: np.ndarray  # unit horizontal vector from b to a


def _chain_length(pos: np.ndarray, parent: int, path: list[int]) -> float:
    ln = float(np.sum(np.linalg.norm(np.diff(pos[path], axis=0), axis=1))) if len(path) > 1 else 0.0
    if parent >= 0:
        ln += float(np.linalg.norm(pos[path[0]] - pos[parent]))
    return ln


def _pairs(sk: Skeleton, pos: np.ndarray, body: np.ndarray) -> list[_Pair]:
    """Mirror-symmetric sibling chains, longest first."""
    ch = child_lists(sk.parents, body)
    groups = {p: ch[p] for p in range(len(sk)) if body[p] and len(ch[p]) >= 2}
    roots = [i for i in range(len(sk)) if body[i] and sk.parents[i] < 0]
    if len(roots) >= 2:
        groups[-1] = roots
    out = []
    for p, kids in groups.items():
        info = {}
        for c in kids:
            path = longest_path(ch, pos, c)
            info[c] = (path, _chain_length(pos, p, path), pos[_subtree(ch, c)].mean(axis=0))
        for ia, a in enumerate(kids):
            for b in kids[ia + 1:]:
                pa, la, ma = info[a]
                pb, lb, mb = info[b]
                length = 0.5 * (la + lb)
                if length <= 1e-9 or abs(la - lb) > 0.25 * length or abs(len(pa) - len(pb)) > 1:
                    continue
                # Compare the main paths (first / last joints) and subtree means.
                d = ma - mb
                dh = np.array([d[0], 0.0, d[2]])
                if np.linalg.norm(dh) < 0.1 * length or abs(d[1]) > 0.2 * length:
                    continue
                n = dh / np.linalg.norm(dh)
                mid = 0.5 * (ma + mb)
                ok = True
                for u, v in ((pos[pa[-1]], pos[pb[-1]]), (pos[pa[0]], pos[pb[0]]), (ma, mb)):
                    refl = u - 2.0 * np.dot(u - mid, n) * n
                    if np.linalg.norm(refl - v) > 0.25 * length:
                        ok = False
                        break
                if ok:
                    out.append(_Pair(p, a, b, length, pa, pb, n))
    out.sort(key=lambda q: -q.length)
    return out


def _by_geometry(sk: Skeleton, prop: np.ndarray) -> np.ndarray:
    """Body-part labels of the non-prop joints from the rest pose alone (lateral axis, then
    forward, then arms or legs). Long (~85 lines) on purpose: one geometric argument whose
    steps share the axes they derive; split, each step would take and return the same six
    arrays."""
    j = len(sk)
    label = np.where(prop, -1, 0)
    body = ~prop
    if body.sum() < 3:
        return label
    pos, _ = sk.rest_global()
    ch = child_lists(sk.parents, body)
    pairs = _pairs(sk, pos, body)
    limbs: list[_Pair] = []
    taken = np.zeros(j, dtype=bool)
    for q in pairs:
        if len(limbs) == 2:
            break
        if limbs and q.length < 0.2 * limbs[0].length:
            break
        sa, sb = _subtree(ch, q.a), _subtree(ch, q.b)
        if taken[sa].any() or taken[sb].any() or (q.parent >= 0 and taken[q.parent]):
            continue
        if limbs and abs(np.dot(q.lateral, limbs[0].lateral)) < np.cos(np.deg2rad(30)):
            continue
        limbs.append(q)
        taken[sa] = taken[sb] = True
    if not limbs:
        log.info("no symmetric limb chains found: every joint is torso")
        return label
    up = np.array([0.0, 1.0, 0.0])
    lat = limbs[0].lateral
    f0 = np.cross(lat, up)  # horizontal, perpendicular to the lateral axis
    f0 /= np.linalg.norm(f0)
    ground = pos[body, 1].min()
    height = max(np.ptp(pos[body, 1]), 1e-9)

    def end_y(q: _Pair) -> float:
        return 0.5 * (pos[q.path_a[-1], 1] + pos[q.path_b[-1], 1])

    def on_ground(q: _Pair) -> bool:
        return end_y(q) - ground < 0.12 * height

    # --- forward: feet, short symmetric torso pairs (ears, eyes), the farthest torso joint.
    vote = 0.0
    for q in limbs:
        if not on_ground(q):
            continue
        for path in (q.path_a, q.path_b):
            if len(path) >= 2:
                seg = pos[path[-1]] - pos[path[-2]]
                vote += float(np.dot(seg, f0)) / max(np.linalg.norm(seg), 1e-9)
    attach = np.array([pos[q.parent] if q.parent >= 0 else 0.5 * (pos[q.a] + pos[q.b]) for q in limbs])
    centre = attach.mean(axis=0)
    reach = max(q.length for q in limbs)
    short = [q for q in pairs if not taken[q.a] and not taken[q.b] and q.parent >= 0 and not taken[q.parent]]
    if short:
        m = np.mean([0.5 * (pos[q.a] + pos[q.b]) for q in short], axis=0)
        vote += float(np.clip(np.dot(m - centre, f0) / (0.25 * reach), -1.0, 1.0))
    torso = np.flatnonzero(body & ~taken)
    if len(torso):
        far = torso[np.argmax(np.linalg.norm(pos[torso] - centre, axis=1))]
        vote += 0.6 * float(np.clip(np.dot(pos[far] - centre, f0) / (0.25 * reach), -1.0, 1.0))
    if abs(vote) < 0.5:
        # No clear cue (e.g. a biped without toe bones): lean on glTF's convention that a
        # character faces +Z.
        vote += 0.5 * float(np.sign(np.dot(f0, [0.0, 0.0, 1.0])) or 1.0)
    forward = f0 * np.sign(vote)
    left = np.cross(up, forward)

    # --- arms or legs
    kinds: list[str]
    if len(limbs) == 2:
        g0, g1 = on_ground(limbs[0]), on_ground(limbs[1])
        if g0 and g1:
            front = [float(np.dot(0.5 * (pos[q.path_a].mean(0) + pos[q.path_b].mean(0)), forward)) for q in limbs]
            kinds = ["arm", "leg"] if front[0] > front[1] else ["leg", "arm"]
        elif g0 != g1:
            kinds = ["leg", "arm"] if g0 else ["arm", "leg"]
        else:
            kinds = ["leg", "arm"] if end_y(limbs[0]) < end_y(limbs[1]) else ["arm", "leg"]
    else:
        q = limbs[0]
        top = pos[q.parent, 1] if q.parent >= 0 else 0.5 * (pos[q.a, 1] + pos[q.b, 1])
        kinds = ["leg"] if on_ground(q) or top - end_y(q) > 0.3 * q.length else ["arm"]
    for q, kind in zip(limbs, kinds):
        side_a = 1 if np.dot(pos[_subtree(ch, q.a)].mean(0) - centre, left) >= np.dot(
            pos[_subtree(ch, q.b)].mean(0) - centre, left) else -1
        for c, s in ((q.a, side_a), (q.b, -side_a)):
            code = {("arm", 1): 1, ("arm", -1): 2, ("leg", 1): 3, ("leg", -1): 4}[(kind, s)]
            label[_subtree(ch, c)] = code
    return label


# --------------------------------------------------------------------------- public
def _load_override(override: dict | str | os.PathLike) -> tuple[dict, str | None]:
    if isinstance(override, dict):
        return override, None
    path = Path(override)
    data = read_json_file(path, "body-part override")
    if not isinstance(data, dict):
        raise FormatError(path, "a body-part override must be a JSON object {part: [joint names]}")
    return data, str(path)


def _apply_override(sk: Skeleton, label: np.ndarray, override: dict, where: str | None) -> np.ndarray:
    def fail(msg: str):
        if where is not None:
            raise FormatError(where, msg)
        raise SkeletonError(f"body-part override: {msg}")

    allowed = set(BODY_PARTS) | {"props"}
    bad = sorted(set(override) - allowed)
    if bad:
        fail(f"unknown keys {bad}; allowed are {sorted(allowed)}")
    label = label.copy()
    seen: dict[str, str] = {}
    for key, names in override.items():
        if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
            fail(f"{key!r} must be a list of joint names")
        code = -1 if key == "props" else BODY_PARTS.index(key)
        label[label == code] = 0
    for key, names in override.items():
        code = -1 if key == "props" else BODY_PARTS.index(key)
        for n in names:
            if n not in sk:
                fail(f"{key!r} names joint {n!r}, which the skeleton lacks")
            if n in seen and seen[n] != key:
                fail(f"joint {n!r} is listed in both {seen[n]!r} and {key!r}")
            seen[n] = key
            label[sk.index(n)] = code
    return label


def body_parts(skeleton: Skeleton, override: dict | str | os.PathLike | None = None) -> BodyParts:
    """Split a skeleton's joints into ``BODY_PARTS`` (plus ``props``); see the module doc.

    Args:
        skeleton: any ``Skeleton``; its rest pose (after ``base``, Y-up) is used when the
            names say nothing.
        override: ``{"left_arm": [joint names], ..., "props": [...]}`` or the path of such a
            JSON file; the parts it names are taken as given.

    Raises:
        FormatError: an unreadable or invalid override file; ``SkeletonError`` for an
        invalid override dict (unknown part or joint).
    """
    prop = _props(skeleton, use_names=True)
    label = _by_names(skeleton, prop)
    method = "names"
    if label is None:
        label = _by_geometry(skeleton, _props(skeleton, use_names=True))
        method = "geometry"
    if override is not None:
        data, where = _load_override(override)
        label = _apply_override(skeleton, label, data, where)
        method = "override"
    return _finish(skeleton, label, method)


def body_parts_from_geometry(skeleton: Skeleton) -> BodyParts:
    """Body parts from the rest pose only, ignoring every joint name (detached helper
    joints still go to props). Used as the fallback of ``body_parts`` and to check it."""
    return _finish(skeleton, _by_geometry(skeleton, _props(skeleton, use_names=False)), "geometry")
