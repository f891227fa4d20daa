"""Servers on 127.0.0.1 that fail a chosen share of requests, for the retry tests.

- :class:`FaultyStaticHandler`: a static file server with HTTP Range support;
- :class:`FaultyProxyHandler`: a proxy in front of another server (the moto S3 server).

A request fails with probability ``Faults.rate``; the failures cycle through
``Faults.kinds`` so that every kind occurs:

- ``"503"``: 503 Service Unavailable (S3's XML error body with code SlowDown);
- ``"429"``: 429 Too Many Requests with ``Retry-After: 1``;
- ``"close"``: the connection is closed before any response;
- ``"cut"``: headers with the full Content-Length, half the body, then the connection
  closes;
- ``"short"``: a range response whose headers and body agree but hold only half the bytes
  asked for (a broken proxy); on a whole-file response, a ``"cut"``;
- ``"hang"`` (not among the default kinds): no answer for ``HANG_S`` seconds, then 503.

``Faults.always`` holds parts of paths whose requests all fail with 503.  Servers run in a
thread of the test process (:class:`FaultServer`, a context manager) so a test can change
the rate between steps.
"""

from __future__ import annotations

import http.client
import http.server
import random
import re
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

KINDS = ("503", "429", "close", "cut", "short")
HANG_S = 2.0
_RANGE = re.compile(r"^bytes=(\d*)-(\d*)$")
_SLOW_DOWN = (
    b'<?xml version="1.0" encoding="UTF-8"?>\n<Error><Code>SlowDown</Code>'
    b"<Message>Please reduce your request rate.</Message></Error>"
)


@dataclass
class Faults:
    """Which requests fail, and a count of what was served (``counts[kind]``, ``"ok"``)."""

    rate: float = 0.0
    kinds: tuple[str, ...] = KINDS
    always: set[str] = field(default_factory=set)
    seed: int = 0
    counts: Counter[str] = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        self._lock = threading.Lock()

    def pick(self, path: str) -> str | None:
        """The fault for a request of ``path``, or None to serve it."""
        with self._lock:
            if any(p in path for p in self.always):
                kind: str | None = "503"
            elif self._rng.random() < self.rate:
                n_faults = sum(self.counts[k] for k in self.kinds)
                kind = self.kinds[n_faults % len(self.kinds)]
            else:
                kind = None
            self.counts[kind or "ok"] += 1
            return kind


class _FaultyHandler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, so closed connections hit reused ones
    disable_nagle_algorithm = True  # else headers and body wait out delayed ACKs
    faults: Faults

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - base signature
        pass

    def do_GET(self) -> None:
        self._handle(body=True)

    def do_HEAD(self) -> None:
        self._handle(body=False)

    def _handle(self, body: bool) -> None:
        fault = self.faults.pick(urlsplit(self.path).path)
        if fault == "close":
            self.close_connection = True
            return
        if fault == "hang":
            time.sleep(HANG_S)
            fault = "503"
        if fault in ("503", "429"):
            self._send(int(fault), {"Retry-After": "1"} if fault == "429" else {}, _SLOW_DOWN, body)
            return
        status, headers, data = self.respond()
        if fault is None or not body or status >= 300:
            self._send(status, headers, data, body)
        elif fault == "short" and status == 206 and len(data) > 1:
            start = int(headers["Content-Range"].split()[1].split("-")[0])
            total = headers["Content-Range"].split("/")[1]
            half = data[: len(data) // 2]
            headers["Content-Range"] = f"bytes {start}-{start + len(half) - 1}/{total}"
            self._send(status, headers, half, body)
        else:  # "cut", and "short" on a whole file
            headers["Content-Length"] = str(len(data))
            self._send_head(status, headers)
            self.wfile.write(data[: len(data) // 2])
            self.wfile.flush()
            self.close_connection = True

    def respond(self) -> tuple[int, dict[str, str], bytes]:
        raise NotImplementedError

    def _send(self, status: int, headers: dict[str, str], data: bytes, body: bool) -> None:
        self._send_head(status, {**headers, "Content-Length": str(len(data))})
        if body:
            self.wfile.write(data)

    def _send_head(self, status: int, headers: dict[str, str]) -> None:
        self.send_response(status)
        for name, value in headers.items():
            self.send_header(name, value)
        self.end_headers()


class FaultyStaticHandler(_FaultyHandler):
    """Serves ``root`` with Range support (one range per request)."""

    root: Path

    def respond(self) -> tuple[int, dict[str, str], bytes]:
        rel = unquote(urlsplit(self.path).path).lstrip("/")
        path = (self.root / rel).resolve()
        if self.root.resolve() not in path.parents or not path.is_file():
            return 404, {}, b"not found"
        data = path.read_bytes()
        match = _RANGE.match(self.headers.get("Range", ""))
        if match is None:
            return 200, {"Accept-Ranges": "bytes"}, data
        first, last = match.groups()
        size = len(data)
        if first == "":
            start, stop = max(size - int(last), 0), size
        else:
            start, stop = int(first), min(int(last) + 1 if last else size, size)
        if start >= stop:
            return 416, {"Content-Range": f"bytes */{size}"}, b""
        return 206, {"Content-Range": f"bytes {start}-{stop - 1}/{size}"}, data[start:stop]


class FaultyProxyHandler(_FaultyHandler):
    """Forwards every request to ``upstream`` (host, port), headers and body as sent."""

    upstream: tuple[str, int]

    def do_PUT(self) -> None:
        self._handle(body=True)

    def do_POST(self) -> None:
        self._handle(body=True)

    def do_DELETE(self) -> None:
        self._handle(body=True)

    def respond(self) -> tuple[int, dict[str, str], bytes]:
        length = int(self.headers.get("Content-Length") or 0)
        sent = self.rfile.read(length) if length else None
        conn = http.client.HTTPConnection(*self.upstream, timeout=30)
        try:
            conn.request(self.command, self.path, body=sent, headers=dict(self.headers))
            response = conn.getresponse()
            data = response.read()
        finally:
            conn.close()
        skip = {"content-length", "transfer-encoding", "connection", "keep-alive"}
        headers = {
            "-".join(part.capitalize() for part in k.split("-")): v  # Content-Range
            for k, v in response.getheaders()
            if k.lower() not in skip
        }
        return response.status, headers, data


class _QuietServer(http.server.ThreadingHTTPServer):
    """Drops the clients that go away mid-answer (a timed-out read, a retry racing a
    cut body) without printing a traceback to the test log; other errors still print."""

    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


class FaultServer:
    """``handler`` on 127.0.0.1 (a free port) in a thread; ``url(name)``; a context
    manager that stops the server on exit."""

    def __init__(self, handler: type[_FaultyHandler], faults: Faults, **attrs: Any) -> None:
        self.faults = faults
        bound = type("Bound", (handler,), {"faults": faults, **attrs})
        self._server = _QuietServer(("127.0.0.1", 0), bound)
        self.port = int(self._server.server_address[1])
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    def url(self, name: str = "") -> str:
        return f"http://127.0.0.1:{self.port}/{name}"

    def __enter__(self) -> FaultServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=10)
