"""--noise-out saves the documented draw (default_rng(seed).standard_normal((B, F, D)),
float64, one draw for all variations); --noise-in replays it, whatever the seed."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO

WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"


def test_noise_out_is_the_documented_draw_and_noise_in_replays_it(tmp_path):
    from motions_runtime.cli import main

    common = [str(WUSON), "--style", "sad", "--steps", "2"]
    assert main(["stylize", *common, "--variations", "2", "--frames", "12", "--seed", "3",
                 "--noise-out", str(tmp_path / "x.npy"), "-o", str(tmp_path / "a.glb")]) == 0
    x_t = np.load(tmp_path / "x.npy")
    assert x_t.dtype == np.float64 and x_t.shape[:2] == (2, 12)
    np.testing.assert_array_equal(x_t, np.random.default_rng(3).standard_normal(x_t.shape))
    assert main(["stylize", *common, "--seed", "99", "--noise-in", str(tmp_path / "x.npy"),
                 "-o", str(tmp_path / "b.glb")]) == 0
    assert (tmp_path / "a.glb").read_bytes() == (tmp_path / "b.glb").read_bytes()


@pytest.mark.parametrize("extra, words", [(["--frames", "13"], "sets the variations and frames"),
                                          ([], "must be (variations, frames, features)")])
def test_noise_in_shape_errors(tmp_path, capsys, extra, words):
    from motions_runtime.cli import main

    np.save(tmp_path / "x.npy", np.zeros((1, 12, 225)) if extra else np.zeros((12, 225)))
    assert main(["stylize", str(WUSON), "--style", "sad", "--noise-in", str(tmp_path / "x.npy"), *extra,
                 "-o", str(tmp_path / "o.glb")]) == 2
    assert words in capsys.readouterr().err and not (tmp_path / "o.glb").exists()
