"""Style profiles fitted to real mocap, as files (numpy).

A fitted profile (``char_styles.StyleProfile``) is the nine numbers of :data:`FIT_FIELDS`
(``training/real_styles.py`` fits them to Bandai-Namco-Research-Motiondataset-2). A profiles
file is JSON ``{"format": "motions-real-profiles/1", "profiles": {style: {field: value}}}``
(``data/real_styles/bandai-namco-2-profiles.json``; a non-commercial bundle carries it as
``style_profiles.json``, the matching engine's profiles for the bank's real styles).
:func:`read_profiles` gives each its quadruped posture (:func:`standing_posture`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from motions_runtime import rotations as rot
from motions_runtime.char_styles import StyleProfile, stylize_character
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.kinematics import fk
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton
from motions_runtime.style_traits import traits

log = logging.getLogger(__name__)

PROFILES_FORMAT = "motions-real-profiles/1"

#: The ``StyleProfile`` parameters fitted to a real style, their neutral values and bounds.
#: ``amp_arms`` / ``amp_legs`` / ``amp_torso`` are ``amplitude["arms"/"legs"/"torso"]``.
FIT_FIELDS: dict[str, tuple[float, float, float]] = {
    "tempo": (1.0, 0.6, 1.6), "amp_arms": (1.0, 0.3, 2.2), "amp_legs": (1.0, 0.4, 1.8),
    "amp_torso": (1.0, 0.3, 2.5), "torso_pitch": (0.0, -30.0, 40.0), "head_pitch": (0.0, -30.0, 40.0),
    "arm_raise": (0.0, -30.0, 60.0), "bounce": (0.0, 0.0, 0.06), "stride": (1.0, 0.4, 1.8)}
def _profile(theta: np.ndarray) -> StyleProfile:
    d = dict(zip(FIT_FIELDS, (float(x) for x in theta)))
    amp = {"arms": d.pop("amp_arms"), "legs": d.pop("amp_legs"), "torso": d.pop("amp_torso")}
    return StyleProfile(amplitude=amp, **d)


def _field(p: StyleProfile, k: str) -> float:
    if k.startswith("amp_"):
        part = {"amp_arms": "left_arm", "amp_legs": "left_leg", "amp_torso": "torso"}[k]
        return p.part_amplitude(part)
    return float(getattr(p, k))


#: Finite-difference steps of the Jacobian, per field. ``bounce`` adds to the clip's own bob,
#: so its effect on ``hip_bounce`` is nearly quadratic at 0: a wide step sees its secant.
_STEPS = {"tempo": 0.05, "amp_arms": 0.1, "amp_legs": 0.1, "amp_torso": 0.2, "torso_pitch": 4.0,
          "head_pitch": 4.0, "arm_raise": 6.0, "bounce": 0.02, "stride": 0.1}


def fitting_form(motion: Motion) -> Motion:
    """The take as ``stylize_character`` needs it, with the same world joint positions:

    - a static joint 0 (constant rotation and translation) whose only child is the animated
      pelvis (Bandai-Namco's ``joint_Root`` above ``Hips``) is folded into that child, so
      the root translation is the pelvis's and ``stride`` acts on it;
    - the rest pose becomes the clip's mean pose (per joint, the normalised mean of the
      hemisphere-aligned local rotations), so the character's rest directions
      (``char_styles.character_frame``) are those of a standing body.
    """
    sk = motion.skeleton
    q, p = np.asarray(motion.local_rot), np.asarray(motion.root_pos)
    kids = sk.children(0)
    if (len(sk.roots) == 1 and len(kids) == 1 and kids[0] in motion.translated and np.ptp(q[:, 0], axis=0).max() < 1e-9
            and np.ptp(p, axis=0).max() < 1e-9):
        c = kids[0]
        lp = motion.local_translations()
        pos, grot = fk(sk, q, p, world=False, local_pos=lp)
        keep = list(range(1, sk.num_joints))                            # new index = old - 1
        parents = np.array([-1 if j == c else int(sk.parents[j]) - 1 for j in keep])
        sk2 = Skeleton(tuple(sk.names[j] for j in keep), parents, sk.offsets[keep], sk.rest_rot[keep],
                       sk.rest_scale[keep], sk.base, sk.unit)
        q2 = np.array(q[:, keep])
        q2[:, 0] = grot[:, c]
        old = [j for j in motion.translated if j != c]
        jp = lp[:, old] if old else None
        motion = Motion(sk2, q2, pos[:, c], motion.fps, motion.name, tuple(j - 1 for j in old), jp)
        sk, q = sk2, q2
    mean = rot.q_normalize(rot.q_continuous(q, axis=0).mean(axis=0))       # (J, 4)
    offsets = np.array(sk.offsets)
    offsets[0] = motion.root_pos[0]
    rest = Skeleton(sk.names, sk.parents, offsets, mean, sk.rest_scale, sk.base, sk.unit)
    return motion.replace(skeleton=rest)


def profile_change(sources: Sequence[Motion], profile: StyleProfile, name: str = "fitted") -> np.ndarray:
    """Mean over ``sources`` (in ``fitting_form``) of traits(stylize_character(source,
    profile)) - traits(source), (len(TRAIT_NAMES),)."""
    out = [traits(stylize_character(m, name, profile=profile)).vector() - traits(m).vector() for m in sources]
    return np.mean(out, axis=0)


def fit_profile(sources: Sequence[Motion], target: np.ndarray, scale: np.ndarray, *, rounds: int = 4,
                ridge: float = 0.05) -> tuple[StyleProfile, float]:
    """The profile whose ``profile_change`` on ``sources`` best matches ``target`` (both in
    units of ``scale``): Gauss-Newton with a finite-difference Jacobian re-measured every
    round, parameters kept in ``FIT_FIELDS``' bounds, a ``ridge`` pull towards neutral (per
    parameter, in units of a quarter of its range). Returns (profile, residual norm in units
    of ``scale``)."""
    names = list(FIT_FIELDS)
    lo = np.array([FIT_FIELDS[k][1] for k in names])
    hi = np.array([FIT_FIELDS[k][2] for k in names])
    neutral = np.array([FIT_FIELDS[k][0] for k in names])
    step = np.array([_STEPS[k] for k in names])
    target = np.asarray(target, np.float64) / scale
    theta = neutral.copy()

    def resid(th: np.ndarray) -> np.ndarray:
        return profile_change(sources, _profile(th)) / scale - target

    r = resid(theta)
    for k in range(rounds):
        jac = np.empty((len(r), len(names)))
        for i in range(len(names)):
            h = step[i] if theta[i] + step[i] <= hi[i] else -step[i]
            th = theta.copy()
            th[i] += h
            jac[:, i] = (resid(th) - r) / h
        # minimise |r + J d|^2 + ridge |(theta + d - neutral) / (range / 4)|^2
        w = np.diag(ridge / ((hi - lo) / 4) ** 2)
        d = np.linalg.solve(jac.T @ jac + w, -(jac.T @ r) - w @ (theta - neutral))
        new = np.clip(theta + d, lo, hi)
        r_new = resid(new)
        while np.linalg.norm(r_new) > np.linalg.norm(r) and np.linalg.norm(new - theta) > 1e-6:
            new = 0.5 * (new + theta)                  # step back towards the last point
            r_new = resid(new)
        log.info("fit round %d: residual %.3f -> %.3f", k + 1, np.linalg.norm(r), np.linalg.norm(r_new))
        if np.linalg.norm(r_new) >= np.linalg.norm(r):
            break
        theta, r = new, r_new
    return _profile(theta), float(np.linalg.norm(r))


def profile_to_dict(p: StyleProfile) -> dict[str, float]:
    """The fitted fields of ``p`` (``FIT_FIELDS``) as a JSON-ready dict."""
    return {k: round(_field(p, k), 4) for k in FIT_FIELDS}


def profile_from_dict(d: dict, where: str = "profile") -> StyleProfile:
    """Inverse of ``profile_to_dict``; ``MotionsError`` naming ``where`` for unknown or
    missing fields and values outside ``FIT_FIELDS``' bounds."""
    if not isinstance(d, dict) or set(d) != set(FIT_FIELDS):
        got = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise MotionsError(f"{where}: a fitted profile has the fields {list(FIT_FIELDS)}, got {got}")
    theta = []
    for k, (_, lo, hi) in FIT_FIELDS.items():
        v = d[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= float(v) <= hi:
            raise MotionsError(f"{where}: {k} must be a number in [{lo}, {hi}], got {v!r}")
        theta.append(float(v))
    return _profile(np.array(theta))


#: On a character whose arms stand on the ground (a quadruped: ``char_styles.STANDING_ARM_POSTURE``)
#: a human's torso pitch can only bend the neck, and its few degrees are lost against the
#: neck's own swing; the posture a real style measures is carried over ×this, and the tail
#: follows the neck (a lowered neck tucks it, a raised head lifts it). Ours, not measured:
#: the same rule as the operators' ``standing`` fields (old: 32° on a biped, 45° + tail 45°
#: on a quadruped).
STANDING_POSTURE_GAIN = 2.5


def standing_posture(p: StyleProfile) -> dict[str, object]:
    """The ``StyleProfile.standing`` fields of a fitted profile (:data:`STANDING_POSTURE_GAIN`)."""
    g = STANDING_POSTURE_GAIN
    torso, head = p.torso_pitch * g, p.head_pitch * g
    return {"torso_pitch": torso, "head_pitch": head, "tail_pitch": float(np.clip(torso + head, -45.0, 45.0)),
            "ear_droop": float(np.clip(torso + head, 0.0, 40.0))}


def read_profiles(path: str | os.PathLike) -> dict[str, StyleProfile]:
    """The fitted profiles of a profiles file (style -> ``StyleProfile``), each with its
    quadruped posture (:func:`standing_posture`).

    Raises:
        FormatError: the file is missing, not JSON, of another format or a bad profile.
    """
    from motions_runtime.errors import read_json_file

    p = Path(path)
    doc = read_json_file(p, "fitted real-style profiles")
    if not isinstance(doc, dict) or doc.get("format") != PROFILES_FORMAT or not isinstance(doc.get("profiles"), dict):
        raise FormatError(p, f"not a {PROFILES_FORMAT} file (a 'format' and a 'profiles' object)")
    try:
        fitted = {s: profile_from_dict(v, f"profile {s!r}") for s, v in sorted(doc["profiles"].items())}
    except MotionsError as e:
        raise FormatError(p, str(e)) from None
    return {s: dataclasses.replace(f, standing=standing_posture(f)) for s, f in fitted.items()}


# --------------------------------------------------------------------------- a motion prompt's own traits
#: Gauss-Newton rounds of :func:`transfer_profile` (a profile per motion prompt, at run time).
TRANSFER_ROUNDS = 3


@dataclasses.dataclass(frozen=True)
class TraitTransfer:
    """A motion prompt's measured change carried onto a character (:func:`transfer_profile`):
    ``profile`` the fitted ``StyleProfile`` (with its quadruped posture), ``content`` the
    labelled content whose normal takes the prompt was compared with, ``target`` (T,) the
    prompt's traits minus theirs, ``reached`` (T,) what the profile does to the reference
    clip, ``scale`` (T,) the table's per-trait SD, ``residual`` |reached − target| in it."""

    profile: StyleProfile
    content: str
    target: np.ndarray
    reached: np.ndarray
    scale: np.ndarray
    residual: float

    def describe(self, top: int = 3) -> str:
        """The ``top`` largest changes asked for, e.g. ``torso_pitch +2.1 SD, cadence +1.3 SD``."""
        from motions_runtime.style_traits import TRAIT_NAMES

        sd = self.target / self.scale
        order = np.argsort(-np.abs(sd))[:top]
        return ", ".join(f"{TRAIT_NAMES[i]} {sd[i]:+.1f} SD" for i in order)


def transfer_profile(prompt_traits: np.ndarray, table, reference: Motion, *, neutral: str = "normal",
                     rounds: int = TRANSFER_ROUNDS) -> TraitTransfer:
    """The profile that makes ``reference`` (a biped clip: the character's own, in any rest
    pose) change as the prompt differs from a normal take: the prompt's traits (T,) minus
    the mean traits of ``table``'s (``style_bank.TraitTable``) ``neutral`` takes of the
    content nearest to the prompt, fitted by :func:`fit_profile` on ``fitting_form(reference)``
    in the table's per-trait SD. What a prompt of a style nobody labelled does, it asks of the
    character (docs/evaluation.md, "Motion prompts by their traits").

    Raises:
        MotionsError: the table has no ``neutral`` takes, or the reference has no traits
            (no legs or torso: ``style_traits.traits``).
    """
    t = np.asarray(prompt_traits, np.float64).reshape(-1)
    rows = [i for i, s in enumerate(table.styles) if s == neutral]
    if not rows:
        raise MotionsError(f"trait table: no {neutral!r} takes to compare a motion prompt with")
    d = table.distances(t)
    k = rows[int(np.argmin(d[rows]))]
    target = t - table.mean[k]
    ref = fitting_form(reference)
    profile, residual = fit_profile([ref], target, table.scale, rounds=rounds)
    reached = profile_change([ref], profile)
    profile = dataclasses.replace(profile, standing=standing_posture(profile))
    return TraitTransfer(profile, table.contents[k], target, reached, np.asarray(table.scale, np.float64), residual)
