"""BVH reader and writer: the sample files, round trips, conventions and bad input."""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest
from conftest import shared

from motions_runtime import FormatError, Motion, Skeleton
from motions_runtime import rotations as R
from motions_runtime.formats.bvh import atomic_write_text, guess_unit, read_bvh, write_bvh

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


@pytest.fixture(scope="module")
def cmu():
    return read_bvh(shared("human", "cmu", "01_01.bvh"))


def _same_rotation(a: np.ndarray, b: np.ndarray) -> float:
    """Max angle (radians) between two quaternion arrays."""
    d = np.abs(np.sum(R.q_normalize(a) * R.q_normalize(b), axis=-1))
    return float(np.max(2 * np.arccos(np.clip(d, 0.0, 1.0))))


def _positions_by_name(m: Motion, names) -> np.ndarray:
    return m.positions()[:, [m.skeleton.index(n) for n in names]]


# --------------------------------------------------------------------------- sample data
def test_cmu_01_01(cmu):
    sk = cmu.skeleton
    assert sk.num_joints == 31
    assert cmu.num_frames == 2752
    assert cmu.fps == 120.0
    assert cmu.name == "01_01"
    assert sk.names[:3] == ("Hips", "LHipJoint", "LeftUpLeg")
    assert len(set(sk.names)) == 31
    assert np.allclose(sk.rest_rot, R.q_identity((31,)))
    # first frame: root position and a known rotation straight from the file
    assert np.allclose(cmu.root_pos[0], [9.3722, 17.8693, -17.3198])
    assert np.allclose(sk.offsets[sk.index("LeftUpLeg")], [1.36306, -1.79463, 0.83929])
    # CMU: Zrotation Yrotation Xrotation, intrinsic, degrees
    lhip = sk.index("LHipJoint")
    assert _same_rotation(cmu.local_rot[0, lhip], R.e_to_q(np.array([0.0, 0.0, 0.0]), "ZYX")) < 1e-9
    luleg = sk.index("LeftUpLeg")
    assert _same_rotation(cmu.local_rot[0, luleg], R.e_to_q(np.array([-17.0, 0.0, 0.0]), "ZYX", degrees=True)) < 1e-9


def test_cmu_01_03_and_boxing(caplog):
    m = read_bvh(shared("human", "cmu", "01_03.bvh"))
    assert (m.skeleton.num_joints, m.num_frames, m.fps) == (31, 4511, 120.0)
    with caplog.at_level(logging.WARNING):
        b = read_bvh(shared("human", "boxing", "Boxing_Toes.bvh"))
    # The file holds one frame more than its header declares; the declared count wins.
    assert "declares Frames: 3069" in caplog.text
    assert (b.skeleton.num_joints, b.num_frames, b.fps) == (21, 3069, 100.0)
    assert b.skeleton.names[:5] == ("Hips", "Ab", "Chest", "Neck", "Head")
    # Boxing channels are Zrotation Xrotation Yrotation: first frame of the Hips.
    q = R.e_to_q(np.array([1.327254, -1.993820, 179.842245]), "ZXY", degrees=True)
    assert _same_rotation(b.local_rot[0, 0], q) < 1e-9
    assert np.allclose(b.root_pos[0], [-6.101614, 91.753342, 50.165031])


def test_end_sites(cmu):
    m = read_bvh(shared("human", "cmu", "01_01.bvh"), end_sites=True)
    sk = m.skeleton
    ends = [n for n in sk.names if n.endswith("_end")]
    assert sk.num_joints == 31 + len(ends) and len(ends) == 7
    for n in ends:
        i = sk.index(n)
        assert sk.children(i) == [] and sk.names[sk.parents[i]] + "_end" == n
    assert "Head_end" in ends and "LeftToeBase_end" in ends
    # The joints shared with the default read move identically.
    assert np.allclose(_positions_by_name(m, cmu.skeleton.names), cmu.positions())


def test_units_and_up_axis():
    for parts, unit in ((("human", "cmu", "01_01.bvh"), 0.0254 / 0.45), (("human", "boxing", "Boxing_Toes.bvh"), 0.01)):
        m = read_bvh(shared(*parts), end_sites=True)
        sk = m.skeleton
        assert sk.unit == pytest.approx(unit)
        assert 1.4 <= sk.height() * sk.unit <= 2.0  # an adult, in metres
        rest, _ = sk.rest_global()
        head = sk.index("Head_end")
        feet = [i for i, n in enumerate(sk.names) if "Toe" in n or "Foot" in n]
        assert feet and rest[head, 1] > rest[feet, 1].max()  # Y is up
        pos = m.positions()
        assert np.all(pos[:, head, 1] > pos[:, feet, 1].max(axis=1))  # upright in every frame
    m = read_bvh(shared("human", "cmu", "01_01.bvh"), unit=0.01)
    assert m.skeleton.unit == 0.01
    assert guess_unit(170.0) == 0.01 and guess_unit(1.75) == 1.0 and guess_unit(67.0) == 0.0254


# --------------------------------------------------------------------------- round trips
def test_round_trip_cmu_full(cmu, tmp_path):
    out = tmp_path / "rt.bvh"
    write_bvh(out, cmu)
    back = read_bvh(out)
    assert back.skeleton.names == cmu.skeleton.names
    assert np.array_equal(back.skeleton.parents, cmu.skeleton.parents)
    assert back.num_frames == cmu.num_frames and back.fps == cmu.fps
    assert np.abs(back.positions() - cmu.positions()).max() < 1e-5  # file units


@pytest.mark.parametrize("order", ORDERS)
def test_euler_orders_round_trip(cmu, tmp_path, order):
    clip = cmu.slice(0, 120)
    out = tmp_path / f"{order}.bvh"
    write_bvh(out, clip, order=order)
    text = out.read_text()
    assert " ".join(f"{a}rotation" for a in order) in text
    back = read_bvh(out)
    assert _same_rotation(back.local_rot, clip.local_rot) < 1e-6
    assert np.abs(back.positions() - clip.positions()).max() < 1e-5


def test_mixed_orders_and_position_channels(tmp_path):
    """Per-joint channel orders, position channels on a non-root joint, a known FK answer."""
    text = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Yrotation Xposition Yposition Zposition Zrotation Xrotation
  JOINT arm
  {
    OFFSET 1 0 0
    CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 2 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 1 2 3 90 0   5 0 0  0 0 0
0 1 2 3 90 0   5 0 0  0 0 0
"""
    p = tmp_path / "mixed.bvh"
    p.write_text(text)
    m = read_bvh(p, end_sites=True)
    assert m.fps == 25.0 and m.skeleton.names == ("root", "arm", "arm_end")
    assert np.allclose(m.root_pos, [[1, 2, 3]] * 2)
    assert np.allclose(m.skeleton.offsets[1], [5, 0, 0])  # first frame's position channels
    pos = m.positions()
    # root turned 90 degrees about Z (Y rotation 0): +X -> +Y
    assert np.allclose(pos[0, 1], [1, 2 + 5, 3]) and np.allclose(pos[0, 2], [1, 2 + 7, 3])
    assert m.translated == ()  # position channels that hold still are no animation
    # a moving position channel on a non-root joint is animated (Motion.translated)
    row = "0 1 2 3 90 0   5 0 0  0 0 0\n"
    p.write_text(text.replace(row * 2, row + row.replace(" 5 ", " 6 ")))
    moving = read_bvh(p, end_sites=True)
    assert moving.translated == (1,) and np.allclose(moving.joint_pos[:, 0], [[5, 0, 0], [6, 0, 0]])
    assert np.allclose(moving.skeleton.offsets[1], [5, 0, 0])
    assert np.allclose(moving.positions()[1, 1], [1, 2 + 6, 3])
    # ... and written back: the re-read clip has the same world positions
    write_bvh(tmp_path / "back.bvh", moving)
    back = read_bvh(tmp_path / "back.bvh", end_sites=True)
    assert back.translated == (1,)
    assert np.allclose(back.positions(), moving.positions(), atol=1e-5)


def _random_motion(rng, *, rest=True, roots=1) -> Motion:
    names = ("hips", "spine", "head", "l_leg", "l_foot", "r_leg", "r_foot", "extra_root", "extra_tip")
    names = names[: 7 + 2 * (roots > 1)]
    parents = [-1, 0, 1, 0, 3, 0, 5] + ([-1, 7] if roots > 1 else [])
    j = len(names)
    offsets = rng.normal(size=(j, 3))
    rest_rot = R.q_normalize(rng.normal(size=(j, 4))) if rest else None
    rest_scale = np.repeat(rng.uniform(0.5, 2.0, size=(j, 1)), 3, axis=1) if rest else None
    if rest:
        rest_scale[2] *= -1  # a mirrored joint (negative uniform scale), as in the panda
    base = R.trs_to_matrix(np.array([0.3, -1.0, 2.0]), R.e_to_q(np.array([-90.0, 0, 0]), "XYZ", degrees=True),
                           np.full(3, 0.01)) if rest else None
    sk = Skeleton(names, np.array(parents), offsets, rest_rot, rest_scale, base)
    f = 15
    q = R.q_normalize(rng.normal(size=(f, j, 4)))
    return Motion(sk, q, rng.normal(size=(f, 3)), 30.0, "random")


def test_write_bakes_rest_rotations_scales_and_base(tmp_path, rng):
    m = _random_motion(rng, rest=True, roots=2)
    out = tmp_path / "baked.bvh"
    write_bvh(out, m, precision=9)
    back = read_bvh(out, end_sites=True)
    assert set(m.skeleton.names) <= set(back.skeleton.names)
    assert len(back.skeleton.roots) == 2
    assert np.allclose(back.skeleton.rest_rot, R.q_identity((back.skeleton.num_joints,)))
    got = _positions_by_name(back, m.skeleton.names)
    want = m.positions(world=True)
    assert np.abs(got - want).max() < 1e-6 * np.abs(want).max()


def test_end_named_leaves_written_as_end_sites(cmu, tmp_path):
    m = read_bvh(shared("human", "cmu", "01_01.bvh"), end_sites=True).slice(0, 10)
    out = tmp_path / "ends.bvh"
    write_bvh(out, m)
    text = out.read_text()
    assert text.count("End Site") == 7 and "JOINT Head_end" not in text
    back = read_bvh(out, end_sites=True)
    assert back.skeleton.names == m.skeleton.names
    assert np.abs(back.positions() - m.positions()).max() < 1e-5


# --------------------------------------------------------------------------- bad input
def _cmu_text() -> str:
    return shared("human", "cmu", "01_01.bvh").read_text()


@pytest.mark.parametrize(
    "name, edit, message",
    [
        ("truncated_data", lambda t: t[: len(t) // 2], "truncated"),
        ("truncated_hierarchy", lambda t: t[: t.index("JOINT RightUpLeg")] + "MOTION\nFrames: 1\nFrame Time: 0.1\n0\n",
         "not closed"),
        ("channel_count_header",
         lambda t: t.replace("CHANNELS 3 Zrotation Yrotation Xrotation\n", "CHANNELS 3 Zrotation Yrotation\n", 1),
         "declares 3 channels but lists 2"),
        ("channel_count_data", lambda t: t.replace("CHANNELS 3 Zrotation Yrotation Xrotation\n",
                                                   "CHANNELS 4 Zrotation Yrotation Xrotation Xposition\n", 1),
         "channels"),
        ("nan", lambda t: t.replace("\n9.3722 17.8693", "\nnan 17.8693", 1), "not finite"),
        ("non_numeric", lambda t: t.replace("\n9.3722 17.8693", "\n9.3722 abc", 1), "'abc' is not a number"),
        ("bad_offset", lambda t: t.replace("OFFSET 1.36306", "OFFSET one", 1), "not a number"),
        ("no_motion", lambda t: t[: t.index("MOTION")], "MOTION"),
        ("bad_frames", lambda t: t.replace("Frames: 2752", "Frames: many"), "Frames"),
        ("bad_frame_time", lambda t: t.replace("Frame Time: .0083333", "Frame Time: 0"), "Frame Time"),
        ("unknown_channel",
         lambda t: t.replace("Zrotation Yrotation Xrotation\n", "Zrotation Yrotation Wrotation\n", 1),
         "declares 3 channels"),
        ("empty", lambda t: "", "MOTION"),
    ],
)
def test_bad_input_raises_format_error(tmp_path, name, edit, message):
    p = tmp_path / f"{name}.bvh"
    p.write_text(edit(_cmu_text()))
    with pytest.raises(FormatError) as e:
        read_bvh(p)
    assert str(p) in str(e.value) and e.value.path == str(p)
    assert message in str(e.value)


def test_truncated_error_names_line(tmp_path):
    t = _cmu_text()
    lines = t.split("\n")
    cut = "\n".join(lines[:300]) + "\n" + " ".join(lines[300].split()[:10])
    p = tmp_path / "cut.bvh"
    p.write_text(cut)
    with pytest.raises(FormatError, match=r"truncated.*line 301"):
        read_bvh(p)


def test_missing_file():
    with pytest.raises(FormatError, match="cannot read"):
        read_bvh("/nonexistent/x.bvh")


# --------------------------------------------------------------------------- writing safety
def test_writing_never_touches_the_input(tmp_path, cmu):
    src = tmp_path / "in.bvh"
    src.write_bytes(shared("human", "cmu", "01_01.bvh").read_bytes())
    before = (src.read_bytes(), os.stat(src).st_mtime_ns)
    m = read_bvh(src).slice(0, 50)
    write_bvh(tmp_path / "out.bvh", m)
    assert (src.read_bytes(), os.stat(src).st_mtime_ns) == before
    # a failing write leaves neither the target nor a temporary file behind
    with pytest.raises(FormatError, match="Euler order"):
        write_bvh(tmp_path / "bad.bvh", m, order="XXY")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.bvh", "out.bvh"]
    # overwriting in place is atomic: the result is complete and readable
    write_bvh(src, m)
    assert read_bvh(src).num_frames == 50


def test_atomic_write_keeps_old_file_on_error(tmp_path):
    target = tmp_path / "x.txt"
    target.write_text("old")

    def boom(fh):
        fh.write("partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write_text(target, boom)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.txt"]
