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


# --------------------------------------------------------------------------- copies on purpose
def _axis_rot(axis: str, deg: float = 90.0) -> np.ndarray:
    return rot.q_to_r(rot.axis_angle_q(np.eye(3)["XYZ".index(axis)], np.deg2rad(deg)))


def _copy(src: Motion, tmp_path, tag: str, r: np.ndarray, scale: float, prefix: str) -> Motion:
    """``src`` turned by ``r`` (3, 3) and scaled by ``scale`` in its file frame, joints
    renamed with ``prefix``, written as BVH (rest rotations and ``base`` baked) and read
    back: the unit and the up axis are the reader's and the retargeter's to find."""
    sk = src.skeleton
    base = np.eye(4)
    base[:3, :3] = scale * r
    moved = Skeleton(tuple(prefix + n for n in sk.names), sk.parents, sk.offsets, sk.rest_rot, sk.rest_scale,
                     base @ sk.base, sk.unit)
    path = tmp_path / f"{src.name.replace('/', '_')}_{tag}.bvh"
    write_bvh(path, src.replace(skeleton=moved))
    return read_bvh(path)


COPIES = {  # tag: (rotation, scale of the file's lengths, joint-name prefix)
    "rx90_mm": (_axis_rot("X"), 10.0, ""),
    "ry90_inch": (_axis_rot("Y"), 1 / 2.54, "mixamorig:"),
    "rz90_x100": (_axis_rot("Z"), 100.0, "Bip01 "),
    "rz-90_m": (_axis_rot("Z", -90.0), 0.01, "Bip01 "),
}


def _real_clips() -> dict[str, Motion]:
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.formats.gltf import read_gltf

    biped = read_gltf(shared("human", "zeroad", "biped_citizen.glb"))
    return {
        "bandai": read_bvh(bandai("walk_feminine_001")).slice(0, 120),
        "cmu": read_bvh(shared("human", "cmu", "01_01.bvh")).slice(0, 240),
        "deepmimic": read_deepmimic(shared("human", "deepmimic", "humanoid3d_run.txt")),
        "zeroad": biped.animations["citizen/walk_relax_f"],
    }


@pytest.fixture(scope="module")
def real_clips() -> dict[str, Motion]:
    return _real_clips()


@pytest.mark.parametrize("key", ["bandai", "cmu", "deepmimic", "zeroad"])
def test_turned_rescaled_renamed_copies_give_the_same_canonical_motion(real_clips, key, tmp_path):
    src = real_clips[key]
    want = retarget_to_canonical(src)
    for tag, (r, scale, prefix) in COPIES.items():
        copy = _copy(src, tmp_path, tag, r, scale, prefix)
        got = retarget_to_canonical(copy)
        err = float(np.abs(got.positions() - want.positions()).max())
        assert err < 0.01, f"{key} {tag}: joints {err:.4f} m apart"
        assert _max_angle_deg(got.local_rot, want.local_rot) < 2.0, f"{key} {tag}"
        if key == "bandai" and tag != "rz90_x100":  # centimetres made mm, inches, metres: the reader finds them
            assert copy.skeleton.unit == pytest.approx(0.01 / scale, rel=1e-9), tag


# --------------------------------------------------------------------------- refused
def test_quadrupeds_and_legless_rigs_are_refused_as_human_motion():
    from motions_runtime.formats import load_motion
    from motions_runtime.paths import data_dir

    for parts in (("characters", "zeroad", "horse.glb"), ("characters", "panda", "panda-walk4.egg.pz"),
                  ("characters", "zeroad", "wolf.glb")):
        path = data_dir().joinpath(*parts)
        with pytest.raises(ImplausibleMotionError, match=r"(which way is up|not a human)") as e:
            retarget_to_canonical(load_motion(path), source=path)
        assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_lying_down_in_every_frame_with_no_upright_rest_is_an_error():
    """A Bandai walk laid flat along its path (the body turned 90 degrees about the hips'
    side axis in every frame, the hips' path kept) on its own line-shaped rest: every
    pose is straight, but its feet -> head axis is the way it travels."""
    src = read_bvh(bandai("walk_normal_001")).slice(0, 90)
    hips = src.skeleton.index("Hips")
    lie = rot.axis_angle_q(np.array([1.0, 0.0, 0.0]), np.deg2rad(90.0))  # head towards +Z, the travel
    q = src.local_rot.copy()
    q[:, hips] = rot.q_mul(lie, q[:, hips])
    assert read_human_motion(src).up_name == "+Y"
    with pytest.raises(ImplausibleMotionError, match=r"cannot tell which way is up: .* is the way it travels"):
        retarget_to_canonical(src.replace(local_rot=q))


def test_upright_rest_clips_keep_their_reading(real_clips, caplog):
    """CMU, DeepMimic and 0 A.D. rest upright: no correction, up +Y, units as their readers say."""
    for key in ("cmu", "deepmimic", "zeroad"):
        src = real_clips[key]
        with caplog.at_level(logging.INFO, logger="motions_runtime.plausibility"):
            caplog.clear()
            motion, _, r = prepare_human_motion(src)
        assert motion is src and r.rest_upright and r.rest_frame is None and r.up_name == "+Y", key
        assert 1.0 <= r.standing_height * r.unit <= 1.9, key  # the top joint: head, or DeepMimic's neck
        assert "re-rested" not in caplog.text


def test_style_motion_prompt_refuses_a_quadruped():
    """``--style-motion horse.glb`` on the bundled Wuson bundle: a one-line error naming the
    file, before anything is encoded."""
    from conftest import REPO
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.prompt_encoding import PromptEncoder

    bundle = REPO / "models" / "bundles" / "wuson-walk"
    if not (bundle / "manifest.json").is_file():
        pytest.skip("the bundled Wuson bundle is absent")
    horse = REPO / "data" / "characters" / "zeroad" / "horse.glb"
    with pytest.raises(ImplausibleMotionError, match="not a standing human motion") as e:
        PromptEncoder(load_bundle_manifest(bundle)).motion_code(horse)
    assert str(e.value).startswith(str(horse)) and "\n" not in str(e.value)
