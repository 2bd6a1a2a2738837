"""The style library: style-labelled canonical windows for stage 1 (DESIGN §4).

What we have instead of 100STYLE:

1. **0 A.D. clip names.** The hand-animated 0 A.D. biped clips carry real style variants in
   their names (``citizen/walk_relax_f``, ``infantry/spearman/walk_ready_shield``, ...);
   ``zeroad_labels`` parses a name into an (action, style) pair with text phrases and
   ``zeroad_style_samples`` windows such clips.
2. **Operators on real clips.** ``build_style_library`` applies the named, parametric
   operators of ``style_ops.STYLES`` (old, proud, sad, bouncy, zombie, ...) at a few
   intensities to real canonical clips (CMU, DeepMimic, Boxing, 0 A.D., retargeted), and
   cuts the results into fixed-length windows labelled with the operator's paraphrases.
   The truth is known, so style accuracy can be measured exactly.
3. **Real style data.** ``load_bvh_style_folder`` reads 100STYLE's layout
   (``root/<Style>/<Style>_<Content>.bvh`` with content codes FW, BW, FR, BR, SW, SR, ID,
   TR1-3 and an optional ``root/Frame_Cuts.csv`` of ``<Content>_START/_STOP`` frames per
   ``STYLE_NAME``) or any folder of BVH files labelled by sub-folder.

``split`` holds out whole source clips, so no window of a held-out clip is in training.
Everything here is numpy only (no torch), like ``style_ops``.
"""

from __future__ import annotations

import csv
import importlib
import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.canonical import CANONICAL_JOINTS
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.motion import Motion
from motions_runtime.spec import CANONICAL_FPS
from motions_training.style_ops import STYLES, StyleOp, get_style, heading_yaw

log = logging.getLogger(__name__)

Y = np.array([0.0, 1.0, 0.0])


class StyleLibraryError(MotionsError):
    """The style library got bad input (sources, parameters) or lacks a reader."""


@dataclass(frozen=True, eq=False)
class StyleSample:
    """One labelled training window.

    Attributes:
        motion: the canonical window (``Motion`` on ``canonical_skeleton()``, ``fps`` frames/s).
        style: the style's name (an operator name, a 0 A.D. style, a 100STYLE folder).
        action: what the body does (walk, run, idle, ...).
        labels: text phrases describing the style (training paraphrases).
        source: the source clip's name (``split`` groups by it).
        intensity: the operator intensity (1.0 for real, unmodified style data).
    """

    motion: Motion
    style: str
    action: str
    labels: tuple[str, ...]
    source: str
    intensity: float = 1.0


# =========================================================================== 0 A.D. names
_ACTIONS: tuple[tuple[str, str], ...] = (
    ("death", "die"), ("attack", "attack"), ("capturing", "capture"), ("promotion", "celebrate"),
    ("build", "build"), ("healing", "heal"), ("pray", "pray"), ("farming", "farm"), ("seeding", "sow"),
    ("slaughter", "slaughter"), ("gather", "gather"), ("idle", "idle"), ("walk", "walk"), ("jog", "jog"),
    ("run", "run"), ("move", "move"), ("carry", "walk"),
)
_GERUND = {
    "die": "dying", "attack": "attacking", "capture": "capturing a building", "celebrate": "celebrating a promotion",
    "build": "building", "heal": "healing someone", "pray": "praying", "farm": "farming", "sow": "sowing seeds",
    "slaughter": "slaughtering an animal", "gather": "gathering", "idle": "standing idle", "walk": "walking",
    "jog": "jogging", "run": "running", "move": "moving",
}
# token -> (style key, phrase); None drops the token from the style.
_STYLE_TOKENS: dict[str, tuple[str, str] | None] = {
    "relax": ("relaxed", "in a relaxed way"),
    "ready": ("combat_ready", "ready for combat"),
    "shield": ("shield", "with a shield"),
    "shieldsmall": ("small_shield", "with a small shield"),
    "shieldarm": ("shield_arm", "with a shield on the arm"),
    "shieldcape": ("shield_cape", "with a shield and a cape"),
    "minister": ("minister", "with a minister's dignity"),
    "aggresive": ("aggressive", "aggressively"),  # sic, as in the game's file name
    "aggressive": ("aggressive", "aggressively"),
    "2h": ("two_handed", "with a two-handed weapon"),
    "celt": ("celtic", "with a celtic shield"),
    "rome": ("roman", "with a roman shield"),
    "thureo": ("thureos", "with a thureos shield"),
    "melee": ("melee", "in close combat"),
    "ranged": ("ranged", "with a ranged weapon"),
    "hip": ("from_hip", "shooting from the hip"),
    "knife": ("knife", "with a knife"),
    "front": ("front", "at the front"),
    "back": ("back", "at the back"),
    "left": ("left", "on the left"),
    "right": ("right", "on the right"),
    "top": ("top", "on top"),
    "light": ("light", "a light one"),
    "med": ("medium", "a medium one"),
    "long": None, "short": None, "operator": None,
}
_RESOURCES = {"grain": "grain", "meat": "meat", "ore": "ore", "wood": "wood", "berries": "berries", "fruit": "fruit",
              "mine": "ore in a mine", "fish": "fish"}
_TOOLS = {"hoe": "a hoe", "pickaxe": "a pickaxe", "shovel": "a shovel", "axe": "an axe"}
_ROLES = {"f": ("female", "a woman"), "m": ("male", "a man"), "h": ("healer", "a healer"), "t": ("trader", "a trader")}
_CIVS = {"gaul": "gaulish", "han": "han chinese", "hele": "hellenic", "maur": "mauryan", "pers": "persian",
         "ptol": "ptolemaic"}
_SUBJECTS = {"citizen": "a citizen", "gatherer": "a worker", "infantry": "a soldier",
             "formations": "soldiers in formation", "fisher": "a fisherman"}
_ACTION_TOKENS = {w for w, _ in _ACTIONS}


def _article(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def zeroad_labels(clip_name: str) -> tuple[str, str, tuple[str, ...]]:
    """Parse a 0 A.D. biped clip name into ``(action, style, phrases)``.

    ``citizen/walk_relax_f`` -> ("walk", "relaxed_female", ("a woman walking in a relaxed
    way", ...)); ``infantry/spearman/walk_ready`` -> ("walk", "combat_ready", ...);
    ``gatherer/walk_hoe`` -> ("walk", "carrying_hoe", ...); ``citizen/idle_minister_01`` ->
    ("idle", "minister", ...). The style is the underscore-joined list of the name's style
    tokens in order (relaxed, combat-ready, with shield, female / male, minister,
    aggressive, carrying a tool or a load, formation and position, civilisation, ...), or
    "neutral" when there is none. Numbers and single-letter variant suffixes (``_a``) are
    dropped; in ``citizen/`` clips ``h`` and ``t`` are read as healer and trader (a guess
    from the game's unit classes: the names do not say).
    """
    parts = [p for p in str(clip_name).strip().strip("/").split("/") if p]
    if not parts:
        raise StyleLibraryError(f"empty 0 A.D. clip name {clip_name!r}")
    category, groups, leaf = parts[0].lower(), [p.lower() for p in parts[1:-1]], parts[-1].lower()
    tokens = [t for t in re.split(r"[_\-\s]+", leaf) if t]
    action = next((a for key, a in _ACTIONS if key in tokens), None)
    if action is None:
        action = "move" if category == "fisher" else "idle"
    keys: list[str] = []
    mods: list[str] = []
    unknown: list[str] = []
    resource = None
    subject = None
    carrying = "carry" in tokens
    for t in tokens:
        if t in _ROLES and (t in ("f", "m") or category == "citizen"):
            k, subj = _ROLES[t]
            keys.append(k)
            subject = subject or subj
        elif t in _ACTION_TOKENS or t.isdigit() or (len(t) == 1 and t.isalpha()):
            continue  # the action itself, a take number or a variant letter
        elif t in _TOOLS:
            keys.append(f"carrying_{t}")
            mods.append(f"carrying {_TOOLS[t]}")
        elif t in _RESOURCES and (carrying or action == "gather"):
            if carrying:
                keys.append(f"carrying_{t}")
                mods.append(f"carrying {_RESOURCES[t]}")
            else:
                keys.append("mining" if t == "mine" else t)
                resource = _RESOURCES[t]
        elif t in _CIVS:
            keys.append(_CIVS[t].replace(" ", "_"))
            mods.append(f"in the {_CIVS[t]} way")
        elif t in _STYLE_TOKENS:
            entry = _STYLE_TOKENS[t]
            if entry is not None:
                keys.append(entry[0])
                mods.append(entry[1])
        else:
            unknown.append(t)
    if any(t in tokens for t in ("celt", "rome", "thureo")) and "with a shield" in mods:
        mods.remove("with a shield")  # the shield's kind says it
    if unknown:  # a named prop or machine: carnyx, kart ballista, lithobolos, ...
        keys.append("_".join(unknown))
        mods.append(f"with the {' '.join(unknown)}")
    if category == "formations" and groups:
        keys.insert(0, groups[0])
        mods.insert(0, f"in a {groups[0].replace('_', ' ')} formation")
    if subject is None and "minister" in keys:
        subject = "a minister"
        mods.remove("with a minister's dignity")
        mods.insert(0, "with dignity")
    if subject is None:
        unit = groups[-1] if groups and category == "infantry" else None
        if unit == "siege_operators":
            subject = "a siege engine operator"
        elif unit:
            subject = _article(unit.replace("_", " "))
        else:
            subject = _SUBJECTS.get(category, "a person")
    keys = list(dict.fromkeys(keys))
    style = "_".join(keys) if keys else "neutral"
    verb = _GERUND[action] + (f" {resource}" if resource else "")
    mod = " ".join(dict.fromkeys(mods))
    adjectives = style.replace("_", " ") if style != "neutral" else "normal"
    phrases = (
        f"{subject} {verb} {mod}".strip(),
        f"{verb} {mod}".strip(),
        f"{adjectives} {action}",
        f"{subject} {verb}, {adjectives} style",
    )
    return action, style, tuple(dict.fromkeys(phrases))


# =========================================================================== looping
def _yaw_q(angle: np.ndarray | float) -> np.ndarray:
    return rot.axis_angle_q(Y, np.asarray(angle, dtype=np.float64))


def _pose_distance(a: Motion, i: int, j: int) -> float:
    """Mean joint angle (rad) between frames i and j, ignoring the root's heading."""
    yaw = heading_yaw(a)
    qa = np.array(a.local_rot[i])
    qb = np.array(a.local_rot[j])
    qa[0] = rot.q_mul(_yaw_q(-yaw[i]), qa[0])
    qb[0] = rot.q_mul(_yaw_q(-yaw[j]), qb[0])
    dot = np.clip(np.abs(np.sum(qa * qb, -1)), 0.0, 1.0)
    return float(np.mean(2 * np.arccos(dot)))


def is_loopable(motion: Motion, tolerance: float = 0.15) -> bool:
    """Whether the clip's last pose is close to its first (mean joint angle below
    ``tolerance`` radians once the heading is removed), i.e. it can be tiled."""
    return motion.num_frames >= 3 and _pose_distance(motion, 0, motion.num_frames - 1) < tolerance


def loop_to_length(motion: Motion, frames: int) -> Motion:
    """Tile a cyclic canonical clip until it has at least ``frames`` frames.

    Each repetition continues from where the previous one ended: its root path is moved
    and turned by the clip's net displacement and heading change, so a walk keeps walking
    (and a slightly curved cycle keeps curving). A last frame that repeats the first pose
    (DeepMimic's "wrap" clips) is dropped from each repetition.
    """
    n = motion.num_frames
    if n >= frames:
        return motion
    if n < 3:
        raise StyleLibraryError(f"cannot loop a clip of {n} frames")
    dup = _pose_distance(motion, 0, n - 1) < 0.3 * max(_pose_distance(motion, n - 2, n - 1), 1e-3) + 0.02
    yaw = heading_yaw(motion)
    root = np.asarray(motion.root_pos)
    if dup:
        period = n - 1
        end_yaw, end_pos = yaw[n - 1], root[n - 1]
    else:
        period = n
        end_yaw = yaw[n - 1] + (yaw[n - 1] - yaw[n - 2])
        end_pos = root[n - 1] + (root[n - 1] - root[n - 2])
    d_yaw = float(end_yaw - yaw[0])
    reps = int(np.ceil(frames / period))
    q_all, p_all = [], []
    base_q = np.asarray(motion.local_rot[:period])
    base_p = root[:period]
    offset = np.zeros(3)  # where the cycle's frame 0 lands (x, z), accumulated
    origin = root[0] * np.array([1.0, 0.0, 1.0])
    step = (end_pos - root[0]) * np.array([1.0, 0.0, 1.0])
    for k in range(reps):
        turn = _yaw_q(k * d_yaw)
        q = base_q.copy()
        q[:, 0] = rot.q_mul(turn[None], q[:, 0])
        rel = (base_p - origin) * np.array([1.0, 0.0, 1.0])
        p = rot.q_rotate(turn[None], rel) + origin + offset
        p[:, 1] = base_p[:, 1]
        q_all.append(q)
        p_all.append(p)
        offset = offset + rot.q_rotate(turn, step)
    return motion.replace(local_rot=np.concatenate(q_all)[:max(frames, n)],
                          root_pos=np.concatenate(p_all)[:max(frames, n)])


# =========================================================================== building
def _check_canonical(motion: Motion, what: str) -> None:
    if not isinstance(motion, Motion):
        raise StyleLibraryError(f"{what}: expected a Motion, got {type(motion).__name__}")
    if tuple(motion.skeleton.names) != CANONICAL_JOINTS:
        raise StyleLibraryError(f"{what}: not a canonical motion (retarget it with retarget_to_canonical first)")


def _as_source(s, k: int) -> tuple[Motion, str, str]:
    if isinstance(s, Motion):
        return s, "unknown", s.name or f"source_{k}"
    if isinstance(s, (tuple, list)) and len(s) == 3 and isinstance(s[0], Motion):
        return s[0], str(s[1]), str(s[2])
    raise StyleLibraryError(f"source {k}: expected a Motion or (Motion, action, source_name), got {type(s).__name__}")


def _prepare(motion: Motion, fps: float, want: int, window: int, name: str) -> Motion | None:
    """Resample to ``fps``; tile a loopable clip shorter than ``want`` frames; None (logged)
    for a clip that does not loop and is shorter than ``window``."""
    m = motion.resample(fps)
    if m.num_frames < want and is_loopable(m):
        return loop_to_length(m, want)
    if m.num_frames < window:
        log.info("style library: %s has %d frames (< %d) and does not loop; skipped", name, m.num_frames, window)
        return None
    return m


def build_style_library(sources: Iterable, *, window: int = 60, stride: int = 30, fps: float = CANONICAL_FPS,
                        styles: Sequence[str] | None = None, intensities: Sequence[float] = (0.5, 1.0),
                        seed: int = 0) -> list[StyleSample]:
    """Style every source clip with every operator and cut the results into windows.

    Args:
        sources: canonical ``Motion``s or ``(motion, action, source_name)`` tuples (what
            ``load_default_sources`` returns).
        window, stride: window length and hop in frames (at ``fps``).
        fps: every source is resampled to this rate first.
        styles: operator names from ``style_ops.STYLES`` (default: all, "neutral" included;
            neutral is applied once, at intensity 1).
        intensities: operator intensities in (0, 1].
        seed: draws each operator's random parameters (drunk phase, limping side, ...),
            per source clip.

    Returns:
        ``StyleSample``s, ``window`` frames each. Clips shorter than needed are tiled when
        they loop (``is_loopable``), else skipped (logged).
    """
    if window < 2 or stride < 1:
        raise StyleLibraryError(f"window must be >= 2 and stride >= 1, got {window}, {stride}")
    ops: list[StyleOp] = [get_style(n) for n in (styles if styles is not None else list(STYLES))]
    ints = tuple(float(x) for x in intensities)
    if not ints or any(not (0.0 < x <= 1.0) for x in ints):
        raise StyleLibraryError(f"intensities must be in (0, 1], got {intensities}")
    rng = np.random.default_rng(seed)
    out: list[StyleSample] = []
    srcs = list(sources)
    for k, s in enumerate(srcs):
        motion, action, name = _as_source(s, k)
        _check_canonical(motion, f"source {name!r}")
        # Faster styles shorten a clip by up to ~1.4x: keep enough frames for one window.
        m = _prepare(motion, fps, int(np.ceil(window * 1.5)), window, name)
        if m is None:
            continue
        n0 = len(out)
        for op in ops:
            params = op.sample_params(rng) if op.sample_params is not None else {}
            for x in (1.0,) if op.name == "neutral" else ints:
                styled = op(m, x, **params)
                wins = styled.windows(window, stride)
                for w, piece in enumerate(wins):
                    out.append(StyleSample(piece.replace(name=f"{name}+{op.name}@{x:g}#{w}"), op.name, action,
                                           op.labels, name, x))
        log.info("style library: %s -> %d windows", name, len(out) - n0)
    return out


def zeroad_style_samples(clips: Iterable[Motion], *, window: int = 60, stride: int = 30,
                         fps: float = CANONICAL_FPS) -> list[StyleSample]:
    """Windows of canonical 0 A.D. clips labelled by their names (``zeroad_labels``); each
    clip's ``name`` must be its 0 A.D. path (``citizen/walk_relax_f``)."""
    out: list[StyleSample] = []
    for k, clip in enumerate(clips):
        _check_canonical(clip, f"0 A.D. clip {k}")
        action, style, phrases = zeroad_labels(clip.name)
        m = _prepare(clip, fps, window, window, clip.name)
        if m is None:
            continue
        for w, piece in enumerate(m.windows(window, stride)):
            out.append(StyleSample(piece.replace(name=f"{clip.name}#{w}"), style, action, phrases, clip.name))
    return out


def split(samples: Sequence[StyleSample], held_out_fraction: float = 0.15,
          seed: int = 0) -> tuple[list[StyleSample], list[StyleSample]]:
    """Split by source clip into (train, held_out): every window of a held-out source is
    held out. Sources are drawn at random (``seed``) until about ``held_out_fraction`` of
    the samples are held out (at least one source when there are two or more)."""
    if not (0.0 <= held_out_fraction < 1.0):
        raise StyleLibraryError(f"held_out_fraction must be in [0, 1), got {held_out_fraction}")
    counts: dict[str, int] = {}
    for s in samples:
        counts[s.source] = counts.get(s.source, 0) + 1
    names = sorted(counts)
    rng = np.random.default_rng(seed)
    order = [names[i] for i in rng.permutation(len(names))]
    held: set[str] = set()
    n_held, goal = 0, held_out_fraction * len(samples)
    for nm in order:
        if n_held >= goal and (held or held_out_fraction == 0 or len(names) < 2):
            break
        if len(held) + 1 >= len(names):
            break  # keep at least one source for training
        held.add(nm)
        n_held += counts[nm]
    train = [s for s in samples if s.source not in held]
    test = [s for s in samples if s.source in held]
    return train, test


# =========================================================================== loaders
def _retargeter() -> Callable[[Motion], Motion]:
    """``retarget.retarget_to_canonical``, imported when a library is built. A failing
    import is a broken installation and propagates: skipping the sources would silently
    shrink the training data."""
    from motions_runtime.retarget import retarget_to_canonical

    return retarget_to_canonical


def _reader(module: str, name: str) -> Callable:
    """The reader ``name`` of ``motions_runtime.formats.<module>``, imported when it is
    needed; an ``ImportError`` or a missing name propagates (see ``_retargeter``)."""
    mod = importlib.import_module(f"motions_runtime.formats.{module}")
    return getattr(mod, name)


_DEEPMIMIC_ACTIONS = {
    "walk": "walk", "run": "run", "jump": "jump", "backflip": "backflip", "cartwheel": "cartwheel",
    "crawl": "crawl", "dance_a": "dance", "dance_b": "dance", "getup_facedown": "get_up", "getup_faceup": "get_up",
    "kick": "kick", "punch": "punch", "roll": "roll", "spin": "spin", "spinkick": "kick",
}


SOURCE_FAMILIES = ("cmu", "boxing", "deepmimic", "zeroad")


def load_default_sources(shared_data: Path, *, fps: float = CANONICAL_FPS, include: Sequence[str] = SOURCE_FAMILIES,
                         zeroad_actions: Sequence[str] | None = ("walk", "jog", "run", "idle"),
                         ) -> list[tuple[Motion, str, str]]:
    """The real human clips of ``shared/data``, retargeted to canonical and resampled.

    Families (``include``): "cmu" (01_01 hops, 01_03 climb), "boxing", "deepmimic"
    (``humanoid3d_*`` and ``walker/*``) and "zeroad" (the 0 A.D. biped clips whose parsed
    action is in ``zeroad_actions``; None keeps all). Readers (``formats.bvh.read_bvh``,
    ``formats.deepmimic.read_deepmimic``, ``formats.gltf.read_gltf(path).animations``) and
    ``retarget.retarget_to_canonical`` are imported when called; a family whose reader is
    missing is skipped with a warning, a file that fails to read or retarget is skipped
    with a warning. Returns ``(motion, action, source_name)`` tuples.
    """
    root = Path(shared_data)
    if not root.is_dir():
        raise FormatError(root, "shared data folder not found")
    unknown = set(include) - set(SOURCE_FAMILIES)
    if unknown:
        raise StyleLibraryError(f"unknown source families {sorted(unknown)}; known: {SOURCE_FAMILIES}")
    retarget = _retargeter()
    out: list[tuple[Motion, str, str]] = []

    def add(motion: Motion, action: str, name: str) -> None:
        try:
            canon = _as_motion(retarget(motion))
        except MotionsError as e:
            log.warning("retargeting %s failed: %s", name, e)
            return
        out.append((canon.resample(fps).replace(name=name), action, name))

    bvh_all = (("cmu", "cmu/01_01.bvh", "hop"), ("cmu", "cmu/01_03.bvh", "climb"),
               ("boxing", "boxing/Boxing_Toes.bvh", "box"))
    bvh_files = [(rel, action) for fam, rel, action in bvh_all if fam in include]
    if bvh_files:
        read_bvh = _reader("bvh", "read_bvh")
        for rel, action in bvh_files:
            p = root / "human" / rel
            if p.is_file():
                try:
                    add(_as_motion(read_bvh(p)), action, Path(rel).stem)
                except MotionsError as e:
                    log.warning("skipping %s: %s", p, e)
    if "deepmimic" in include:
        read_dm = _reader("deepmimic", "read_deepmimic")
        dm = root / "human" / "deepmimic"
        for p in sorted(dm.glob("humanoid3d_*.txt")) + sorted((dm / "walker").glob("*.txt")):
            key = p.stem.replace("humanoid3d_", "")
            action = _DEEPMIMIC_ACTIONS.get(key, "turn" if "turn" in key else "walk" if "walk" in key else key)
            try:
                add(_as_motion(read_dm(p)), action, f"deepmimic/{p.parent.name}/{p.stem}" if p.parent != dm
                    else f"deepmimic/{p.stem}")
            except MotionsError as e:
                log.warning("skipping %s: %s", p, e)
    if "zeroad" in include:
        read_gltf = _reader("gltf", "read_gltf")
        for p in sorted((root / "human" / "zeroad").glob("biped_*.glb")):
            try:
                anims = read_gltf(p).animations
            except MotionsError as e:
                log.warning("skipping %s: %s", p, e)
                continue
            for clip in (anims.values() if isinstance(anims, dict) else anims):
                action, _, _ = zeroad_labels(clip.name)
                if zeroad_actions is None or action in zeroad_actions:
                    add(clip, action, clip.name)
    return out


def _as_motion(x) -> Motion:
    if isinstance(x, Motion):
        return x
    m = getattr(x, "motion", None)
    if isinstance(m, Motion):
        return m
    if isinstance(x, tuple) and x and isinstance(x[0], Motion):
        return x[0]
    raise StyleLibraryError(f"expected a Motion from the reader / retargeter, got {type(x).__name__}")


#: 100STYLE content codes (the part of ``<Style>_<Code>.bvh`` after the style name).
CONTENT_CODES: dict[str, str] = {
    "FW": "walk_forward", "BW": "walk_backward", "FR": "run_forward", "BR": "run_backward",
    "SW": "sidestep_walk", "SR": "sidestep_run", "ID": "idle", "TR1": "transition", "TR2": "transition",
    "TR3": "transition",
}


def style_words(folder_name: str) -> str:
    """Words of a style folder name: ``ArmsBehindBack`` -> "arms behind back",
    ``On_Toes-Crouched`` -> "on toes crouched"."""
    s = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", " ", folder_name)
    return " ".join(w.lower() for w in re.split(r"[\s_\-]+", s) if w)


def read_frame_cuts(path: Path) -> dict[tuple[str, str], tuple[int, int]]:
    """100STYLE's ``Frame_Cuts.csv``: (STYLE_NAME, code) -> (start, stop) frames; cells
    that are empty or not integers (``N/A``) mean "no cut"."""
    cuts: dict[tuple[str, str], tuple[int, int]] = {}
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise FormatError(path, f"cannot read frame cuts: {e}") from None
    if rows and "STYLE_NAME" not in rows[0]:
        raise FormatError(path, "no STYLE_NAME column")
    for r in rows:
        style = (r.get("STYLE_NAME") or "").strip()
        for col in r:
            if col and col.endswith("_START"):
                code = col[: -len("_START")]
                a, b = (r.get(col) or "").strip(), (r.get(f"{code}_STOP") or "").strip()
                if re.fullmatch(r"\d+", a) and re.fullmatch(r"\d+", b) and int(b) > int(a):
                    cuts[(style, code)] = (int(a), int(b))
    return cuts


def load_bvh_style_folder(root: Path, *, fps: float = CANONICAL_FPS, window: int | None = 60, stride: int = 30,
                          reader: Callable[[Path], Motion] | None = None,
                          retarget: Callable[[Motion], Motion] | None = None) -> list[StyleSample]:
    """Real style data: BVH files labelled by the sub-folder they are in.

    Layout: ``root/<Style>/**/*.bvh`` (100STYLE: ``root/<Style>/<Style>_<Code>.bvh`` with
    ``CONTENT_CODES``, and an optional ``root/Frame_Cuts.csv`` whose ``<Code>_START/_STOP``
    frames trim each take). The style is the folder name in snake case, its labels are
    phrases built from its words; the action is the content code's meaning (``FW`` ->
    walk_forward) or the file stem. Files directly in ``root`` carry no label and are
    skipped. Each file is read (``formats.bvh.read_bvh`` unless ``reader`` is given),
    trimmed, retargeted (``retarget_to_canonical`` unless ``retarget`` is given) and
    resampled to ``fps``, then cut into windows like ``build_style_library``'s
    (``window=None`` keeps whole clips). A file that fails to read is skipped with a warning.
    """
    root = Path(root)
    if not root.is_dir():
        raise FormatError(root, "style folder not found (expected root/<Style>/*.bvh)")
    if reader is None:
        reader = _reader("bvh", "read_bvh")
    if retarget is None:
        retarget = _retargeter()
    cuts_path = root / "Frame_Cuts.csv"
    cuts = read_frame_cuts(cuts_path) if cuts_path.is_file() else {}
    loose = sorted(p.name for p in root.glob("*.bvh"))
    if loose:
        log.warning("%s: %d BVH files directly in the root have no style folder; skipped: %s", root, len(loose),
                    ", ".join(loose[:5]) + (" ..." if len(loose) > 5 else ""))
    out: list[StyleSample] = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        words = style_words(folder.name)
        if not words:
            continue
        style = words.replace(" ", "_")
        for path in sorted(folder.rglob("*.bvh")):
            stem = path.stem
            code = stem[len(folder.name) + 1:] if stem.startswith(folder.name + "_") else stem
            action = CONTENT_CODES.get(code.upper(), style_words(code).replace(" ", "_") or "unknown")
            try:
                motion = _as_motion(reader(path))
                cut = cuts.get((folder.name, code.upper())) or cuts.get((folder.name, code))
                if cut is not None:
                    a, b = cut
                    b = min(b, motion.num_frames)
                    if a < b:
                        motion = motion.slice(a, b)
                canon = _as_motion(retarget(motion)).resample(fps)
            except MotionsError as e:
                log.warning("skipping %s: %s", path, e)
                continue
            act_words = action.replace("_", " ")
            labels = (words, f"{words} style", f"{act_words}, {words}", f"a person moving in a {words} way")
            source = f"{folder.name}/{path.relative_to(folder).with_suffix('').as_posix()}"
            pieces = [canon] if window is None else canon.windows(window, stride)
            for w, piece in enumerate(pieces):
                out.append(StyleSample(piece.replace(name=f"{source}#{w}"), style, action, labels, source))
    return out


# =========================================================================== real styles
@dataclass(frozen=True)
class RealStyle:
    """A style performed by actors in real mocap (Bandai-Namco-Research-Motiondataset-2).

    Attributes:
        name: the class label (the dataset's own style word).
        labels: training phrases.
        held_out_labels: paraphrases never trained on (the unseen-paraphrase checks).
        replaces: the operator style of ``style_ops.STYLES`` with the same meaning, which a
            library with real styles leaves out so that one meaning has one class.
    """

    name: str
    labels: tuple[str, ...]
    held_out_labels: tuple[str, ...]
    replaces: str | None = None


#: The 7 styles of Bandai-Namco-Research-Motiondataset-2, with text phrases.
REAL_STYLES: dict[str, RealStyle] = {s.name: s for s in (
    RealStyle("normal", ("normal", "a normal walk", "walking normally", "neutral", "an ordinary person walking",
                        "an average walk", "walking as usual", "a typical stroll", "casual walking",
                        "standard walking"),
              ("nothing special about the way they move", "a plain everyday gait",
               "just walking along as usual", "an unremarkable, regular pace"), "neutral"),
    RealStyle("elderly", ("elderly", "an old man walking", "an elderly person", "old", "walks like a grandpa",
                         "a pensioner walking", "an old woman", "slow and careful like the elderly",
                         "an aging body", "grandma"),
              ("a frail senior taking careful steps", "aged and slow on their feet",
               "a grandmother shuffling to the shop", "stooped with age"), "old"),
    RealStyle("exhausted", ("exhausted", "tired", "an exhausted person walking", "worn out and weary",
                            "dragging along after a long day", "no energy left", "low on energy", "worn down",
                            "sleepy", "beat after a hard day of work"),
              ("completely drained of energy", "fatigued, barely able to go on",
               "so sleepy they can hardly walk", "spent after running a marathon"), None),
    RealStyle("youthful", ("youthful", "young", "a young child walking", "a youthful, playful walk", "like a kid",
                           "a little boy", "a little girl", "a youngster", "young and spry", "childish"),
              ("full of youthful spirit", "boyish and sprightly",
               "a teenager bounding down the street", "childlike and carefree"), None),
    RealStyle("feminine", ("feminine", "a feminine walk", "walking in a feminine way", "graceful and feminine",
                           "a woman walking elegantly", "a woman", "female", "elegant and feminine",
                           "a model on the catwalk", "a girl walking"),
              ("ladylike and dainty", "a delicate, womanly gait",
               "walking like a lady with poise", "a soft, swaying walk with small steps"), None),
    RealStyle("masculine", ("masculine", "a masculine walk", "walking in a masculine way", "manly and tough",
                            "a macho swagger", "a man", "male", "a cowboy", "a soldier's walk", "strong and manly"),
              ("broad and manly, like a tough guy", "a rugged, virile stride",
               "a burly man striding heavily", "walking like a big strong guy"), None),
    RealStyle("active", ("active", "energetic", "an active, energetic walk", "lively and brisk",
                         "full of energy", "lively", "dynamic", "an athletic walk", "upbeat and quick", "sporty"),
              ("peppy and vigorous", "moving with lots of vim",
               "bursting with vitality", "a brisk, spirited pace"), "energetic"),
)}


def style_phrases(name: str) -> tuple[str, ...]:
    """The training phrases of a style: a real style's, else the operator's, else ()."""
    if name in REAL_STYLES:
        return REAL_STYLES[name].labels
    return STYLES[name].labels if name in STYLES else ()


def held_out_phrases(name: str) -> tuple[str, ...]:
    """The never-trained paraphrases of a style (real or operator), else ()."""
    if name in REAL_STYLES:
        return REAL_STYLES[name].held_out_labels
    return STYLES[name].held_out_labels if name in STYLES else ()


def real_style_samples(clips: Iterable[tuple[Motion, str, str, str]], *, window: int = 60, stride: int = 30,
                       fps: float = CANONICAL_FPS) -> list[StyleSample]:
    """Windows of real style clips: ``(canonical motion, content, style, source name)``
    tuples (a clip retargeted to ``canonical_skeleton()``; the style a key of
    :data:`REAL_STYLES`), resampled to ``fps`` and cut into ``window``-frame windows every
    ``stride`` frames; a clip shorter than a window is looped to one when it loops, else
    skipped with a log line. Each window is labelled with its style's phrases; its
    ``source`` is the clip's name, so ``split`` and a by-take split hold out whole takes."""
    out: list[StyleSample] = []
    for motion, content, style, source in clips:
        if style not in REAL_STYLES:
            raise StyleLibraryError(f"{source}: unknown real style {style!r}; known: {sorted(REAL_STYLES)}")
        _check_canonical(motion, source)
        m = _prepare(motion, fps, window, window, source)
        if m is None:
            continue
        for w, piece in enumerate(m.windows(window, stride)):
            out.append(StyleSample(piece.replace(name=f"{source}#{w}"), style, content,
                                   REAL_STYLES[style].labels, source))
    return out


#: The suffix of a held-out real take's ``source`` name (``real_style_clips(split="all")``).
HELD_OUT_MARK = ":held_out"


def real_style_clips(root: Path, *, split: str = "train", contents: Sequence[str] | None = ("walk", "run"),
                     fps: float = CANONICAL_FPS) -> list[tuple[Motion, str, str, str]]:
    """The takes of a Bandai-Namco-layout folder (``real_styles.read_real_styles``),
    retargeted to canonical and resampled to ``fps``: ``(motion, content, style, source)``
    tuples for :func:`real_style_samples` and the prompt set (``contents``: which contents,
    None = all: walks, runs, turns and gestures). ``split``: "train" (takes not
    held out, ``real_styles.is_held_out``), "held_out", or "all" (held-out takes' sources
    end with :data:`HELD_OUT_MARK`). A take that fails to retarget is skipped with a warning.
    """
    from motions_training.real_styles import read_real_styles

    if split not in ("train", "held_out", "all"):
        raise StyleLibraryError(f"split must be 'train', 'held_out' or 'all', got {split!r}")
    retarget = _retargeter()
    out = []
    for take in read_real_styles(Path(root), contents=contents):
        held = take.held_out
        if (split == "train" and held) or (split == "held_out" and not held):
            continue
        try:
            canon = _as_motion(retarget(take.motion)).resample(fps)
        except MotionsError as e:
            log.warning("skipping %s: %s", take.path, e)
            continue
        source = f"real:{take.path.stem}" + (HELD_OUT_MARK if held else "")
        out.append((canon.replace(name=source), take.content, take.style, source))
    log.info("real style takes of %s (%s): %d", root, split, len(out))
    return out
