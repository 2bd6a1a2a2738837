"""``motions-runtime view``: the local server, and the page in headless Chromium."""

from __future__ import annotations

import json
import shutil
import subprocess
import urllib.error
import urllib.request

import numpy as np
import pytest

from conftest import REPO
from motions_runtime.errors import FormatError
from motions_runtime.view import VIEWER_DIR, ViewServer

WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"


def _get(url: str) -> tuple[int, bytes, str]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read(), r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        return e.code, b"", ""


def test_server_serves_the_page_three_and_the_model_only():
    with ViewServer(WUSON) as s:
        assert s.url.startswith("http://127.0.0.1:") and not s.url.endswith(":0/")
        code, body, ctype = _get(s.url)
        assert code == 200 and b"importmap" in body and ctype.startswith("text/html")
        code, body, ctype = _get(s.url + "vendor/three/build/three.module.js")
        assert code == 200 and "javascript" in ctype and len(body) > 100_000
        code, body, _ = _get(s.url + "model.glb")
        assert code == 200 and body == WUSON.read_bytes()
        for bad in ("../runtime/cli.py", "%2e%2e/%2e%2e/pyproject.toml", "nope.js"):
            assert _get(s.url + bad)[0] == 404
        req = urllib.request.Request(s.url + "log", data=json.dumps({"kind": "error", "message": "boom"}).encode(),
                                     method="POST")
        urllib.request.urlopen(req, timeout=10).close()
        assert s.errors() == ["boom"]


def test_three_is_vendored_with_its_license():
    lic = (VIEWER_DIR / "vendor" / "three" / "LICENSE").read_text()
    assert "MIT" in lic and "three.js authors" in lic
    html = (VIEWER_DIR / "index.html").read_text()
    assert "http://" not in html and "https://" not in html  # nothing from the network


def test_viewer_rejects_other_files(tmp_path):
    with pytest.raises(FormatError):
        ViewServer(tmp_path / "missing.glb")
    with pytest.raises(FormatError):
        ViewServer(REPO / "pyproject.toml")


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def _screenshot(browser: str, url: str, out) -> None:
    cmd = [browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
           "--use-angle=swiftshader", "--hide-scrollbars", "--no-first-run", "--window-size=480,320",
           "--virtual-time-budget=15000", f"--screenshot={out}", url]
    subprocess.run(cmd, capture_output=True, timeout=120, check=False)
    assert out.is_file(), f"chromium wrote no screenshot: {' '.join(cmd)}"


def test_page_in_headless_chromium(tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install chromium); the viewer page was not tested "
                    "in a browser")
    from PIL import Image

    shots = []
    with ViewServer(WUSON) as s:
        for clip in ("Wuson_Walk", "Wuson_Run"):
            out = tmp_path / f"{clip}.png"
            _screenshot(browser, f"{s.url}?a={clip}&t=0.4&paused=1", out)
            shots.append(np.asarray(Image.open(out).convert("RGB"), np.float64))
        kinds = [r.get("kind") for r in s.reports]
        assert s.errors() == [], s.errors()
        assert kinds.count("ready") == 2, s.reports
    a, b = shots
    assert a.shape == b.shape
    assert a.std() > 5  # something was drawn
    assert np.abs(a - b).mean() > 0.5  # two clips, two pictures
