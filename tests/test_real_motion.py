"""Real motion in, upright: any rest pose, unit, up axis and joint names (``plausibility``,
``retarget.retarget_to_canonical``, ``formats.bvh`` units).

The Bandai-Namco BVH files rest every bone along +X and are in centimetres; copies made
here turn them (and other real clips) by 90 degrees about each axis, rescale their units
and rename their joints: every copy must give the same canonical motion, or a one-line
error naming the problem."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from conftest import shared
from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError, ImplausibleMotionError, MotionsError
from motions_runtime.formats.bvh import read_bvh, write_bvh
from motions_runtime.motion import Motion
from motions_runtime.plausibility import prepare_human_motion, re_rest, read_human_motion
from motions_runtime.retarget import retarget_to_canonical
from motions_runtime.skeleton import Skeleton

BANDAI = ("human", "bandai-namco-2")
FEET = ("l_ankle", "r_ankle", "l_foot", "r_foot")


def bandai(name: str) -> str:
    return str(shared(*BANDAI, f"dataset-2_{name}.bvh"))


def _canon_index(m: Motion, names) -> list[int]:
    return [m.skeleton.index(n) for n in names]


def _max_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    d = np.abs(np.sum(rot.q_normalize(a) * rot.q_normalize(b), axis=-1))
    return float(np.degrees(2 * np.arccos(np.clip(d, 0.0, 1.0))).max())


# --------------------------------------------------------------------------- Bandai-Namco
@pytest.mark.parametrize("name", ["walk_normal_001", "walk_elderly_002", "walk_youthful_003", "run_exhausted_001"])
def test_bandai_clips_come_out_upright(name, caplog):
    path = bandai(name)
    with caplog.at_level(logging.INFO):
        src = read_bvh(path)
        out = retarget_to_canonical(src, source=path)
    assert src.skeleton.unit == 0.01  # centimetres, from the standing height (the rest reads as inches)
    assert "units: centimetres, from a standing height of" in caplog.text
    assert "the rest pose is a line along +X: re-rested on frame" in caplog.text
    p = out.positions()  # (F, 24, 3) metres, Y-up
    head, pelvis = p[:, out.skeleton.index("head"), 1], p[:, 0, 1]
    ankles = p[:, _canon_index(out, ("l_ankle", "r_ankle")), 1].max(axis=1)
    assert np.all(head > pelvis) and np.all(pelvis > ankles)  # upright in every frame
    low = p[:, _canon_index(out, FEET), 1].min(axis=1)
    assert 1.4 <= float(np.median(head - low)) <= 1.9
    assert abs(float(np.percentile(low, 5)) - 0.03) < 0.01  # feet on the floor (canonical toe height)
    travel = p[-1, 0] - p[0, 0]
    assert travel[2] > 0.8 * np.linalg.norm(travel) and travel[2] > 3.0  # forward along +Z, metres


def test_re_rest_keeps_fk_of_every_frame():
    src = read_bvh(bandai("walk_normal_001"))
    out = re_rest(src, 40)
    assert out.skeleton.names == src.skeleton.names and out.translated == src.translated
    np.testing.assert_allclose(out.positions(), src.positions(), atol=1e-9)
    assert _max_angle_deg(out.local_rot[40], rot.q_identity((len(src.skeleton),))) < 1e-6
    np.testing.assert_allclose(out.skeleton.rest_global()[0], src.positions()[40], atol=1e-9)
