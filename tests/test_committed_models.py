"""Parity of the committed trained models: each shipped ONNX graph of the default Wuson
bundle against the committed torch weights at two lengths (ORT optimisation off and on),
and a whole DDIM trajectory with the same noise (DESIGN §11)."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import REPO

pytestmark = pytest.mark.slow

BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
RUN = REPO / "models" / "characters" / "wuson-walk"


@pytest.fixture(scope="module")
def trained():
    from motions_runtime.bundle import verify_bundle
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import load_character_model

    torch.set_num_threads(2)
    manifest = verify_bundle(BUNDLE)
    sm, _ = load_checkpoint(REPO / "models" / "style" / "model.safetensors")
    model, ck = load_character_model(RUN / "model.safetensors", sm)
    return manifest, sm.eval(), model.eval(), ck.spec


def test_bundle_matches_the_committed_run(trained):
    manifest, _, _, spec = trained
    info = json.loads((BUNDLE / "manifest.json").read_text())
    assert info["skeleton"]["names"] == list(spec.skeleton.names)
    assert np.allclose(info["norm"]["mean"], spec.norm.mean)


def test_committed_runs_give_the_spec_their_bundles_say():
    """The committed runs (checkpoint format motions-tsd/2) give the same CharacterSpec as
    the manifests of the bundles exported from them."""
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.spec import CharacterSpec
    from motions_training.train_character import read_safetensors

    for bundle in sorted((REPO / "models" / "bundles").iterdir()):
        fmt, _, extra, _ = read_safetensors(REPO / "models" / "characters" / bundle.name / "model.safetensors",
                                            ("motions-tsd/2",))
        spec = CharacterSpec.from_dict(extra["spec"])
        m = load_bundle_manifest(bundle)
        assert spec.to_dict() == m.spec.to_dict()


def test_a_legacy_checkpoint_reads_as_the_spec_of_its_bundle():
    """A motions-tsd/1 checkpoint's flat metadata (the horse of 2026-12-17 morning, kept in
    tests/data/legacy with its bundle's manifest) reads through the legacy reader as the
    spec the bundle's manifest holds."""
    from motions_runtime.spec import CharacterSpec, spec_from_legacy_extra

    legacy = Path(__file__).parent / "data" / "legacy"
    extra = json.loads((legacy / "horse-walk-tsd1-extra.json").read_text())
    manifest = json.loads((legacy / "horse-walk-manifest.json").read_text())
    spec = spec_from_legacy_extra(extra)
    assert spec.to_dict() == CharacterSpec.from_manifest(manifest, "horse-walk-manifest.json").to_dict()
    assert CharacterSpec.from_dict(spec.to_dict()).to_dict() == spec.to_dict()


def _cases(rng, frames, shapes):
    return {f"frames_{t}": {k: rng.standard_normal([2 if d == "batch" else t if d == "frames" else d for d in s])
                            .astype(np.float32) for k, s in shapes.items()} for t in frames}


def test_graph_parity(trained):
    from motions_export.parity import check_graph

    manifest, sm, model, spec = trained
    rng = np.random.default_rng(0)
    c = sm.config.dim
    d = spec.dim
    # denoiser
    cases = _cases(rng, (37, 96), {"x_s": ("batch", "frames", d), "f_p": ("batch", c), "mu": ("batch", c),
                                   "sigma": ("batch", c)})
    for case in cases.values():
        case["s"] = np.array([999.0, 10.0], np.float32)
        case["alpha"] = np.array([1.0, 0.5], np.float32)
        case["sigma"] = np.abs(case["sigma"]) + 0.5

    @torch.no_grad()
    def ref(inp):
        t = {k: torch.from_numpy(v) for k, v in inp.items()}
        return {"x0": model.denoise(t["x_s"], t["s"], t["f_p"], t["mu"], t["sigma"], t["alpha"]).numpy()}

    rep = check_graph("denoiser", (BUNDLE / "denoiser.onnx").read_bytes(), ref, cases)
    assert rep["max_abs"] < 1e-3

    # style encoder
    cases = _cases(rng, (37, 96), {"motion": ("batch", "frames", 147)})

    @torch.no_grad()
    def ref_e(inp):
        f_p, _, mu, sigma = sm.encoder(torch.from_numpy(inp["motion"]))
        return {"f_p": f_p.numpy(), "mu": mu.numpy(), "sigma": sigma.numpy(),
                "proj": sm.encoder.project_text(f_p).numpy()}

    rep = check_graph("style_encoder", (BUNDLE / "style_encoder.onnx").read_bytes(), ref_e, cases)
    assert rep["max_abs"] < 1e-3


def test_whole_trajectory_parity(trained):
    from motions_export.parity import trajectory_parity

    manifest, sm, model, spec = trained
    from motions_runtime.style_bank import StyleBank

    with np.load(BUNDLE / "style_bank.npz", allow_pickle=False) as z:
        bank = StyleBank.from_arrays({k: z[k] for k in z.files})
    cond = {"f_p": bank.f_p[:2], "mu": bank.mu[:2], "sigma": bank.sigma[:2], "alpha": np.ones(2, np.float32)}
    t = {k: torch.from_numpy(v) for k, v in cond.items()}

    @torch.no_grad()
    def denoise(x, s):
        return model.denoise(torch.from_numpy(x), torch.from_numpy(s), t["f_p"], t["mu"], t["sigma"], t["alpha"]).numpy()

    rep = trajectory_parity(denoise, (BUNDLE / "denoiser.onnx").read_bytes(), cond,
                            spec.schedule, (2, 60, spec.dim), steps=10)
    assert rep["max_abs"] < 1e-3, rep
