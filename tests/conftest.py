"""Shared test fixtures: where the sample data lives, and small helpers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
# The workplace's shared data sits beside the checkout (../shared/data); CI has it there too.
SHARED_DATA = Path(os.environ.get("MOTIONS_SHARED_DATA", REPO.parent / "shared" / "data"))


def shared(*parts: str) -> Path:
    """Path of a file under the shared sample data; skips the test when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"sample data not found: {p}")
    return p


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def encoders_dir() -> Path:
    """The prompt encoders that ship with the package (``encoders/``, committed; no torch)."""
    from motions_runtime.paths import shipped_encoders_dir

    d = shipped_encoders_dir()
    assert d is not None and (d / "manifest.json").is_file(), "the shipped encoders (encoders/) are missing"
    return d


@pytest.fixture(scope="session")
def tiny_style_model(tmp_path_factory) -> Path:
    """A randomly initialised tiny style model (stage 1) with real canonical feature
    statistics (the DeepMimic walk), saved once per test session."""
    torch = pytest.importorskip("torch")
    from motions_runtime.features import NormStats, motion_to_features
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.retarget import retarget_to_canonical
    from motions_training.style_model import CONFIGS, StyleModel, save_checkpoint

    torch.manual_seed(0)
    walk = retarget_to_canonical(read_deepmimic(REPO / "data" / "human" / "deepmimic" / "humanoid3d_walk.txt"))
    stats = NormStats.fit([motion_to_features(walk.resample(30), 1.0)])
    path = tmp_path_factory.mktemp("tiny_style") / "model.safetensors"
    save_checkpoint(path, StyleModel(CONFIGS["tiny"]), {"norm_mean": stats.mean.astype(np.float32),
                                                         "norm_std": stats.std.astype(np.float32), "step": 0})
    return path


@pytest.fixture(scope="session")
def tiny_bundle(tmp_path_factory, encoders_dir, tiny_style_model) -> Path:
    """A real Wuson bundle (``motions-export bundle``) of a 2-step tiny character run on a
    random tiny style model with real canonical norm stats, built once per test session
    (~25 s on one core); the runtime tests (test_stylize, test_engine_doc) run on it."""
    torch = pytest.importorskip("torch")
    from motions_export.cli import main as export_main
    from motions_training.cli import main as train_main

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        root = tmp_path_factory.mktemp("tiny_bundle")
        style = tiny_style_model
        run = root / "run"
        wuson = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
        assert train_main(["character", str(wuson), "--animation", "Wuson_Walk", "--out", str(run), "--style-model",
                           str(style), "--config", "tiny", "--steps", "2", "--batch", "2"]) == 0
        out = root / "bundle"
        assert export_main(["--threads", "1", "bundle", str(run), "--out", str(out), "--encoders",
                            str(encoders_dir)]) == 0
    finally:
        torch.set_num_threads(threads)
    return out
