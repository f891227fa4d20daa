"""Static HTTP servers on 127.0.0.1 for the remote-read tests.

- ``http.server``: ``python -m http.server``, which ignores Range headers (the store
  falls back to whole files);
- ``nginx``: a real server with ranges, started from Debian's ``nginx`` with a
  generated config when the binary is there (``.ci/run`` installs it);
- ``with-ranges``: ``range_http_server.py``, the fallback with ranges when nginx is
  missing or ``RDBEV_TEST_NGINX=off``.

Each writes an access log with one ``"GET /path HTTP/1.1"`` line per request, so tests
can count the requests that opening a dataset costs.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent


def nginx_binary() -> str | None:
    """The nginx to use, or None (not installed, or ``RDBEV_TEST_NGINX=off``)."""
    if os.environ.get("RDBEV_TEST_NGINX", "").lower() in ("off", "0", "no"):
        return None
    return shutil.which("nginx") or shutil.which("nginx", path="/usr/sbin:/usr/local/sbin")


RANGED = "nginx" if nginx_binary() else "with-ranges"
KINDS = ["http.server", RANGED]


class Server:
    """A server process for ``directory``; ``url(name)``, ``requests()``, ``stop()``."""

    def __init__(self, kind: str, directory: Path, work: Path) -> None:
        work.mkdir(parents=True, exist_ok=True)
        self.kind = kind
        self.log = work / "access.log"
        if kind == "nginx":
            self.proc, self.port = _start_nginx(directory, work)
            return
        command = {
            "http.server": [sys.executable, "-u", "-m", "http.server", "--bind", "127.0.0.1"],
            "with-ranges": [sys.executable, "-u", str(HERE / "range_http_server.py")],
        }[kind]
        if kind == "http.server":
            command += ["0", "--directory"]
        self._log_file = self.log.open("w")
        self.proc = subprocess.Popen(
            [*command, str(directory)], stdout=subprocess.PIPE, stderr=self._log_file, text=True
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # "Serving HTTP on 127.0.0.1 port N ..." / "port N"
        words = line.split()
        self.port = int(words[words.index("port") + 1])

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.port}/{name}"

    def requests(self) -> int:
        """Requests served so far (GET and HEAD lines of the access log)."""
        return sum(
            ('"GET ' in line or '"HEAD ' in line) for line in self.log.read_text().splitlines()
        )

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.kind != "nginx":
            self._log_file.close()


_NGINX_CONF = """\
daemon off;
master_process off;
pid {work}/nginx.pid;
error_log {work}/error.log warn;
events {{ worker_connections 64; }}
http {{
    access_log {work}/access.log;
    client_body_temp_path {work}/body;
    proxy_temp_path {work}/proxy;
    fastcgi_temp_path {work}/fastcgi;
    uwsgi_temp_path {work}/uwsgi;
    scgi_temp_path {work}/scgi;
    types {{ application/json json; }}
    default_type application/octet-stream;
    server {{
        listen 127.0.0.1:{port};
        root {root};
    }}
}}
"""


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _start_nginx(root: Path, work: Path) -> tuple[subprocess.Popen[bytes], int]:
    """nginx in the foreground as one process (no daemon, no workers dropping to
    ``nobody``, so it reads the 0700 pytest folders); retries when the port was taken
    between choosing and binding it."""
    binary = nginx_binary()
    assert binary is not None
    for _ in range(5):
        port = _free_port()
        conf = work / "nginx.conf"
        conf.write_text(_NGINX_CONF.format(work=work, port=port, root=root))
        proc = subprocess.Popen(
            [binary, "-p", str(work), "-e", str(work / "error.log"), "-c", str(conf)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
            except OSError:
                time.sleep(0.05)
                continue
            return proc, port
        proc.kill()
        proc.wait()
    raise RuntimeError(f"nginx did not start; see {work / 'error.log'}")
