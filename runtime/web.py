"""``motions-runtime web``: the browser app that stylizes a character in the page.

The page (``clients/web``: ``index.html``, ``app.js``) runs the tokenizer, the text encoder,
the style-bank lookup, the sampler, the feature decoding and the glTF writer in the browser
(onnxruntime-web, WASM; ``clients/js/lib`` holds the code it shares with the node client).
This module only lists and serves its static files; it computes nothing.

The site is a fixed set of files (:func:`site_files`), by URL path:

=====================  ========================================================================
``/``                  ``clients/web``: ``index.html``, ``app.js``, ``sha256.mjs``, ``characters.json``
``/lib/``              ``clients/js/lib/*.mjs``
``/vendor/three/``     ``runtime/viewer/vendor/three`` (three.js, MIT, as ``motions-runtime view``)
``/vendor/ort/``       ``ort.wasm.min.mjs``, ``ort-wasm-simd-threaded.mjs`` / ``.wasm`` from
                       ``clients/web/node_modules/onnxruntime-web/dist`` (``npm ci --prefix
                       clients/web --ignore-scripts``)
``/encoders/``         the encoders' ``manifest.json``, ``tokenizer.json``, ``text_encoder.onnx``
``/bundles/NAME/``     each character's bundle: ``manifest.json``, its style bank and denoiser
``/characters/...``    each character's ``.glb`` (``characters.json`` names them)
=====================  ========================================================================

``WebServer`` serves exactly those files on 127.0.0.1 (anything else: 404); ``build_site``
copies them into a folder that any static host serves as it is. The page needs no server of
its own: it fetches those paths relative to itself.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import shutil
import tempfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

from motions_runtime import paths
from motions_runtime.errors import MotionsError, read_json_file
from motions_runtime.view import VIEWER_DIR, LocalServer, serve_until_interrupted

log = logging.getLogger(__name__)

__all__ = ["NPM_INSTALL", "WebError", "WebServer", "build_site", "check_port", "command", "site_files", "site_size", "web_dir"]

NPM_INSTALL = "npm ci --prefix clients/web --ignore-scripts"
#: the page's own files in clients/web
PAGE_FILES = ("index.html", "app.js", "sha256.mjs", "characters.json")
#: what the page loads of onnxruntime-web (the single-threaded WASM build; clients/web/package.json pins it)
ORT_FILES = ("ort.wasm.min.mjs", "ort-wasm-simd-threaded.mjs", "ort-wasm-simd-threaded.wasm")
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".mjs": "text/javascript; charset=utf-8", ".json": "application/json", ".wasm": "application/wasm",
          ".glb": "model/gltf-binary", ".md": "text/plain; charset=utf-8"}


class WebError(MotionsError):
    """The web app cannot be served or built (its files, the npm install, the port, the output folder)."""


def web_dir() -> Path:
    """``clients/web`` of the source checkout; ``WebError`` when this runtime is not a checkout
    (the page is not part of the wheel)."""
    root = paths.checkout_root()
    d = root / "clients" / "web" if root is not None else None
    if d is None or not (d / "index.html").is_file():
        raise WebError("the web app (clients/web) ships with the source checkout only, not the installed package: "
                       "run `motions-runtime web` from a checkout (git clone, pip install -e .)")
    return d


def _bundle_dir(name: str, where: Path) -> Path:
    for d in paths.bundle_dirs():
        for cand in (d / name, d):
            if cand.name == name and (cand / "manifest.json").is_file():
                return cand
    raise WebError(f"{where}: bundle {name!r} not found (searched {', '.join(map(str, paths.bundle_dirs()))})")


def _listed(dir_: Path, manifest: dict, rel: str, where: Path) -> Path:
    if rel not in manifest.get("files", {}) or rel.startswith("/") or ".." in rel.split("/"):
        raise WebError(f"{dir_ / 'manifest.json'}: {rel!r} is not a listed file ({where})")
    return dir_ / rel


def site_files() -> dict[str, Path]:
    """Every file of the site: URL path (relative, ``/`` separated) → the file here.

    Raises:
        WebError: not a checkout, onnxruntime-web not installed (names ``NPM_INSTALL``), or a
            file ``characters.json`` or a manifest names is missing.
    """
    web = web_dir()
    out: dict[str, Path] = {name: web / name for name in PAGE_FILES}
    lib = web.parent / "js" / "lib"
    out.update({f"lib/{p.name}": p for p in sorted(lib.glob("*.mjs"))})
    three = VIEWER_DIR / "vendor" / "three"
    out.update({f"vendor/three/{p.relative_to(three).as_posix()}": p for p in sorted(three.rglob("*")) if p.is_file()})
    ort = web / "node_modules" / "onnxruntime-web" / "dist"
    missing = [n for n in ORT_FILES if not (ort / n).is_file()]
    if missing:
        raise WebError(f"{ort}: {', '.join(missing)} missing: onnxruntime-web is not installed; run `{NPM_INSTALL}`")
    out.update({f"vendor/ort/{n}": ort / n for n in ORT_FILES})
    catalog_path = web / "characters.json"
    catalog = read_json_file(catalog_path, "character list")
    enc_dirs = paths.encoders_dirs()
    if not enc_dirs:
        raise WebError(f"{catalog_path}: no encoders directory found (${paths.ENCODERS_ENV} or the shipped encoders/)")
    enc = enc_dirs[0]
    em = read_json_file(enc / "manifest.json", "encoders manifest")
    prefix = catalog["encoders"]
    out[f"{prefix}/manifest.json"] = enc / "manifest.json"
    for rel in (em["text"]["tokenizer"], em["text"]["file"]):
        out[f"{prefix}/{rel}"] = _listed(enc, em, rel, catalog_path)
    data = paths.data_dir()
    for ch in catalog["characters"]:
        glb = data.joinpath(*ch["glb"].split("/"))  # "characters/..." → <data>/characters/...
        if not ch["glb"].startswith("characters/") or not glb.is_file():
            raise WebError(f"{catalog_path}: character file {ch['glb']!r} not found ({glb})")
        out[ch["glb"]] = glb
        name = ch["bundle"].split("/", 1)[1]
        b = _bundle_dir(name, catalog_path)
        bm = read_json_file(b / "manifest.json", "bundle manifest")
        out[f"{ch['bundle']}/manifest.json"] = b / "manifest.json"
        for rel in (bm["style_bank"]["file"], bm["graphs"]["denoiser"]["file"]):
            out[f"{ch['bundle']}/{rel}"] = _listed(b, bm, rel, catalog_path)
    return out


def site_size(files: dict[str, Path], character: str | None = None) -> int:
    """Bytes the page downloads for one character (``characters.json`` ``name``; default the
    first): every file but the other characters' ``.glb`` and bundle files."""
    catalog = json.loads(files["characters.json"].read_text(encoding="utf-8"))["characters"]
    one = next((c for c in catalog if c["name"] == character), catalog[0]) if character else catalog[0]
    others = [c for c in catalog if c is not one]
    skip = {c["glb"] for c in others}
    own = (one["bundle"] + "/", )
    drop = tuple(c["bundle"] + "/" for c in others if not c["bundle"].startswith(own))
    return sum(p.stat().st_size for u, p in files.items() if u not in skip and not u.startswith(drop))


def build_site(out_dir: str | os.PathLike) -> tuple[Path, dict[str, Path]]:
    """Copy the site (:func:`site_files`) into ``out_dir`` (a new or empty folder), written
    into a temporary folder beside it and renamed, so that a failed build leaves nothing.

    Returns:
        the folder and the files copied (URL path → source).
    """
    out = Path(out_dir)
    files = site_files()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise WebError(f"{out}: exists and is not an empty folder")
    if not out.parent.is_dir():
        raise WebError(f"{out}: its folder {out.parent} does not exist")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for rel, src in files.items():
            dst = tmp.joinpath(*rel.split("/"))
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise WebError(f"{out}: cannot write the site: {e.strerror or e}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out, files


class WebServer(LocalServer):
    """The site (module docstring) on ``host``:``port`` (0: a free port the system picks).
    ``with WebServer() as s: s.url``."""

    thread_name = "motions-web"

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        files = site_files()
        self.files = files

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, fmt, *args):  # requests at debug level, never on stderr
                log.debug("%s " + fmt, self.address_string(), *args)

            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                if self.command != "HEAD":
                    self.wfile.write(body)

            def do_GET(self):  # noqa: N802 (http.server's naming)
                rel = unquote(urlsplit(self.path).path).lstrip("/") or "index.html"
                f = files.get(rel)
                try:
                    body = f.read_bytes() if f is not None else None
                except OSError:
                    body = None
                if body is None:
                    self._send(404, b"not found", "text/plain")
                    return
                self._send(200, body, _TYPES.get(f.suffix.lower(), "application/octet-stream"))

            do_HEAD = do_GET

        port = check_port(port)
        try:
            self._httpd = ThreadingHTTPServer((host, port), Handler)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise WebError(f"{host}:{port}: the port is in use (pick another with --port, or --port 0 for a "
                               f"free one)") from None
            raise WebError(f"{host}:{port}: cannot serve: {e.strerror or e}") from None
        self._httpd.daemon_threads = True



def command(args) -> int:
    """``motions-runtime web``'s handler (``runtime/cli.py`` parses, this prints): serve the site
    (``--port``, a browser opened unless ``--no-browser``) or, with ``--build DIR``, copy it."""
    if args.build is not None:
        out, files = build_site(args.build)
        print(f"wrote {out}: {len(files)} files, {site_size(files) / 1e6:.1f} MB downloaded for one character; "
              f"copy the folder to any static host")
        return 0
    return serve_until_interrupted(WebServer(port=args.port), "the web app", not args.no_browser)


def check_port(port: int, where: str = "--port") -> int:
    """``port`` as an int in 0..65535; ``WebError`` naming ``where`` otherwise."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise WebError(f"{where} must be 0 to 65535, got {port!r}")
    return port

