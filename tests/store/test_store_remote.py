"""Reading a dataset over HTTP: the results must equal the local ones."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from store_helpers import flip_byte_in_chunk, frame

from rdbev_data.errors import DatasetNotFoundError
from rdbev_data.store import DatasetCorruptError, dataset_summary, open_dataset, validate_dataset

HERE = Path(__file__).parent
SERVERS = {
    # python -m http.server ignores Range headers: the store falls back to whole files.
    "http.server": [
        sys.executable,
        "-u",
        "-m",
        "http.server",
        "--bind",
        "127.0.0.1",
        "0",
        "--directory",
    ],
    "with-ranges": [sys.executable, "-u", str(HERE / "range_http_server.py")],
}


class Server:
    def __init__(self, kind: str, directory: Path, log: Path) -> None:
        self.log = log
        self._log_file = log.open("w")
        self.proc = subprocess.Popen(
            [*SERVERS[kind], str(directory)],
            stdout=subprocess.PIPE,
            stderr=self._log_file,
            text=True,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # "Serving HTTP on 127.0.0.1 port N ..." / "port N"
        words = line.split()
        self.port = int(words[words.index("port") + 1])

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.port}/{name}"

    def requests(self) -> int:
        return sum('"GET ' in line for line in self.log.read_text().splitlines())

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._log_file.close()


@pytest.fixture(params=list(SERVERS))
def served(
    request: pytest.FixtureRequest, good_dataset: Path, tmp_path: Path
) -> Iterator[tuple[Server, Path]]:
    """(server, served folder) with good.zarr and a corrupt copy bad.zarr in it."""
    folder = tmp_path / "www"
    folder.mkdir()
    shutil.copytree(good_dataset, folder / "good.zarr")
    shutil.copytree(good_dataset, folder / "bad.zarr")
    flip_byte_in_chunk(folder / "bad.zarr/sequences/drive-0000/radar/cube/c/0/0/0/0/0/0", 5, 16)
    server = Server(request.param, folder, tmp_path / "server.log")
    try:
        yield server, folder
    finally:
        server.stop()


def without_location(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "location"}


@pytest.mark.timeout(120)
def test_remote_read_equals_local(served: tuple[Server, Path]) -> None:
    server, folder = served
    url = server.url("good.zarr")
    ds = open_dataset(url)
    ds.index()
    assert server.requests() <= 4  # range probe, zarr.json (consolidated), index.parquet
    local = open_dataset(folder / "good.zarr")
    assert without_location(dataset_summary(ds)) == without_location(dataset_summary(local))
    assert ds.index().equals(local.index())
    reader = ds.sequence("drive-0000")
    np.testing.assert_array_equal(reader.cube(17), frame(0, 17)["cube"])
    np.testing.assert_array_equal(reader.points(3), frame(0, 3)["points"])
    np.testing.assert_array_equal(
        np.asarray(reader.labels("5.0")), np.asarray(local.sequence("drive-0000").labels("5.0"))
    )
    assert validate_dataset(url) == validate_dataset(folder / "good.zarr") == []
    bad_remote = validate_dataset(server.url("bad.zarr"))
    assert bad_remote == validate_dataset(folder / "bad.zarr") and len(bad_remote) == 1
    with pytest.raises(DatasetCorruptError, match="radar/cube frame 5 is corrupt"):
        open_dataset(server.url("bad.zarr")).sequence("drive-0000").cube(5)


@pytest.mark.timeout(120)
def test_remote_cli_and_missing_url(served: tuple[Server, Path]) -> None:
    server, folder = served
    runner = CliRunner()
    remote = runner.invoke(cli, ["info", server.url("good.zarr"), "--json"])
    local = runner.invoke(cli, ["info", str(folder / "good.zarr"), "--json"])
    assert remote.exit_code == 0 and local.exit_code == 0
    assert remote.output.replace(server.url("good.zarr"), "X") == local.output.replace(
        str(folder / "good.zarr"), "X"
    )
    result = runner.invoke(cli, ["validate", server.url("bad.zarr")])
    assert (
        result.exit_code == 1
        and "radar/cube: frame 5 (chunk 5): crc32c checksum mismatch" in result.output
    )
    with pytest.raises(
        DatasetNotFoundError, match="no dataset at 'http://127.0.0.1:.*/nothing.zarr'"
    ):
        open_dataset(server.url("nothing.zarr"))
    result = runner.invoke(cli, ["info", server.url("nothing.zarr")])
    assert result.exit_code == 1 and "error: no dataset at" in result.output
