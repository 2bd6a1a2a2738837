"""Contact sheets: stick-figure PNGs of real motions, atomic writing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
import matplotlib.image  # noqa: E402

from motions_runtime import rotations as rot  # noqa: E402
from motions_runtime.errors import FormatError, MotionsError  # noqa: E402
from motions_runtime.formats import load_motion  # noqa: E402
from motions_training import contact_sheet as cs  # noqa: E402
from synthetic import synthetic_walk  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DPI = 40


@pytest.fixture(scope="module")
def horse():
    return load_motion(REPO / "data" / "characters" / "zeroad" / "horse.glb", "walk")


@pytest.fixture(scope="module")
def wuson():
    return load_motion(REPO / "data" / "characters" / "wuson" / "Testwuson.glb", "Wuson_Walk")


def _static(m):
    f = m.num_frames
    return m.replace(local_rot=np.repeat(m.local_rot[:1], f, 0), root_pos=np.repeat(m.root_pos[:1], f, 0))


def _img(path: Path) -> np.ndarray:
    return matplotlib.image.imread(str(path))[..., :3]  # (H, W, 3) floats in [0, 1]


def _cells(img: np.ndarray, row: int, frames: int, title: bool = False) -> list[np.ndarray]:
    """The pose area (not the frame labels) of each cell of one row."""
    top = (cs.TITLE_IN if title else cs.TOP_IN) + row * (cs.CELL_IN + cs.TEXT_IN)
    c = round(cs.CELL_IN * DPI)
    y0, x0 = round(top * DPI), round(cs.LABEL_IN * DPI)
    return [img[y0:y0 + c, x0 + k * c:x0 + (k + 1) * c] for k in range(frames)]


def test_two_rows_taller_coloured_not_blank(tmp_path, horse, wuson):
    one = cs.contact_sheet([("horse walk", horse)], tmp_path / "one.png", frames=4, dpi=DPI)
    two = cs.contact_sheet([("horse walk", horse), ("Wuson walk", wuson)], tmp_path / "two.png", frames=4,
                           dpi=DPI, title="two characters")
    a, b = _img(one), _img(two)
    w1, h1 = cs.sheet_size(1, 4, False)
    w2, h2 = cs.sheet_size(2, 4, True)
    assert a.shape[:2] == (round(h1 * DPI), round(w1 * DPI))
    assert b.shape[:2] == (round(h2 * DPI), round(w2 * DPI))
    assert a.shape[1] == b.shape[1] and b.shape[0] > 1.7 * a.shape[0]
    for img, rows in ((a, 1), (b, 2)):
        assert np.allclose(img[0, 0], 1.0)  # white background
        for r in range(rows):
            ink = np.concatenate([c.reshape(-1, 3) for c in _cells(img, r, 4, title=rows == 2)])
            dark = (ink.min(axis=1) < 0.8).mean()
            assert 0.005 < dark < 0.5, dark  # strokes in every row, not a filled block
            # left limbs are blue, right limbs red/orange (both skeletons have named sides)
            assert ((ink[:, 2] > ink[:, 0] + 0.3)).sum() > 10
            assert ((ink[:, 0] > ink[:, 2] + 0.3)).sum() > 10
        assert len(np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.png", "two.png"]  # no temp files


def test_static_row_differs_from_walking_row(tmp_path, wuson):
    walk = _img(cs.contact_sheet([("clip", wuson)], tmp_path / "walk.png", frames=5, dpi=DPI))
    still = _img(cs.contact_sheet([("clip", _static(wuson))], tmp_path / "still.png", frames=5, dpi=DPI))
    assert walk.shape == still.shape
    assert np.abs(walk - still).mean() > 1e-3
    sc, wc = _cells(still, 0, 5), _cells(walk, 0, 5)
    # a static clip draws the same pose in every cell; a walk does not
    assert max(np.abs(c - sc[0]).max() for c in sc[1:]) < 0.05
    assert max(np.abs(c - wc[0]).mean() for c in wc[1:]) > 5e-3
    # the front view is another picture of the same clip
    front = _img(cs.contact_sheet([("clip", wuson)], tmp_path / "front.png", frames=5, dpi=DPI, view="front"))
    assert np.abs(front - walk).mean() > 1e-3


def test_view_axes(horse, wuson):
    for m in (horse, wuson):  # walk in place: the body's left-right offset decides; both face +-Z
        fwd, left, how = cs.view_axes(m)
        assert how == "left-right" and abs(fwd[2]) > 0.95 and abs(left[0]) > 0.95
        assert np.allclose(np.cross(left, [0.0, 1.0, 0.0]), fwd)
    walk = synthetic_walk(60)  # travels along +Z, left = +X
    fwd, left, how = cs.view_axes(walk)
    assert how == "travel" and fwd[2] > 0.99 and left[0] > 0.99
    # turn the whole horse by 90 degrees about +Y: its axes turn with it
    r = np.eye(4)
    r[:3, :3] = rot.q_to_r(rot.a_to_q(np.array([0.0, np.pi / 2, 0.0])))
    turned = horse.replace(skeleton=dataclasses.replace(horse.skeleton, base=r @ horse.skeleton.base))
    fwd0, _, _ = cs.view_axes(horse)
    fwd1, _, how = cs.view_axes(turned)
    assert how == "left-right" and np.allclose(fwd1, r[:3, :3] @ fwd0, atol=1e-6)


def test_bad_arguments(tmp_path, wuson):
    out = tmp_path / "x.png"
    row = [("w", wuson)]
    for kw in ({"frames": 0}, {"frames": 2.5}, {"view": "top"}, {"dpi": 0}):
        with pytest.raises(MotionsError):
            cs.contact_sheet(row, out, **kw)
    with pytest.raises(MotionsError, match="at least one row"):
        cs.contact_sheet([], out)
    with pytest.raises(MotionsError, match="row 0"):
        cs.contact_sheet([wuson], out)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_atomic_replace(tmp_path, wuson, monkeypatch):
    out = tmp_path / "deep" / "er" / "sheet.png"
    assert cs.contact_sheet([("w", wuson)], out, frames=2, dpi=DPI) == out  # parent dirs created
    good = out.read_bytes()
    assert good[:8] == b"\x89PNG\r\n\x1a\n"

    def broken_savefig(self, fh, **kw):
        fh.write(b"half a png")
        raise OSError("disk full")

    with monkeypatch.context() as mp:
        mp.setattr("matplotlib.figure.Figure.savefig", broken_savefig)
        with pytest.raises(FormatError, match="disk full"):
            cs.contact_sheet([("w", wuson)], out, frames=2, dpi=DPI)
    assert out.read_bytes() == good
    with monkeypatch.context() as mp:  # failing while drawing, before any file is opened
        mp.setattr(cs, "_row_poses", lambda *a: (_ for _ in ()).throw(RuntimeError("boom")))
        with pytest.raises(RuntimeError, match="boom"):
            cs.contact_sheet([("w", wuson)], out, frames=2, dpi=DPI)
    assert out.read_bytes() == good
    assert [p.name for p in out.parent.iterdir()] == ["sheet.png"]
    cs.contact_sheet([("w", wuson), ("still", _static(wuson))], out, frames=2, dpi=DPI)
    assert out.read_bytes() != good and [p.name for p in out.parent.iterdir()] == ["sheet.png"]
