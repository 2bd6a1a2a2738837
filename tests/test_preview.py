"""``motions-runtime preview``: skinning, the renderer, sheets and GIFs."""

from __future__ import annotations

import io

import numpy as np
import pytest

pytest.importorskip("PIL")
from PIL import Image  # noqa: E402

from conftest import REPO  # noqa: E402
from motions_runtime import cli, render  # noqa: E402
from motions_runtime.formats import load_motion  # noqa: E402
from motions_runtime.formats.bvh import write_bvh  # noqa: E402
from motions_runtime.formats.gltf_mesh import read_skinned_mesh  # noqa: E402
from motions_runtime.kinematics import fk, fk_matrices  # noqa: E402
from motions_runtime.preview import PreviewError, preview  # noqa: E402
from motions_runtime.progress import ProgressBar  # noqa: E402
from synthetic import synthetic_walk  # noqa: E402

WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
SPEARMAN = REPO / "data" / "characters" / "zeroad" / "human_male_spearman.glb"


@pytest.fixture(scope="module")
def wuson_mesh():
    return read_skinned_mesh(WUSON)


def test_fk_matrices_match_fk(wuson_mesh):
    m = load_motion(WUSON, "Wuson_Walk").slice(0, 5)
    g = fk_matrices(m.skeleton, m.local_rot, m.root_pos)
    p, _ = fk(m.skeleton, m.local_rot, m.root_pos)
    assert g.shape == (5, m.skeleton.num_joints, 4, 4)
    np.testing.assert_allclose(g[..., :3, 3], p, atol=1e-12)


@pytest.mark.parametrize("path", [WUSON, SPEARMAN])
def test_rest_pose_skins_to_the_bind_pose(path):
    """Joints at rest and the inverse bind matrices cancel: vertices stay where the file has them."""
    mesh = read_skinned_mesh(path)
    sk = mesh.skeleton
    v = mesh.skin(fk_matrices(sk, sk.rest_rot, sk.offsets[0]))
    assert v.shape == mesh.positions.shape and mesh.num_triangles > 100
    np.testing.assert_allclose(v, mesh.positions, atol=1e-4 * np.ptp(mesh.positions))
    np.testing.assert_allclose(mesh.weights.sum(axis=1), 1.0, atol=1e-9)
    assert mesh.winding == 1


def test_skin_one_joint_moves_its_vertices_rigidly(wuson_mesh):
    """Translating every joint by d moves every vertex by d (weights sum to 1)."""
    sk = wuson_mesh.skeleton
    g = fk_matrices(sk, sk.rest_rot, sk.offsets[0])
    moved = g.copy()
    moved[:, :3, 3] += np.array([0.5, -1.0, 2.0])
    d = wuson_mesh.skin(moved) - wuson_mesh.skin(g)
    np.testing.assert_allclose(d, np.broadcast_to([0.5, -1.0, 2.0], d.shape), atol=1e-9)


def test_camera_side_view_axes():
    cam = render.Camera.looking_at(np.array([0.0, 0.0, 1.0]), "side")
    np.testing.assert_allclose(cam.rot, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)  # right side faces us
    for view in render.VIEWS:
        r = render.Camera.looking_at(np.array([0.6, 0.0, 0.8]), view).rot
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)


def _cells(img: Image.Image, cell: int, band: int, frames: int) -> list[np.ndarray]:
    a = np.asarray(img.convert("RGB"), np.float64)
    return [a[band:band + cell, k * cell:(k + 1) * cell] for k in range(frames)]


def test_sheet_of_a_mesh_draws_the_character_in_every_cell(tmp_path, wuson_mesh):
    out = preview(WUSON, tmp_path / "w.png", clips=["Wuson_Walk"], frames=4, size=96, title="")
    img = Image.open(out)
    band = max(14, 96 // 10)
    assert img.size == (4 * 96, band + 96 + band)
    cells = _cells(img, 96, band, 4)
    bg = np.array(render.BACKGROUND, np.float64)
    for c in cells:  # a character covers a good part of each cell
        assert np.mean(np.abs(c - bg).sum(axis=-1) > 60) > 0.05
    assert np.abs(cells[0] - cells[1]).mean() > 1.0  # the poses differ


def test_gif_of_two_clips_side_by_side(tmp_path):
    out = preview(SPEARMAN, tmp_path / "s.gif", clips=["walk", "run"], size=64)
    im = Image.open(out)
    walk = load_motion(SPEARMAN, "walk")
    assert im.size[0] == 2 * 64
    assert im.n_frames == walk.num_frames  # the longer clip's length at its fps (30)
    im.seek(0)
    a = np.asarray(im.convert("RGB"), np.float64)
    im.seek(im.n_frames // 2)
    b = np.asarray(im.convert("RGB"), np.float64)
    assert np.abs(a - b).mean() > 0.5


def test_skeleton_only_file(tmp_path):
    bvh = tmp_path / "walk.bvh"
    write_bvh(bvh, synthetic_walk(frames=40))
    out = preview(bvh, tmp_path / "walk.png", frames=3, size=64)
    a = np.asarray(Image.open(out).convert("RGB"), np.float64)
    assert (np.abs(a - np.array(render.BACKGROUND)).sum(axis=-1) > 100).mean() > 0.002  # bones drawn


def test_errors_name_the_clips_and_suffixes(tmp_path):
    with pytest.raises(PreviewError, match="Wuson_Walk"):
        preview(WUSON, tmp_path / "x.png", clips=["nope"])
    with pytest.raises(PreviewError, match=r"\.png"):
        preview(WUSON, tmp_path / "x.bmp")
    assert not list(tmp_path.iterdir())


def test_cli_preview_quiet_when_piped(tmp_path, capsys):
    rc = cli.main(["preview", str(WUSON), "--clip", "Wuson_Run", "--frames", "2", "--size", "48",
                   "-o", str(tmp_path / "r.png")])
    assert rc == 0
    cap = capsys.readouterr()
    assert "wrote" in cap.out and cap.err == ""
    assert cli.main(["preview", str(WUSON), "--clip", "nope", "-o", str(tmp_path / "r.png")]) == 2


def test_progress_bar_delay():
    s = io.StringIO()
    bar = ProgressBar("x", 3, stream=s, force=True, delay=3600)
    bar.update(1, 3)
    bar.update(3, 3)
    bar.close()
    assert s.getvalue() == ""  # finished before the delay: silent
    s = io.StringIO()
    bar = ProgressBar("x", 3, stream=s, force=True)
    bar.update(3, 3)
    bar.close()
    assert "3/3" in s.getvalue()


def test_the_camera_does_not_turn_with_the_pose_of_the_limbs():
    """A clip whose legs are swung out (a style) is seen from the same side as the clip it
    was made from: view_axes reads the facing from the rest pose under the clip's root."""
    from motions_runtime import rotations as rot
    from motions_runtime.formats import load_motion
    from motions_runtime.render import body_part_groups, view_axes

    m = load_motion(REPO / "data" / "characters" / "wuson" / "Testwuson.glb", animation="Wuson_Walk")
    m = m.replace(root_pos=np.broadcast_to(m.root_pos[:1], m.root_pos.shape).copy())   # in place
    groups = body_part_groups(m.skeleton)
    q = m.local_rot.copy()
    swing = rot.a_to_q(np.array([0.0, 0.0, 0.6]))
    for j in list(groups["left_leg"])[:1] + list(groups["left_arm"])[:1]:
        q[:, j] = rot.q_mul(q[:, j], swing)
    f0, _, how0 = view_axes(m)
    f1, _, how1 = view_axes(m.replace(local_rot=q))
    assert how0 == how1 == "left-right"
    assert np.degrees(np.arccos(np.clip(f0 @ f1, -1, 1))) < 1.0


def test_helper_bones_are_not_drawn():
    """0 A.D.'s horse keeps helper joints without a rest pose at the world origin (the
    second ear bones, the tail's end, the mane): ``features.helper_joints`` finds exactly
    those, and the stick figure draws every other link."""
    from motions_runtime.features import helper_joints

    sk = load_motion(REPO / "data/characters/zeroad/horse.glb", animation="walk").skeleton
    helpers = helper_joints(sk)
    assert sorted(sk.names[j] for j in helpers) == ["hair", "l_ear_2", "r_ear_2", "tail10", "tail8", "tail9"]
    drawn = set(render.drawn_bones(sk).tolist())
    assert drawn == {j for j in range(1, sk.num_joints) if j not in helpers and sk.parents[j] not in helpers}
    spearman = load_motion(SPEARMAN, animation="walk").skeleton
    assert not helper_joints(spearman)
    assert render.drawn_bones(spearman).tolist() == [j for j, p in enumerate(spearman.parents) if p >= 0]
