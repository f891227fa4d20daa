"""The ``*.partial`` files killed writers leave: validate warns, the next writer cleans."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.store import SOURCES

from rdbev_data.config import RigConfig, SplitConfig, SyncConfig
from rdbev_data.store import DatasetWriter, dataset_warnings, validate_dataset
from rdbev_data.store._fsops import STALE_PARTIAL_S, mark_owner

HOUR_AGO = time.time() - 3600


def killed_mid_write(path: Path) -> Path:
    """Run zarr in a child process that dies between writing a file under its temporary
    name and renaming it into place (as a kill at that moment would): the root's
    attributes are being updated.  Returns the ``.partial`` file it left."""
    script = f"""
        import os, pathlib, zarr
        real = pathlib.Path.replace
        def die(self, target):
            if self.name.endswith(".partial"):
                os._exit(9)
            return real(self, target)
        pathlib.Path.replace = die
        zarr.open_group({str(path)!r}, mode="a").attrs["note"] = "x"
    """
    before = set(path.rglob("*.partial"))
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=120
    )
    assert result.returncode == 9, result.stderr
    (left,) = set(path.rglob("*.partial")) - before
    return left


def dead_pid() -> int:
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # its pid is now free
    return gone.pid


def reopen(path: Path, rig: RigConfig) -> DatasetWriter:
    return DatasetWriter(path, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=SOURCES)


def test_validate_warns_about_partial_files(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    left = killed_mid_write(path)
    assert left.parent == path and left.name.startswith("zarr.")
    seq_left = path / "sequences/drive-0000/radar/cube" / f"zarr.{'ab' * 16}.partial"
    seq_left.write_text("{")
    assert validate_dataset(path) == []  # readers ignore them: still valid
    (warning,) = dataset_warnings(path)
    assert warning.startswith("2 temporary file(s) of interrupted writes (*.partial): ")
    assert left.name in warning and "sequences/drive-0000/radar/cube/zarr.abab" in warning
    assert "the next rdbev ingest into the dataset removes them" in warning

    result = CliRunner().invoke(cli, ["validate", str(path), "--no-data"])
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[0].startswith("valid: ")
    assert result.output.splitlines()[1] == f"  warning: {warning}"
    result = CliRunner().invoke(cli, ["validate", str(path), "--no-data", "--json", "-"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report == {"valid": True, "problems": [], "warnings": [warning]}


def test_many_partial_files_are_counted_and_some_named(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    for i in range(12):
        (path / f"zarr.{i:032x}.partial").write_text("")
    (warning,) = dataset_warnings(path)
    assert warning.startswith("12 temporary file(s)") and "and 2 more;" in warning
    (path / "sequences" / ".tmp-busy-1").mkdir()
    mark_owner(path / "sequences" / ".tmp-busy-1")  # this process: a live writer
    (warning,) = dataset_warnings(path)
    assert "an rdbev process is writing the dataset now" in warning


def test_no_warnings_for_a_clean_dataset(good_dataset: Path) -> None:
    assert dataset_warnings(good_dataset) == []


def test_next_writer_removes_stale_partial_files(
    dataset_copy: Callable[[], Path], small_rig: RigConfig
) -> None:
    path = dataset_copy()
    zarr_left = killed_mid_write(path)
    os.utime(zarr_left, (HOUR_AGO, HOUR_AGO))
    mine = path / "sequences" / f"zarr.json.{dead_pid()}.partial"  # write_json's, pid dead
    mine.write_text("{")
    young = path / "sequences/drive-0001" / f"zarr.{'cd' * 16}.partial"  # maybe being written
    young.write_text("{")
    writer = reopen(path, small_rig)
    assert sorted(writer.removed_leftovers) == sorted([zarr_left.name, f"sequences/{mine.name}"])
    assert not zarr_left.exists() and not mine.exists() and young.exists()
    os.utime(young, (time.time() - STALE_PARTIAL_S - 1,) * 2)
    assert reopen(path, small_rig).removed_leftovers == [f"sequences/drive-0001/{young.name}"]
    assert dataset_warnings(path) == [] and validate_dataset(path) == []


@pytest.mark.parametrize(
    "where", ["sequences/.tmp-busy-1", "sequences/drive-0000/labels/.tmp-5.0-1"]
)
def test_partial_files_stay_while_a_writer_is_live(
    dataset_copy: Callable[[], Path], small_rig: RigConfig, where: str
) -> None:
    path = dataset_copy()
    stale = path / f"zarr.{'ef' * 16}.partial"
    stale.write_text("{")
    os.utime(stale, (HOUR_AGO, HOUR_AGO))
    mark_owner(path / where)  # a live writer (this process) holds a temporary node
    assert reopen(path, small_rig).removed_leftovers == []
    assert stale.exists() and (path / where).exists()


def test_format_doc_states_the_age_of_a_stale_file() -> None:
    text = (Path(__file__).resolve().parents[2] / "docs" / "FORMAT.md").read_text("utf-8")
    assert f"untouched for {STALE_PARTIAL_S / 60:g} minutes" in text
