"""motions_runtime.bundle (torch-free): manifests, sha256 verification, encoders lookup,
on small generated directories (the exported bundles themselves: tests/test_export.py)."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO
from motions_runtime import bundle as B
from motions_runtime.errors import FormatError, MotionsError

# The contract (DESIGN §8, docs/architecture.md "The bundle"), written out here so that a drift of
# B.BUNDLE_KEYS from the contract fails a test.
CONTRACT_KEYS = {
    "format_version", "kind", "name", "character", "skeleton", "fps", "length_unit", "feature_layout", "norm",
    "style_norm", "schedule", "prediction", "sampler_defaults", "style_bank", "graphs", "configs", "encoders",
    "body_parts", "files", "parity", "created_by",
}
ENCODER_KEYS = {"format_version", "kind", "text", "image", "class_text_embeddings", "conse_k", "files", "parity",
                "created_by"}
BUNDLE_FILES = ("style_encoder.onnx", "canonical_decoder.onnx", "denoiser.onnx", "style_bank.npz")
ENCODER_FILES = ("text_encoder.onnx", "tokenizer.json", "image_encoder.onnx", "class_text_emb.npy")


def _graph(name: str) -> dict:
    return {"file": f"{name}.onnx", "inputs": [{"name": "x", "dtype": "float32", "shape": ["batch", "frames", 3]}],
            "outputs": [{"name": "y", "dtype": "float32", "shape": ["batch", "frames", 3]}], "opset": 18,
            "ir_version": 8}


def make_bundle(d: Path, **override) -> dict:
    """A structurally valid bundle whose files are a few bytes each."""
    from motions_runtime.canonical import canonical_skeleton
    from motions_runtime.diffusion import cosine_schedule
    from motions_runtime.features import FeatureLayout

    d.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(BUNDLE_FILES):
        (d / f).write_bytes(bytes([i]) * 64)
    sk = canonical_skeleton()
    m = {
        "format_version": 1, "kind": "motions-character-bundle", "name": "test", "created_by": "test",
        "character": {"source_file": "x.glb", "animation": None, "source_frames": 40},
        "skeleton": sk.to_dict(), "fps": 30.0, "length_unit": 1.0,
        "feature_layout": FeatureLayout(sk.num_joints).to_dict(),
        "norm": {"mean": [0.0] * 147, "std": [1.0] * 147}, "style_norm": {"mean": [0.5] * 147, "std": [2.0] * 147},
        "schedule": cosine_schedule(1000).to_dict(), "prediction": "x0",
        "sampler_defaults": {"sampler": "ddim", "steps": 50, "eta": 0.0, "alpha": 1.0, "guidance": 1.0},
        "style_bank": {"file": "style_bank.npz", "k": 8, "temperature": 0.05},
        "graphs": {g: _graph(g) for g in B.GRAPH_NAMES}, "configs": {"tsd": {}, "style_model": {}},
        "encoders": {"sha256": "0" * 64, "text_dim": 384}, "body_parts": {"torso": ["pelvis"]},
        "files": {f: hashlib.sha256((d / f).read_bytes()).hexdigest() for f in BUNDLE_FILES}, "parity": {},
    }
    m.update(override)
    (d / "manifest.json").write_text(json.dumps(m))
    return m


def make_encoders(d: Path) -> str:
    d.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(ENCODER_FILES):
        (d / f).write_bytes(bytes([10 + i]) * 32)
    m = {"format_version": 1, "kind": "motions-encoders",
         "text": {"file": "text_encoder.onnx", "tokenizer": "tokenizer.json",
                  "inputs": ["input_ids", "attention_mask"], "output": "text_embedding"},
         "image": {"file": "image_encoder.onnx", "input": "image", "output": "class_probs"},
         "class_text_embeddings": {"file": "class_text_emb.npy"}, "conse_k": 10,
         "files": {f: B.sha256_file(d / f) for f in ENCODER_FILES}, "parity": {}, "created_by": "test"}
    (d / "manifest.json").write_text(json.dumps(m))
    return B.encoders_identity(json.loads((d / "manifest.json").read_text()))


def test_contract_keys_and_error_type():
    assert set(B.BUNDLE_KEYS) == CONTRACT_KEYS and len(B.BUNDLE_KEYS) == len(CONTRACT_KEYS)
    assert set(B.ENCODERS_KEYS) == ENCODER_KEYS
    assert issubclass(B.BundleError, FormatError) and issubclass(B.BundleError, MotionsError)


def test_sha256_file_matches_hashlib(tmp_path):
    p = tmp_path / "a.bin"
    p.write_bytes(b"motions" * 100_000)  # several read chunks
    assert B.sha256_file(p) == hashlib.sha256(p.read_bytes()).hexdigest()
    with pytest.raises(B.BundleError, match="cannot read"):
        B.sha256_file(tmp_path / "absent")


def test_valid_bundle_loads_and_verifies(tmp_path):
    written = make_bundle(tmp_path / "b")
    m = B.verify_bundle(tmp_path / "b")
    assert isinstance(m, B.Manifest)
    assert m.to_dict() == written
    assert m.path == tmp_path / "b" and m.sha256 == B.sha256_file(tmp_path / "b" / "manifest.json")
    assert B.load_manifest(tmp_path / "b" / "manifest.json").to_dict() == written  # dir or file
    assert m.graph_path("denoiser") == tmp_path / "b" / "denoiser.onnx"
    assert m.build_skeleton().names[0] == "pelvis"
    assert m.build_layout().dim == 147
    assert m.build_style_norm().mean[0] == 0.5
    assert m.build_schedule().num_steps == 1000
    with pytest.raises(AttributeError):
        m.name = "other"  # frozen


def test_tampered_byte_is_a_sha256_mismatch_naming_the_file(tmp_path):
    make_bundle(tmp_path / "b")
    p = tmp_path / "b" / "denoiser.onnx"
    data = bytearray(p.read_bytes())
    data[10] ^= 1
    p.write_bytes(bytes(data))
    B.load_bundle_manifest(tmp_path / "b")  # the manifest itself still parses
    with pytest.raises(B.BundleError, match=r"denoiser\.onnx: sha256 mismatch") as e:
        B.verify_bundle(tmp_path / "b")
    assert e.value.path == str(p)


@pytest.mark.parametrize("case, pattern", [
    ("missing_file", r"style_bank\.npz: missing"),
    ("unlisted_onnx", r"extra\.onnx: not listed in manifest\.json"),
    ("unlisted_nested_onnx", r"sub/x\.onnx: not listed"),
])
def test_file_problems(tmp_path, case, pattern):
    d = tmp_path / "b"
    make_bundle(d)
    if case == "missing_file":
        (d / "style_bank.npz").unlink()
    elif case == "unlisted_onnx":
        (d / "extra.onnx").write_bytes(b"graph")
    else:
        (d / "sub").mkdir()
        (d / "sub" / "x.onnx").write_bytes(b"graph")
    with pytest.raises(B.BundleError, match=pattern):
        B.verify_bundle(d)


@pytest.mark.parametrize("override, pattern", [
    ({"format_version": 2}, "unsupported format_version 2"),
    ({"kind": "motions-encoders"}, "kind must be 'motions-character-bundle'"),
    ({"graphs": {"denoiser": _graph("denoiser")}}, r"graphs: missing \['style_encoder', 'canonical_decoder'\]"),
    ({"style_bank": {"file": "bank.npz", "k": 8, "temperature": 0.05}}, "style_bank: file 'bank.npz' is not listed"),
    ({"graphs": []}, "graphs must be a JSON object, got list"),
])
def test_bad_manifest_fields(tmp_path, override, pattern):
    make_bundle(tmp_path / "b", **override)
    with pytest.raises(B.BundleError, match=pattern):
        B.load_bundle_manifest(tmp_path / "b")


def test_missing_key_unsafe_path_and_bad_json(tmp_path):
    d = tmp_path / "b"
    m = make_bundle(d)
    del m["parity"]
    (d / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(B.BundleError, match=r"manifest\.json: missing keys \['parity'\]"):
        B.load_bundle_manifest(d)

    make_bundle(d)
    files = dict(B.load_bundle_manifest(d).files) | {"../escape.onnx": "0" * 64}
    with pytest.raises(B.BundleError, match="not a relative path inside"):
        B.verify_files(d, files)

    (d / "manifest.json").write_text("{not json")
    with pytest.raises(B.BundleError, match="not valid JSON"):
        B.load_bundle_manifest(d)
    with pytest.raises(B.BundleError, match="missing"):
        B.load_bundle_manifest(tmp_path / "nothing_here")


def test_encoders_manifest_and_lookup_by_sha256(tmp_path, monkeypatch):
    sha = make_encoders(tmp_path / "enc")
    other = make_encoders(tmp_path / "other")
    (tmp_path / "other" / "tokenizer.json").write_bytes(b"changed")
    e = B.load_encoders_manifest(tmp_path / "enc")
    assert e.sha256 == sha and e.conse_k == 10
    assert e.text_encoder == tmp_path / "enc" / "text_encoder.onnx" and e.class_text_emb.name == "class_text_emb.npy"
    assert B.find_encoders(sha, [tmp_path / "nowhere", tmp_path / "enc"]).path == tmp_path / "enc"
    with pytest.raises(B.BundleError, match="ship with the package"):
        B.find_encoders("f" * 64, [tmp_path / "enc", tmp_path / "nowhere"])
    with pytest.raises(B.BundleError, match=r"tokenizer\.json: sha256 mismatch"):
        B.find_encoders(other, [tmp_path / "other"])  # found by digest, but its files are tampered
    # the id ignores measured parity errors: a rebuild elsewhere is the same build
    m = json.loads((tmp_path / "enc" / "manifest.json").read_text())
    m["parity"] = {"text_encoder": {"max_abs": 1e-7}}
    m["created_by"] = "another machine"
    assert B.encoders_identity(m) == sha
    m["conse_k"] = 5
    assert B.encoders_identity(m) != sha
    monkeypatch.setenv("MOTIONS_ENCODERS", str(tmp_path / "enc"))
    assert B.default_encoders_dirs()[0] == tmp_path / "enc"
    assert B.find_encoders(sha).path == tmp_path / "enc"


def test_module_is_torch_free():
    code = ("import sys, motions_runtime.bundle as b\n"
            "assert 'torch' not in sys.modules and 'onnx' not in sys.modules\n")
    r = subprocess.run([sys.executable, str(Path(__file__).with_name("torchless.py")), "-c", code],
                       capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 0, r.stderr
