"""A moto S3 server on 127.0.0.1 for the S3 tests (s3fs and moto are test extras)."""

from __future__ import annotations

import logging
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

BUCKET = "rdbev-test"
KEY, SECRET = "testing-key", "testing-secret"


class RequestLog(logging.Handler):
    """Counts the S3 requests the moto server logs (through werkzeug), per path."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())

    def count(self, prefix: str) -> int:
        return sum(f"GET {prefix}" in line or f"HEAD {prefix}" in line for line in self.lines)


@contextmanager
def moto_s3(local: Path, names: list[str], log: RequestLog | None = None) -> Iterator[str]:
    """A moto server whose bucket :data:`BUCKET` holds the folders ``local/<name>``;
    yields its endpoint URL, and stops it on exit.  ``log`` collects its requests."""
    import s3fs
    from moto.server import ThreadedMotoServer

    werkzeug = logging.getLogger("werkzeug")
    old_level, old_propagate = werkzeug.level, werkzeug.propagate
    handler = log if log is not None else logging.NullHandler()  # werkzeug prints without one
    werkzeug.addHandler(handler)
    werkzeug.setLevel(logging.INFO if log is not None else logging.WARNING)
    werkzeug.propagate = False
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    try:
        _, port = server.get_host_and_port()
        endpoint = f"http://127.0.0.1:{port}"
        # moto keeps its buckets in the process, not the server: start from none, as an
        # earlier server of this test session may have made this one
        with urllib.request.urlopen(urllib.request.Request(f"{endpoint}/moto-api/reset", b"")):
            pass
        fs = s3fs.S3FileSystem(
            key=KEY, secret=SECRET, endpoint_url=endpoint, skip_instance_cache=True
        )
        fs.mkdir(BUCKET)
        for name in names:
            fs.put(str(local / name), f"{BUCKET}/{name}", recursive=True)
        yield endpoint
    finally:
        server.stop()
        werkzeug.removeHandler(handler)
        werkzeug.setLevel(old_level)
        werkzeug.propagate = old_propagate


def bucket_options(endpoint: str) -> list[str]:
    """Storage options (KEY=VALUE) for the test bucket at ``endpoint``."""
    return [f"endpoint_url={endpoint}", f"key={KEY}", f"secret={SECRET}"]
