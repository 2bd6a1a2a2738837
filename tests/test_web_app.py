"""``motions-runtime web``: the site it serves and builds, its one-line errors, and the page in
headless Chromium against the Python runtime (same x_T, no foot planting): the clips the page
writes match the runtime's ``stylize`` within 1e-4 with the text encoder run as its graph says,
and ``motions-runtime stylize --noise-in X --no-plant-feet`` (ORT's ALL level) within 1e-3; the
downloaded .glb passes the Khronos validator. The browser test runs when Chromium and
clients/web/node_modules (``npm ci --prefix clients/web --ignore-scripts``) are present."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import urllib.error
import urllib.request

import numpy as np
import pytest

import gltf_validator
from conftest import REPO
from motions_runtime import web
from motions_runtime.cli import main
from motions_runtime.formats.gltf import read_gltf
from motions_runtime.onnx_session import Optimization
from motions_runtime.prompt_encoding import Prompt
from motions_runtime.stylize import stylize, write_outputs

WEB = REPO / "clients" / "web"
WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
PROMPT = "an old man walking"
TOL = 1e-4      # the page vs the Python runtime with the text encoder's graph as written (measured 1.9e-6)
CLI_TOL = 1e-3  # vs `stylize` at ORT's ALL level, whose int8-activation text encoder moves z by 3.5e-3 (2.3e-4)


def _need_npm() -> None:
    if not (WEB / "node_modules" / "onnxruntime-web").is_dir():
        pytest.skip(f"clients/web/node_modules missing ({web.NPM_INSTALL})")


def _get(url: str) -> tuple[int, bytes, str]:
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status, r.read(), r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        return e.code, b"", ""


def test_the_site_is_the_page_its_code_and_one_character_under_60_mb():
    _need_npm()
    files = web.site_files()
    for url in ("index.html", "app.js", "lib/tokenizer.mjs", "lib/glb.mjs", "vendor/three/build/three.module.js",
                "vendor/ort/ort-wasm-simd-threaded.wasm", "encoders/text_encoder.onnx",
                "bundles/wuson-walk/denoiser.onnx", "characters/wuson/Testwuson.glb"):
        assert files[url].is_file(), url
    assert files["characters/wuson/Testwuson.glb"].read_bytes() == WUSON.read_bytes()
    assert not any(u.endswith(("style_encoder.onnx", "image_encoder.onnx")) for u in files)  # the page needs neither
    assert 20e6 < web.site_size(files) <= 60e6
    html = (WEB / "index.html").read_text()
    assert "http://" not in html and "https://" not in html  # nothing from the network


def test_server_serves_the_site_files_only():
    _need_npm()
    with web.WebServer() as s:
        code, body, ctype = _get(s.url)
        assert code == 200 and b"app.js" in body and ctype.startswith("text/html")
        code, body, ctype = _get(s.url + "lib/sampler.mjs")
        assert code == 200 and ctype.startswith("text/javascript") and body == (REPO / "clients/js/lib/sampler.mjs").read_bytes()
        code, body, ctype = _get(s.url + "vendor/ort/ort-wasm-simd-threaded.wasm")
        assert code == 200 and ctype == "application/wasm" and body[:4] == b"\0asm"
        for bad in ("../runtime/cli.py", "%2e%2e/pyproject.toml", "bundles/wuson-walk/style_encoder.onnx",
                    "vendor/ort/ort.all.min.mjs", "drive.mjs"):
            assert _get(s.url + bad)[0] == 404, bad


def test_build_copies_the_site_and_refuses_a_full_folder(tmp_path, capsys):
    _need_npm()
    assert main(["web", "--build", str(tmp_path / "site")]) == 0
    files = web.site_files()
    got = sorted(p.relative_to(tmp_path / "site").as_posix() for p in (tmp_path / "site").rglob("*") if p.is_file())
    assert got == sorted(files)
    assert (tmp_path / "site" / "encoders" / "tokenizer.json").read_bytes() == files["encoders/tokenizer.json"].read_bytes()
    assert "MB downloaded for one character" in capsys.readouterr().out
    assert main(["web", "--build", str(tmp_path / "site")]) == 2
    err = capsys.readouterr().err
    assert "exists and is not an empty folder" in err and err.count("\n") == 1
    assert [p.name for p in tmp_path.iterdir()] == ["site"]  # no temporary folder left


def test_one_line_errors_for_a_port_in_use_and_a_missing_npm_install(capsys, monkeypatch):
    _need_npm()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["web", "--no-browser", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}: the port is in use" in err and err.count("\n") == 1
    monkeypatch.setattr(web, "ORT_FILES", (*web.ORT_FILES, "ort-wasm-missing.wasm"))
    assert main(["web", "--no-browser", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "ort-wasm-missing.wasm missing" in err and web.NPM_INSTALL in err and err.count("\n") == 1


def _browser_tools() -> tuple[str, str]:
    node = shutil.which("node")
    chromium = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
    if node is None or chromium is None:
        pytest.skip("node or Chromium is not installed (Debian: apt-get install chromium nodejs); the page was not "
                    "tested in a browser")
    _need_npm()
    if not (WEB / "node_modules" / "playwright-core").is_dir():
        pytest.skip(f"clients/web/node_modules/playwright-core missing ({web.NPM_INSTALL})")
    return node, chromium


def test_page_stylizes_the_wuson_as_the_python_runtime_does(tmp_path):
    node, chromium = _browser_tools()
    m = json.loads((REPO / "models/bundles/wuson-walk/manifest.json").read_text())
    x_t = np.random.default_rng(3).standard_normal((2, 40, m["feature_layout"]["dim"]))
    np.save(tmp_path / "x_T.npy", x_t)
    server = subprocess.Popen([sys.executable, "-m", "motions_runtime.cli", "web", "--no-browser", "--port", "0"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = server.stdout.readline()
        assert "serving the web app at http://127.0.0.1:" in line, line + server.stderr.read()
        url = line.split(" at ")[1].split()[0]
        r = subprocess.run([node, str(WEB / "drive.mjs"), "--url", url, "--prompt", PROMPT, "--noise",
                            str(tmp_path / "x_T.npy"), "--out", str(tmp_path / "page.glb"), "--chromium", chromium],
                           capture_output=True, text=True, timeout=600)
    finally:
        server.terminate()
        server.wait(timeout=10)
    assert r.returncode == 0, r.stdout + r.stderr
    page = json.loads(r.stdout)
    assert page["errors"] == [] and page["result"]["shape"] == [2, 40, m["feature_layout"]["dim"]]
    # the CLI, and the same pipeline with the text encoder's graph run as written (fp32 MatMuls after
    # DequantizeLinear): ORT's ALL level on x86 fuses them into MatMulNBits with int8 activations
    # (accuracy_level 4), z moves by 3.5e-3; WASM has no such kernel and computes the graph as written
    assert main(["stylize", str(WUSON), "--style", PROMPT, "--noise-in", str(tmp_path / "x_T.npy"), "--no-plant-feet",
                 "-o", str(tmp_path / "cli.glb")]) == 0
    motions = stylize(WUSON, None, Prompt.text(PROMPT), noise=x_t, frames=40, variations=2, plant_feet=False,
                      optimization=Optimization.BASIC)
    write_outputs(WUSON, motions, tmp_path / "py.glb", name="stylized_an_old_man_walking")
    # sampled at the bundle's rate: the written keys themselves
    js, py, cli, src = (read_gltf(p, fps=float(m["fps"]))
                        for p in (tmp_path / "page.glb", tmp_path / "py.glb", tmp_path / "cli.glb", WUSON))
    new = ["stylized_an_old_man_walking_0", "stylized_an_old_man_walking_1"]
    assert page["result"]["names"] == new
    assert sorted(js.animations) == sorted(py.animations) == sorted([*src.animations, *new])
    assert js.skeleton.names == src.skeleton.names and js.mesh_vertex_count == src.mesh_vertex_count
    for n in src.animations:  # the character's own clips are kept
        np.testing.assert_array_equal(js.animations[n].local_rot, src.animations[n].local_rot)
    for ref, tol in ((py, TOL), (cli, CLI_TOL)):
        for n in new:
            a, b = js.animations[n], ref.animations[n]
            assert a.num_frames == b.num_frames == 40 and a.fps == b.fps
            sign = np.where(np.sum(a.local_rot * b.local_rot, axis=-1, keepdims=True) < 0, -1.0, 1.0)
            assert np.max(np.abs(a.local_rot * sign - b.local_rot)) < tol, n
            scale = max(1.0, float(np.abs(b.root_pos).max()))
            np.testing.assert_allclose(a.root_pos, b.root_pos, atol=tol * scale, rtol=0, err_msg=n)
    assert not np.allclose(js.animations[new[0]].local_rot, js.animations[new[1]].local_rot, atol=1e-3)
    why = gltf_validator.available()
    if why is not None:
        pytest.skip(f"the page's clips match the Python runtime's; the .glb was not validated: {why}")
    rep = gltf_validator.validate(tmp_path / "page.glb")
    assert rep["numErrors"] == 0, rep["messages"][:5]
