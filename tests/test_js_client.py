"""The second client (clients/js, Node + onnxruntime-node, written from
docs/engine-integration.md) against the Python runtime on the same x_T: style code, DDIM
trajectory and decoded pose agree within 1e-5. Runs when node and clients/js/node_modules
(``npm ci --prefix clients/js --ignore-scripts``) are present."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from conftest import REPO

JS = REPO / "clients" / "js"
BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
TOL = 1e-5


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    if not (JS / "node_modules" / "onnxruntime-node").is_dir():
        pytest.skip("clients/js/node_modules missing (npm ci --prefix clients/js --ignore-scripts)")
    return node


def _python_reference(text: str, x_t: np.ndarray, steps: int):
    from motions_runtime import diffusion as dif
    from motions_runtime.bundle import verify_bundle
    from motions_runtime.features import features_to_motion
    from motions_runtime.onnx_session import Graph
    from motions_runtime.prompt_encoding import Prompt, PromptEncoder

    m = verify_bundle(BUNDLE)
    code = PromptEncoder(m).encode(Prompt.text(text))
    den = Graph.from_manifest_entry(m.path, m.graphs["denoiser"])
    b = x_t.shape[0]
    rep = {k: np.repeat(getattr(code, k)[None], b, axis=0) for k in ("f_p", "mu", "sigma")}
    alpha = np.full((b,), m.sampler_defaults.alpha, np.float32)

    def denoise(x, t):
        return den.run(x_s=x, s=np.full((b,), float(t), np.float32), alpha=alpha, **rep)["x0"]

    x = dif.sample(denoise, m.build_schedule(), x_t.shape, sampler=dif.Sampler(m.sampler_defaults.sampler),
                   steps=steps, eta=0.0,
                   noise=x_t, rng=np.random.default_rng(0), prediction=dif.Prediction(m.prediction))
    sk = m.build_skeleton()
    rest_pos, _ = sk.rest_global()
    feats = m.build_norm().denormalize(x)
    motions = [features_to_motion(feats[i], sk, float(m.fps), float(m.length_unit),
                                  start_xz=(float(rest_pos[0, 0]), float(rest_pos[0, 2]))) for i in range(b)]
    return code, x, motions


def test_js_client_matches_the_python_runtime(tmp_path):
    node = _node()
    text, steps = "an old man walking", 4
    m = json.loads((BUNDLE / "manifest.json").read_text())
    x_t = np.random.default_rng(7).standard_normal((2, 24, m["feature_layout"]["dim"]))  # the runtime's draw, §5.3
    np.save(tmp_path / "x_T.npy", x_t)
    out = tmp_path / "js.json"
    r = subprocess.run([node, str(JS / "sample.mjs"), "--bundle", str(BUNDLE), "--encoders", str(REPO / "encoders"),
                        "--style", text, "--noise", str(tmp_path / "x_T.npy"), "--steps", str(steps), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    js = json.loads(out.read_text())
    code, x, motions = _python_reference(text, x_t, steps)
    for k in ("f_p", "mu", "sigma"):
        np.testing.assert_allclose(np.array(js[k]), getattr(code, k), atol=TOL, rtol=0, err_msg=k)
    np.testing.assert_allclose(np.array(js["z"]), code.z, atol=TOL, rtol=0)
    assert [n for n, _ in js["nearest"]] == [n for n, _ in code.nearest]
    np.testing.assert_allclose(np.array(js["x"]).reshape(x.shape), x, atol=TOL, rtol=0)
    b, f, _ = x.shape
    rot = np.array(js["rotations"]).reshape(b, f, -1, 4)
    root = np.array(js["root"]).reshape(b, f, 3)
    for i, mo in enumerate(motions):
        dots = np.abs(np.sum(rot[i] * mo.local_rot, axis=-1))
        assert np.max(1.0 - dots) < TOL, "rotations differ"
        np.testing.assert_allclose(root[i], mo.root_pos, atol=TOL * max(1.0, float(np.abs(mo.root_pos).max())), rtol=0)


TRICKY = ["an old man walking", "don't [CLS] a$b+c", "Café NAÏVE 東京 walk!!", "x" * 120, "tab\tand\u00a0nbsp",
          "word " * 140]


def test_js_tokenizer_matches_the_runtime_tokenizer():
    from motions_runtime.prompts import Tokenizer

    node = _node()
    tok = REPO / "encoders" / "tokenizer.json"
    r = subprocess.run([node, str(JS / "sample.mjs"), "--tokenize", str(tok), *TRICKY], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    got = [json.loads(line) for line in r.stdout.splitlines()]
    t = Tokenizer.from_file(tok)
    for text, ids in zip(TRICKY, got, strict=True):
        want, mask = t.encode([text])
        assert ids == want[0][mask[0] == 1].tolist(), text


def test_js_client_refuses_a_tampered_bundle(tmp_path):
    node = _node()
    copy = tmp_path / "b"
    shutil.copytree(BUNDLE, copy)
    with open(copy / "denoiser.onnx", "ab") as fh:
        fh.write(b"\0")
    np.save(tmp_path / "x.npy", np.zeros((1, 8, 3)))
    r = subprocess.run([node, str(JS / "sample.mjs"), "--bundle", str(copy), "--encoders", str(REPO / "encoders"),
                        "--style", "sad", "--noise", str(tmp_path / "x.npy"), "--out", str(tmp_path / "o.json")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "denoiser.onnx: sha256 mismatch" in r.stderr
