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

from motions_runtime.char_styles import StyleProfile, stylize_character
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.motion import Motion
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
