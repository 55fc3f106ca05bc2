"""``cogreward prefs``' local web server (:class:`PrefsServer`, on the standard library's
``http.server.ThreadingHTTPServer``): the page, the exported clips, and the answers appended
to one CSV (:class:`~rl_demo.prefs.answers.AnswerLog`).

Routes, each request checked before anything is read or written (a refused one gets a 4xx
status and a JSON ``{"error": ...}``, and nothing is written):

- ``GET /``: the page (:data:`~rl_demo.prefs.page.PAGE`);
- ``GET /api/state?annotator=ID``: the question, ``answered`` of ``total`` for that annotator
  and the next pair (clip ids and the URLs of their PNGs), or no pair when all are answered;
- ``GET /clips/<clip id>.png``: a clip listed in the manifest (its bytes as checked against the
  manifest when the server started); nothing else of the folder is served;
- ``POST /api/answer`` with a JSON body ``{"annotator", "pair", "choice"}`` (``choice``:
  ``left``, ``right``, ``cannot-tell``): appended to the CSV, then the next state.

Bounded: it listens on a loopback address only, unless ``allow_remote``; on a loopback address
it answers only requests whose ``Host`` (and ``Origin``, when sent) name that address (a web
page elsewhere cannot use it through DNS rebinding or a cross-site form); bodies are JSON of at
most 4 KiB; with ``annotator`` given, answers of anyone else are refused.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import re
import socket
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from cogdata.safety import check_output

from .answers import AnswerError, AnswerLog, check_annotator
from .manifest import QUESTION_HINT, load_manifest
from .page import PAGE

logger = logging.getLogger("rl_demo.prefs")

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
#: Largest request body read (bytes).
MAX_BODY = 4096
_CLIP_URL = re.compile(r"/clips/([^/]+)\.png")
_PAGE_CSP = ("default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
             "img-src 'self' data:; connect-src 'self'; form-action 'none'; base-uri 'none'; "
             "frame-ancestors 'none'")  # fmt: skip


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool = False) -> str:
    """Refuse a non-loopback ``host`` unless ``allow_remote`` (one line: the option and fix)."""
    if not is_loopback(host) and not allow_remote:
        raise ValueError(f"--host {host!r} is not a loopback address: the page would be open "
                         "to the network, with no login; use 127.0.0.1, or pass "
                         "--allow-remote to serve it to others on purpose")  # fmt: skip
    return host


class _Server4(ThreadingHTTPServer):
    daemon_threads = True
    app: PrefsServer


class _Server6(_Server4):
    address_family = socket.AF_INET6


class _Handler(BaseHTTPRequestHandler):
    server_version = "cogreward-prefs"
    sys_version = ""

    def log_message(self, format, *args) -> None:  # noqa: A002 - the base class's name
        logger.debug("%s %s", self.address_string(), format % args)

    # -- responses

    def _send(self, status: int, body: bytes, content_type: str, extra: dict | None = None):
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        for key, value in (extra or {}).items():
            self.send_header(key, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: dict) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json; charset=utf-8")

    # -- methods

    def do_GET(self) -> None:  # noqa: N802 - http.server's names
        self._dispatch()

    def do_POST(self) -> None:  # noqa: N802
        self._dispatch()

    def _refuse_method(self) -> None:
        self._json(405, {"error": f"method {self.command} is not allowed"})

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = do_HEAD = _refuse_method  # noqa: N815

    def _dispatch(self) -> None:
        app: PrefsServer = self.server.app  # type: ignore[attr-defined]
        try:
            app.check_request_host(self.headers.get("Host"), self.headers.get("Origin"))
            url = urlsplit(self.path)
            if self.command == "GET":
                self._get(app, url.path, url.query)
            elif url.path == "/api/answer":
                self._json(200, app.answer(self._body()))
            else:
                raise AnswerError(404, f"no such address {url.path[:80]!r}")
        except AnswerError as exc:
            self._json(exc.status, {"error": exc.message})

    def _get(self, app: PrefsServer, path: str, query: str) -> None:
        if path in ("/", "/index.html"):
            self._send(200, PAGE.encode(), "text/html; charset=utf-8",
                       {"Content-Security-Policy": _PAGE_CSP})  # fmt: skip
            return
        if path == "/api/state":
            try:
                fields = parse_qs(query, keep_blank_values=True, strict_parsing=bool(query),
                                  max_num_fields=4)  # fmt: skip
            except ValueError:
                raise AnswerError(400, "the query is not annotator=ID") from None
            if set(fields) - {"annotator"} or len(fields.get("annotator", [])) > 1:
                raise AnswerError(400, "the only query field is one annotator=ID")
            self._json(200, app.state(fields.get("annotator", [None])[0]))
            return
        match = _CLIP_URL.fullmatch(path)
        if match and query == "" and match.group(1) in app.manifest.images:
            self._send(200, app.manifest.images[match.group(1)], "image/png")
            return
        raise AnswerError(404, f"no such address {path[:80]!r}")

    def _body(self) -> dict:
        kind = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if kind != "application/json":
            raise AnswerError(415, "the body must be JSON (Content-Type: application/json)")
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            raise AnswerError(411, "Content-Length is required") from None
        if not 0 < length <= MAX_BODY:
            raise AnswerError(413, f"the body must be 1-{MAX_BODY} bytes")
        try:
            body = json.loads(self.rfile.read(length).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise AnswerError(400, "the body is not JSON") from None
        if not isinstance(body, dict) or set(body) != {"annotator", "pair", "choice"}:
            raise AnswerError(400, "the body must be {annotator, pair, choice}")
        return body


class PrefsServer:
    """The page for the pairs of an export ``clips_dir``, writing answers to ``out``.

    Parameters
    ----------
    clips_dir : path
        A folder written by ``bench-rl --export-clips`` (checked, its PNGs read, when starting).
    out : path
        The CSV (a new file, or one written for the same export: resumed). The only file
        written; it may not lie inside ``clips_dir``.
    host, port : str, int
        Where to listen (port 0: any free port, see :attr:`url`).
    annotator : str or None
        Everyone answers as this id; None: the page asks each annotator for theirs.
    allow_remote : bool
        Allow a non-loopback ``host``.
    """

    def __init__(self, clips_dir: str | Path, out: str | Path, *, host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT, annotator: str | None = None,
                 allow_remote: bool = False) -> None:  # fmt: skip
        check_host(host, allow_remote)
        if annotator is not None:
            try:
                check_annotator(annotator)
            except AnswerError as exc:
                raise ValueError(f"--annotator {annotator!r}: {exc.message}") from None
        self.annotator, self.host = annotator, host
        self.manifest = load_manifest(clips_dir)
        check_output(out, [clips_dir])
        server_class = _Server6 if ":" in host else _Server4
        try:  # listening first: a port in use leaves no new CSV behind
            self.httpd = server_class((host, int(port)), _Handler)
        except OSError as exc:
            raise ValueError(f"--port {port}: cannot listen on {host} ({exc.strerror or exc}): "
                             "choose another --port (0: any free one)") from None  # fmt: skip
        try:
            self.log = AnswerLog(out, self.manifest)
        except BaseException:
            self.httpd.server_close()
            raise
        self.httpd.app = self
        self.port = int(self.httpd.server_address[1])
        own = f"[{host}]" if ":" in host else host
        self._hosts = {f"{h}:{self.port}" for h in {own, "localhost", "127.0.0.1", "[::1]"}}
        self._remote = not is_loopback(host)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def check_request_host(self, host: str | None, origin: str | None) -> None:
        if self._remote:
            return
        if host not in self._hosts:
            raise AnswerError(403, "the Host header is not this server's loopback address")
        if origin is not None and origin.removeprefix("http://") not in self._hosts:
            raise AnswerError(403, "requests from other pages are refused")

    def _annotator(self, annotator) -> str | None:
        if annotator is None:
            return self.annotator
        check_annotator(annotator)
        if self.annotator is not None and annotator != self.annotator:
            raise AnswerError(403, f"this page collects the answers of {self.annotator} only")
        return annotator

    def state(self, annotator=None) -> dict:
        annotator = self._annotator(annotator)
        m = self.manifest
        state = {"question": m.question, "hint": QUESTION_HINT, "annotator": annotator,
                 "total": len(m.pairs), "answered": 0, "pair": None,
                 "frame_shape": list(m.frame_shape), "frame_rate_hz": m.frame_rate_hz}  # fmt: skip
        if annotator is None:
            return state
        state["answered"] = self.log.answered(annotator)
        pair = self.log.next_pair(annotator)
        if pair is not None:
            state["pair"] = {"pair": pair.pair, **{
                side: {"clip": clip, "url": f"/clips/{clip}.png", "frames": m.frame_shape[0]}
                for side, clip in (("left", pair.left), ("right", pair.right))
            }}  # fmt: skip
        return state

    def answer(self, body: dict) -> dict:
        annotator = self._annotator(body["annotator"])
        if annotator is None:
            raise AnswerError(400, "annotator must be 1-40 letters, digits, '_', '-' or '.'")
        self.log.record(annotator, body["pair"], body["choice"])
        return self.state(annotator)

    def serve_forever(self) -> None:
        self.httpd.serve_forever(poll_interval=0.2)

    def shutdown(self) -> None:
        """Stop :meth:`serve_forever` (from another thread)."""
        self.httpd.shutdown()

    def close(self) -> None:
        self.httpd.server_close()
        self.log.close()
