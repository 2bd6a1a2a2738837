"""The shipped prompt encoders are fixed artefacts: their id depends only on the committed
files, every default bundle names that id, and each bundle's style bank was computed by the
very text graph the runtime runs (torch-free)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from motions_runtime import bundle as B
from motions_runtime.prompt_encoding import TextEncoder

#: the id of the committed encoders/ (changes only when the encoder files change; then
#: every bundle is re-banked with `motions-export rebank models/bundles/*`)
SHIPPED_ID = "58ac65446b8af0356d6934937759acbb23a8ccfdc62aa65a2319f41d2219009b"
BUNDLES = sorted(p for p in (REPO / "models" / "bundles").iterdir() if (p / "manifest.json").is_file())


def test_id_is_fixed_by_the_files(encoders_dir, tmp_path):
    enc = B.load_encoders_manifest(encoders_dir)
    assert enc.sha256 == SHIPPED_ID
    raw = json.loads((encoders_dir / "manifest.json").read_text())
    # what a machine measures or who built it does not enter the id ...
    raw["parity"], raw["created_by"] = {"text_encoder": {"min_cosine": 0.5}}, "motions-export 9.9 (other versions)"
    assert B.encoders_identity(raw) == SHIPPED_ID
    # ... a file's bytes do
    raw["files"]["tokenizer.json"] = "0" * 64
    assert B.encoders_identity(raw) != SHIPPED_ID


def test_id_does_not_depend_on_installed_package_versions(encoders_dir):
    """The id is computed from the manifest alone: in a subprocess where every package's
    reported version is changed, it is the same."""
    code = ("import importlib.metadata as md\n"
            "md.version = lambda name: '999.0'\n"
            "from motions_runtime import bundle as B\n"
            f"print(B.load_encoders_manifest({str(encoders_dir)!r}).sha256)\n")
    out = subprocess.run([sys.executable, str(Path(__file__).with_name("torchless.py")), "-c", code],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == SHIPPED_ID


@pytest.mark.parametrize("bundle", BUNDLES, ids=[p.name for p in BUNDLES])
def test_default_bundles_name_the_shipped_encoders_and_bank_with_them(bundle, encoders_dir):
    from motions_export.rebank import LABEL_ATOL, label_vectors, load_bank

    m = B.verify_bundle(bundle)
    assert m.encoders["sha256"] == SHIPPED_ID
    assert B.find_encoders(m.encoders["sha256"]).path.resolve() == encoders_dir.resolve()
    bank = load_bank(m.file(m.style_bank["file"]))
    phrases = m.style_bank["phrases"]
    assert set(bank.styles) <= set(phrases) and all(phrases[s] for s in bank.styles)
    vec = label_vectors(TextEncoder.from_encoders(B.load_encoders_manifest(encoders_dir), threads=1), phrases)
    # the int8 graph's kernels differ by CPU: equal within LABEL_ATOL, and the same nearest phrase
    here = np.stack([vec[s] for s in bank.styles])
    np.testing.assert_allclose(bank.label, here, atol=LABEL_ATOL, rtol=0)
    assert np.min(np.sum(bank.label * here, axis=1)) > 0.999


def test_rebank_repoints_a_bundle_and_is_idempotent(tmp_path, encoders_dir):
    from motions_export.cli import main

    copy = tmp_path / "b"
    shutil.copytree(BUNDLES[0], copy)
    before = {f: B.sha256_file(copy / f) for f in ("style_bank.npz", "denoiser.onnx")}
    assert main(["rebank", str(copy)]) == 0
    assert {f: B.sha256_file(copy / f) for f in before} == before  # already banked with these encoders
    # a bundle pointing at other encoders (an older build) is repointed and re-banked
    raw = json.loads((copy / "manifest.json").read_text())
    raw["encoders"]["sha256"] = "2325f5e1" + "0" * 56
    (copy / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(B.BundleError, match="no encoders directory with id 2325f5e1"):
        B.find_encoders(raw["encoders"]["sha256"])
    assert main(["rebank", str(copy), "--encoders", str(encoders_dir)]) == 0
    m = B.verify_bundle(copy)
    assert m.encoders["sha256"] == SHIPPED_ID and B.sha256_file(copy / "style_bank.npz") == before["style_bank.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]  # no temp dir left
