"""The live view's local web server: the stdlib's ``ThreadingHTTPServer`` on 127.0.0.1 only.

Routes
------
``/``                 the page (``static/index.html``), ``/live.js``, ``/live.css``
``/api/meta``         channels, units, display window (JSON)
``/api/data?since=K`` envelope buckets from bucket ``K`` on plus the window's impacts, revolutions,
                      gaps, warnings and statistics (JSON; :meth:`LiveSource.snapshot`)

The page polls ``/api/data`` a few times a second with the last bucket it has, so each answer
carries only the new buckets. Requests whose ``Host`` is not this loopback address are refused
(a web page elsewhere cannot read the rig through DNS rebinding).
"""
from __future__ import annotations

import json
import threading
import urllib.parse
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

from labrig.errors import UsageError
from labrig.live.source import LiveSource

__all__ = ["LiveServer", "HOST"]

HOST = "127.0.0.1"
_STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
           "/index.html": ("index.html", "text/html; charset=utf-8"),
           "/live.js": ("live.js", "text/javascript; charset=utf-8"),
           "/live.css": ("live.css", "text/css; charset=utf-8")}


def _static(name: str) -> bytes:
    return resources.files("labrig.live").joinpath("static", name).read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server: "_Server"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - quiet: the terminal shows the recording
        pass

    def _send(self, status: int, body: bytes, content_type: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, data: dict, status: int = HTTPStatus.OK) -> None:
        self._send(status, json.dumps(data, allow_nan=False, separators=(",", ":")).encode(),
                   "application/json")

    def do_HEAD(self) -> None:  # noqa: N802
        self.do_GET()

    def do_GET(self) -> None:  # noqa: N802
        host = (self.headers.get("Host") or "").strip().lower()
        if host not in self.server.allowed_hosts:
            self._json({"error": f"host {host!r} refused; open {self.server.url}"}, HTTPStatus.FORBIDDEN)
            return
        url = urllib.parse.urlsplit(self.path)
        if url.path in _STATIC:
            name, content_type = _STATIC[url.path]
            self._send(HTTPStatus.OK, self.server.static[name], content_type)
        elif url.path == "/api/meta":
            self._json(self.server.source.meta())
        elif url.path == "/api/data":
            query = urllib.parse.parse_qs(url.query)
            try:
                since = int(query.get("since", ["-1"])[-1])
            except ValueError:
                self._json({"error": "since must be an integer bucket number"}, HTTPStatus.BAD_REQUEST)
                return
            self._json(self.server.source.snapshot(since))
        else:
            self._json({"error": f"no such page {url.path!r}"}, HTTPStatus.NOT_FOUND)


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    source: LiveSource
    static: dict[str, bytes]
    allowed_hosts: set[str]
    url: str


class LiveServer:
    """Serve ``source`` on ``http://127.0.0.1:port/`` from a background thread.

    Parameters
    ----------
    source : what the page shows
    port : TCP port; 0 picks a free one (see :attr:`url`)

    Raises
    ------
    UsageError
        The port is taken or not allowed (one line naming it and what to do).
    """

    def __init__(self, source: LiveSource, port: int = 0) -> None:
        if not 0 <= int(port) <= 65535:
            raise UsageError(f"--live-port must be 0..65535 (0 picks a free port), got {port}")
        try:
            self._server = _Server((HOST, int(port)), _Handler)
        except OSError as exc:
            raise UsageError(f"cannot serve the live view on {HOST}:{port} ({exc.strerror}); "
                             "choose another --live-port, or 0 for a free one") from None
        self.port = self._server.server_address[1]
        self.url = f"http://{HOST}:{self.port}/"
        s = self._server
        s.source, s.url = source, self.url
        s.static = {name: _static(name) for name, _ in set(_STATIC.values())}
        s.allowed_hosts = {f"{HOST}:{self.port}", f"localhost:{self.port}"}
        self._thread = threading.Thread(target=s.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="labrig-live-http", daemon=True)

    def start(self) -> "LiveServer":
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and free the port."""
        if self._thread.is_alive():
            self._server.shutdown()
            self._thread.join(timeout=5)
        self._server.server_close()

    def __enter__(self) -> "LiveServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
