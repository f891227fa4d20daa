"""ingest and labels through a real Dask cluster (library and CLI) equal a serial run;
a local worker killed mid-sequence stops the run with one clear error, leaves nothing
half-written visible, and rerunning the same call finishes the job."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.cli import one_error_line
from support.fake_dask import killed_worker, scheduler_lost, use_fake_client
from support.logs import small_rig, write_log, write_rig

from rdbev_data.errors import WorkerError
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.labels import build_labels
from rdbev_data.store import open_dataset, validate_dataset


def _content(path: Path) -> dict[str, Any]:
    ds = open_dataset(path)
    out: dict[str, Any] = {"index": ds.index().to_pylist()}
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        out[f"{info.id}/split"] = info.split
        out[f"{info.id}/cube"] = seq.cubes(0, seq.n_frames)
        out[f"{info.id}/points"] = [seq.points(i) for i in range(seq.n_frames)]
        out[f"{info.id}/labels"] = np.asarray(seq.labels("2.0")[:])
        out[f"{info.id}/stats"] = seq.label_attrs("2.0").get("stats")
    return out


def _assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    """Equal array by array and record by record; label ``seconds`` are timings."""
    assert a.keys() == b.keys()
    for key, value in a.items():
        if key.endswith(("/cube", "/labels")):
            np.testing.assert_array_equal(value, b[key], err_msg=key)
        elif key.endswith("/points"):
            for x, y in zip(value, b[key], strict=True):
                np.testing.assert_array_equal(x, y, err_msg=key)
        elif key.endswith("/stats"):
            drop = {"seconds"}
            assert {k: v for k, v in value.items() if k not in drop} == {
                k: v for k, v in b[key].items() if k not in drop
            }, key
        else:
            assert value == b[key], key


def _logs(folder: Path, n: int = 3) -> list[Path]:
    return [write_log(folder / f"d{i}.mcap", "mcap", seconds=1.0, seed=i).path for i in range(n)]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ingest_and_labels_on_dask_equal_serial(tmp_path, dask_cluster, monkeypatch) -> None:
    logs = _logs(tmp_path)
    serial, dask = tmp_path / "serial.zarr", tmp_path / "dask.zarr"
    ingest(logs, serial, IngestOptions(rig=small_rig()))
    build_labels(serial, 2.0)
    report = ingest(logs, dask, IngestOptions(rig=small_rig(), scheduler=dask_cluster.address))
    assert report.frames == 30
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", dask_cluster.address)
    build_labels(dask, 2.0)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS")
    assert validate_dataset(dask) == []
    _assert_same(_content(serial), _content(dask))


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_labels_cli_on_dask_equals_serial(tmp_path, dask_cluster, monkeypatch) -> None:
    """``rdbev labels --scheduler``, given a path relative to a working folder the Dask
    workers do not share (tasks must get it absolute)."""
    logs = _logs(tmp_path)
    serial, dask = tmp_path / "serial.zarr", tmp_path / "work" / "dask.zarr"
    ingest(logs, serial, IngestOptions(rig=small_rig()))
    ingest(logs, dask, IngestOptions(rig=small_rig()))
    build_labels(serial, 2.0)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.chdir(dask.parent)
    runner = CliRunner()
    args = ["labels", dask.name, "--res", "2.0"]
    result = runner.invoke(cli, [*args, "--scheduler", dask_cluster.address, "--json", "-"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["sequences_labelled"] == 3 and data["sequences_skipped"] == 0
    assert validate_dataset(dask) == []
    _assert_same(_content(serial), _content(dask))
    line = one_error_line(runner.invoke(cli, [*args, "--workers", "0"]))
    assert line == "error: --workers 0 must be an integer >= 1"
    line = one_error_line(runner.invoke(cli, [*args, "--overwrite", "--scheduler", "nonsense"]))
    assert "--scheduler 'nonsense' is not a Dask scheduler address" in line


def _record_paths(path: Path) -> dict[str, Any]:
    record = open_dataset(path).record
    return {
        "sources": [s["path"] for s in record["sources"]],
        "sequences": {s["id"]: s["source"] for s in record["sequences"]},
    }


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ingest_cli_on_dask_with_relative_paths(tmp_path, dask_cluster, monkeypatch) -> None:
    """``rdbev ingest sim/d0.mcap ... -o cluster.zarr --scheduler``, paths relative to a
    working folder the Dask workers do not share (tasks must get them absolute): the
    dataset lands where the caller meant and equals a serial run, names as given."""
    work = tmp_path / "work"
    (work / "sim").mkdir(parents=True)
    logs = [str(p.relative_to(work)) for p in _logs(work / "sim")]
    write_rig(work / "rig.toml")
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.chdir(work)
    runner = CliRunner()
    args = ["ingest", *logs, "--rig", "rig.toml", "--json", "-"]
    result = runner.invoke(cli, [*args, "-o", "cluster.zarr", "--scheduler", dask_cluster.address])
    assert result.exit_code == 0, result.output
    cluster_report = json.loads(result.stdout)
    result = runner.invoke(cli, [*args, "-o", "serial.zarr"])
    assert result.exit_code == 0, result.output
    serial_report = json.loads(result.stdout)
    assert cluster_report["frames"] == 30 and cluster_report["output"] == "cluster.zarr"
    assert {**cluster_report, "output": ""} == {**serial_report, "output": ""}
    for cwd in dask_cluster.worker_cwds:
        assert list(cwd.iterdir()) == [], f"a worker wrote into its own folder {cwd}"
    assert validate_dataset(work / "cluster.zarr") == []
    paths = _record_paths(work / "cluster.zarr")
    assert paths == _record_paths(work / "serial.zarr")
    assert paths["sources"] == logs and sorted(set(paths["sequences"].values())) == logs
    for name in ("serial.zarr", "cluster.zarr"):
        build_labels(work / name, 2.0)
    _assert_same(_content(work / "serial.zarr"), _content(work / "cluster.zarr"))


@pytest.mark.parametrize(
    ("make_error", "message"),
    [
        (killed_worker, "was lost with every worker that ran it"),
        (scheduler_lost, "the connection to the Dask scheduler was lost"),
    ],
)
def test_ingest_cli_cluster_gone_is_one_error_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, make_error: Any, message: str
) -> None:
    """A recording Dask gave up on, or a lost scheduler, ends ``rdbev ingest
    --scheduler`` with one error line (a Client stand-in fails the second task)."""
    pytest.importorskip("distributed")
    use_fake_client(monkeypatch, make_error, fail_at=1)
    logs = [str(p) for p in _logs(tmp_path, n=2)]
    out = tmp_path / "ds.zarr"
    rig = str(write_rig(tmp_path / "rig.toml"))
    args = ["ingest", *logs, "--rig", rig, "-o", str(out), "--scheduler", "tcp://h:1"]
    result = CliRunner().invoke(cli, args)
    line = one_error_line(result)
    assert line.startswith("error: ingest_recording task 2 of 2 on dask(tcp://h:1)"), line
    assert message in line and "rerun the same command to finish the job" in line
    assert validate_dataset(out) != []  # not finalized: the rerun finishes it


def _our_child(pid: int) -> bool:
    """Whether ``pid`` is a process this test process started (a pool worker)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return f"PPid:\t{os.getpid()}\n" in status


def _kill_first_writer(
    pattern: Callable[[], list[Path]], killed: dict[str, int], stop: threading.Event
) -> None:
    """SIGKILL the pool worker named by the first temporary group (``.tmp-<name>-<pid>``)
    that ``pattern`` finds, i.e. one caught writing a sequence."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not stop.is_set():
        try:
            found = pattern()
        except OSError:  # a folder renamed into place while it was listed
            found = []
        for tmp in found:
            pid = int(tmp.name.rsplit("-", 1)[1])
            if pid != os.getpid() and _our_child(pid):
                os.kill(pid, signal.SIGKILL)
                killed["pid"] = pid
                return
        time.sleep(0.005)


def _run_with_a_kill(pattern: Callable[[], list[Path]], run: Callable[[], object]) -> None:
    killed: dict[str, int] = {}
    stop = threading.Event()
    killer = threading.Thread(target=_kill_first_writer, args=(pattern, killed, stop), daemon=True)
    killer.start()
    try:
        with pytest.raises(WorkerError, match=r"worker process of processes\(2\) died mid-task"):
            run()
    finally:
        stop.set()
        killer.join(timeout=10)
    assert killed, "no worker was caught writing a sequence"


def _temporaries(path: Path) -> list[str]:
    return sorted(p.name for p in path.rglob(".tmp-*")) + sorted(
        p.name for p in path.rglob(".old-*")
    )


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_killed_pool_worker_then_rerun_equals_serial(tmp_path: Path) -> None:
    logs = _logs(tmp_path, n=4)
    serial, local = tmp_path / "serial.zarr", tmp_path / "local.zarr"
    ingest(logs, serial, IngestOptions(rig=small_rig()))
    build_labels(serial, 2.0)
    options = IngestOptions(rig=small_rig(), workers=2)
    sequences = local / "sequences"

    _run_with_a_kill(lambda: sorted(sequences.glob(".tmp-*")), lambda: ingest(logs, local, options))
    # only complete sequences are visible (a kill while zarr writes a metadata file may
    # also leave its "zarr.<hex>.partial" beside them: readers ignore those)
    visible = [p for p in sequences.glob("[!.]*") if p.is_dir()] if sequences.is_dir() else []
    for folder in visible:
        record = json.loads((folder / "zarr.json").read_text())["attributes"]
        assert record.get("complete") is True, folder.name
    ingest(logs, local, options)  # the same call again finishes the job
    assert _temporaries(local) == []

    _run_with_a_kill(
        lambda: sorted(sequences.glob("*/labels/.tmp-*")),
        lambda: build_labels(local, 2.0, workers=2),
    )
    ds = open_dataset(local)
    for info in ds.sequences():  # labels are there complete or not at all
        seq = ds.sequence(info.id)
        if "2.0" in seq.label_resolutions():
            assert seq.label_attrs("2.0")["complete"] is True
    build_labels(local, 2.0, workers=2)
    assert _temporaries(local) == []
    assert validate_dataset(local) == []
    _assert_same(_content(serial), _content(local))
