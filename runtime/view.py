"""``motions-runtime view FILE.glb``: a local page that plays every animation of a file.

``ViewServer(path)`` serves, on 127.0.0.1 and a free port the system picks:

- ``/`` the page (``viewer/index.html`` + ``viewer/viewer.js``): the file's mesh playing one
  clip, a second copy beside it playing another (e.g. the source clip next to a generated
  one), a clip picker for each, play/pause, a time scrubber, speed, a skeleton overlay and a
  camera that follows the character; URL parameters ``a``, ``b``, ``t``, ``paused``,
  ``skeleton``, ``speed`` set the view (for scripted screenshots);
- ``/vendor/three/...`` three.js, shipped with the package (``viewer/vendor/three``,
  MIT), so nothing is fetched from the network;
- ``/model.glb`` the file itself;
- ``POST /log``: the page's own reports (``{"kind": "ready" | "error", "message": ...}``),
  kept in ``ViewServer.reports`` and logged, so a test or a user sees page errors.

Nothing else is served: requests outside these paths get 404.
"""

from __future__ import annotations

import json
import logging
import mimetypes
import os
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

from motions_runtime.errors import FormatError

log = logging.getLogger(__name__)

__all__ = ["ViewServer", "VIEWER_DIR"]

VIEWER_DIR = Path(__file__).resolve().parent / "viewer"
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".glb": "model/gltf-binary",
          ".gltf": "model/gltf+json", ".md": "text/plain; charset=utf-8", "": "text/plain; charset=utf-8"}
_MAX_LOG = 64 * 1024


class LocalServer:
    """What the local page servers share (``ViewServer`` here, ``web.WebServer``): a
    ``ThreadingHTTPServer`` in ``self._httpd`` (the subclass makes it), its URL, serving in a
    background thread (``start``, or ``with``) or in this one (``serve_forever``), ``close``."""

    _httpd: ThreadingHTTPServer
    _thread: threading.Thread | None = None
    thread_name = "motions-server"

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self):
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self._httpd.serve_forever, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until interrupted."""
        self._httpd.serve_forever()

    def close(self) -> None:
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=5)
        self._httpd.server_close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def serve_until_interrupted(server: LocalServer, what: str, open_browser: bool) -> int:
    """The CLI's loop for ``motions-runtime view`` / ``web``: say where ``what`` is served,
    open a browser unless told not to, serve until Ctrl-C, close. Returns 0."""
    import webbrowser

    print(f"serving {what} at {server.url}  (Ctrl-C to stop)", flush=True)
    if open_browser:
        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0


class ViewServer(LocalServer):
    """A page for one glTF file (module docstring). ``with ViewServer(p) as s: s.url``."""

    thread_name = "motions-view"

    def __init__(self, path: str | os.PathLike, host: str = "127.0.0.1", port: int = 0):
        self.path = Path(path)
        if self.path.suffix.lower() != ".glb":
            raise FormatError(self.path, "the viewer shows .glb files")
        if not self.path.is_file():
            raise FormatError(self.path, "file not found")
        self.reports: list[dict] = []
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, fmt, *args):  # requests at debug level, never on stderr
                log.debug("%s " + fmt, self.address_string(), *args)

            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                if self.command != "HEAD":
                    self.wfile.write(body)

            def do_GET(self):  # noqa: N802 (http.server's naming)
                rel = unquote(urlsplit(self.path).path).lstrip("/") or "index.html"
                if rel == "model.glb":
                    f = server.path
                else:
                    f = (VIEWER_DIR / rel).resolve()
                    if VIEWER_DIR not in f.parents or not f.is_file():
                        self._send(404, b"not found", "text/plain")
                        return
                try:
                    body = f.read_bytes()
                except OSError:
                    self._send(404, b"not found", "text/plain")
                    return
                self._send(200, body, _TYPES.get(f.suffix.lower()) or mimetypes.guess_type(f.name)[0]
                           or "application/octet-stream")

            do_HEAD = do_GET

            def do_POST(self):  # noqa: N802
                if urlsplit(self.path).path != "/log":
                    self._send(404, b"not found", "text/plain")
                    return
                n = min(int(self.headers.get("Content-Length") or 0), _MAX_LOG)
                raw = self.rfile.read(n)
                try:
                    msg = json.loads(raw.decode("utf-8"))
                    if not isinstance(msg, dict):
                        raise ValueError("not an object")
                except (UnicodeDecodeError, ValueError):
                    msg = {"kind": "error", "message": f"unreadable report: {raw[:200]!r}"}
                with server._lock:
                    server.reports.append(msg)
                (log.warning if msg.get("kind") == "error" else log.info)("page: %s %s", msg.get("kind"),
                                                                          str(msg.get("message"))[:300])
                self._send(204, b"", "text/plain")

        self._httpd = ThreadingHTTPServer((host, int(port)), Handler)
        self._httpd.daemon_threads = True

    def errors(self) -> list[str]:
        with self._lock:
            return [str(r.get("message")) for r in self.reports if r.get("kind") == "error"]

