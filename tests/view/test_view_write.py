"""`rdbev view` as a whole: outputs, atomic files, streaming, the CLI, remote reads,
the viewer and the optional extra."""

from __future__ import annotations

import gc
import json
import subprocess
import sys
import weakref
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.recordings import read_mcap, read_rrd

import rdbev_data.view._write as write_module
from rdbev_data.config import GridSpec
from rdbev_data.errors import DatasetError, EvalError
from rdbev_data.eval import PredictionWriter
from rdbev_data.store import open_dataset
from rdbev_data.view import (
    ViewError,
    ViewFrame,
    ViewSource,
    open_view_source,
    viewer_command,
    write_view,
)

from .conftest import GRID

pytest.importorskip("rerun")
pytest.importorskip("foxglove")


@pytest.mark.parametrize(
    ("output", "match"),
    [
        ("out.png", "must end in .rrd or .mcap"),
        ("s3://bucket/x.rrd", "written to a local path"),
        ("missing/x.mcap", "does not exist"),
        ("folder.rrd", "is a folder"),
        ("/proc/x.rrd", "cannot write in /proc"),
    ],
)
def test_bad_outputs(
    view_dataset: Path, tmp_path: Path, output: str, match: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "folder.rrd").mkdir()
    if output.startswith("/proc") and not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    with pytest.raises(ViewError, match=match):
        write_view(view_dataset, "seq-a", output, res=2.0)


def test_a_failed_write_keeps_the_earlier_file(
    view_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "seq.mcap"
    write_view(view_dataset, "seq-a", out, frames="0:2", res=2.0)
    before = out.read_bytes()
    read = ViewSource.read

    def failing(self: ViewSource, i: int) -> ViewFrame:
        if i == 4:
            raise DatasetError("drive.zarr: sequences/seq-a/radar/cube frame 4 is corrupt")
        return read(self, i)

    monkeypatch.setattr(ViewSource, "read", failing)
    for suffix in (".mcap", ".rrd"):
        target = out.with_suffix(suffix)
        with pytest.raises(DatasetError, match="frame 4 is corrupt"):
            write_view(view_dataset, "seq-a", target, res=2.0)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq.mcap"]


class SpySink:
    """A writer that records what it is given and keeps no frame."""

    events: list[tuple[str, int]] = []
    alive: list[weakref.ref[Any]] = []

    def __init__(self, path: Path, scene: Any) -> None:
        path.write_bytes(b"spy")

    def write(self, frame: ViewFrame) -> None:
        gc.collect()
        SpySink.events.append(("write", frame.index))
        SpySink.alive.append(weakref.ref(frame.points_lidar))
        live = sum(ref() is not None for ref in SpySink.alive)
        assert live == 1, f"{live} frames held at once"

    def close(self) -> dict[str, int]:
        return {}

    def abort(self) -> None:
        pass


def test_frames_stream_one_at_a_time(
    view_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each frame is read just before it is written, and no earlier frame stays alive:
    memory does not grow with the sequence."""
    read = ViewSource.read

    def spying(self: ViewSource, i: int) -> ViewFrame:
        SpySink.events.append(("read", i))
        return read(self, i)

    monkeypatch.setattr(ViewSource, "read", spying)
    monkeypatch.setitem(write_module.SINKS, ".rrd", SpySink)
    SpySink.events, SpySink.alive = [], []
    progress: list[tuple[int, int]] = []
    write_view(
        view_dataset,
        "seq-a",
        tmp_path / "s.rrd",
        res=2.0,
        progress=lambda d, t: progress.append((d, t)),
    )
    assert SpySink.events == [(kind, i) for i in range(7) for kind in ("read", "write")]
    assert progress == [(d, 7) for d in range(1, 8)]


def test_store_checks(view_dataset: Path, tmp_path: Path) -> None:
    ds = open_dataset(view_dataset)
    other = GridSpec(res_m=2.0, x_max_m=40.0)
    with PredictionWriter(tmp_path / "small.zarr", ds, other, {"kind": "test"}) as writer:
        writer.write_sequence("seq-a", [np.zeros(other.shape)] * 7)
    with pytest.raises(EvalError, match="x_max_m = 40.0"):
        open_view_source(ds, "seq-a", res=2.0, preds=[tmp_path / "small.zarr"])
    with PredictionWriter(tmp_path / "a.zarr", ds, GRID, {"kind": "test"}) as writer:
        writer.write_sequence("seq-a", [np.zeros(GRID.shape)] * 7)
    with pytest.raises(EvalError, match="no predictions for sequence 'seq-b'"):
        open_view_source(ds, "seq-b", res=2.0, preds=[tmp_path / "a.zarr"])
    ds.record = {**ds.record, "dataset_id": "another"}
    with pytest.raises(EvalError, match="made for dataset"):
        open_view_source(ds, "seq-a", res=2.0, preds=[tmp_path / "a.zarr"])


def test_cli_json_and_error_lines(
    view_dataset: Path, view_preds: tuple[Path, Path], tmp_path: Path
) -> None:
    runner = CliRunner()
    out = tmp_path / "a.mcap"
    result = runner.invoke(
        cli,
        [
            "view",
            str(view_dataset),
            "--sequence",
            "seq-a",
            "--res",
            "2",
            "--frames",
            "3:",
            "--preds",
            str(view_preds[1]),
            "--point-colours",
            "height",
            "-o",
            str(out),
            "--json",
            "-",
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert (
        report["frames"] == 4 and report["first_frame"] == 3 and report["predictions"] == ["model"]
    )
    assert report["point_colours"] == "height" and report["size_bytes"] == out.stat().st_size
    result = runner.invoke(
        cli,
        [
            "view",
            str(view_dataset),
            "--sequence",
            "seq-b",
            "--res",
            "2",
            "-o",
            str(tmp_path / "b.rrd"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and "no labels at 2.0 m" in result.output
    for args, match in [
        (["--sequence", "nope", "-o", "x.rrd"], "no sequence 'nope'"),
        (["--sequence", "seq-a", "--frames", "9:", "-o", "x.rrd"], "selects no frame"),
        (["--sequence", "seq-a", "-o", "x.txt"], "must end in .rrd or .mcap"),
        (["--sequence", "seq-a", "-o", "x.mcap", "--spawn"], "--spawn opens .rrd"),
        (["--sequence", "seq-a", "--storage-option", "anon", "-o", "x.rrd"], "not KEY=VALUE"),
    ]:
        result = runner.invoke(cli, ["view", str(view_dataset), *args])
        assert result.exit_code == 1, (args, result.output)
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], lines
    assert runner.invoke(cli, ["view", str(view_dataset), "-o", "x.rrd"]).exit_code == 2


def test_spawn_opens_the_rerun_viewer(
    view_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    started: list[list[str]] = []

    class Popen:
        def __init__(self, command: list[str], **kwargs: Any) -> None:
            started.append(command)

    monkeypatch.setattr(subprocess, "Popen", Popen)
    out = tmp_path / "a.rrd"
    result = CliRunner().invoke(
        cli, ["view", str(view_dataset), "--sequence", "seq-b", "-o", str(out), "--spawn"]
    )
    assert result.exit_code == 0, result.output
    assert started == [[sys.executable, "-m", "rerun_cli", str(out)]] == [viewer_command(out)]


def test_spawn_without_the_viewer_is_one_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ViewError, match="--spawn needs the Rerun viewer"):
        viewer_command("a.rrd")


@pytest.mark.timeout(60)
def test_a_remote_dataset_reads_like_a_local_one(
    view_dataset: Path, view_preds: tuple[Path, Path], tmp_path: Path
) -> None:
    server = subprocess.Popen(
        [sys.executable, "-u", "-m", "http.server", "0", "--bind", "127.0.0.1"],
        cwd=view_dataset.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert server.stdout is not None
        port = int(server.stdout.readline().split(" port ")[1].split()[0])
        base = f"http://127.0.0.1:{port}"
        out = tmp_path / "remote.mcap"
        result = CliRunner().invoke(
            cli,
            [
                "view",
                f"{base}/{view_dataset.name}",
                "--sequence",
                "seq-a",
                "--res",
                "2",
                "--frames",
                "5:",
                "--preds",
                f"{base}/{view_preds[0].name}",
                "--storage-option",
                "block_size=0",
                "-o",
                str(out),
            ],
        )
        assert result.exit_code == 0, result.output
    finally:
        server.terminate()
        server.wait(timeout=10)
    local = tmp_path / "local.mcap"
    write_view(view_dataset, "seq-a", local, frames="5:", res=2.0, preds=[view_preds[0]])
    remote_msgs, _, _ = read_mcap(out)
    local_msgs, _, _ = read_mcap(local)
    assert [(m.topic, m.log_time) for m in remote_msgs] == [
        (m.topic, m.log_time) for m in local_msgs
    ]
    pick = [m.message.data for m in remote_msgs if m.topic in ("/labels", "/predictions/energy")]
    assert pick == [
        m.message.data for m in local_msgs if m.topic in ("/labels", "/predictions/energy")
    ]


def test_missing_extra_is_one_error(
    view_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)
    monkeypatch.setitem(sys.modules, "foxglove", None)
    with pytest.raises(ViewError, match=r"needs rerun-sdk, in the view extra"):
        write_view(view_dataset, "seq-b", tmp_path / "a.rrd")
    with pytest.raises(ViewError, match=r"needs foxglove-sdk, in the view extra"):
        write_view(view_dataset, "seq-b", tmp_path / "a.mcap")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_the_rest_of_the_toolkit_imports_neither_viewer_library() -> None:
    code = (
        "import sys, importlib, rdbev_cli.main as m\n"
        "import rdbev_data.store, rdbev_data.eval, rdbev_data.labels, rdbev_data.viz, rdbev_data.view\n"
        "for name in m.COMMANDS: importlib.import_module(f'rdbev_cli.commands.{name}')\n"
        "print(sorted(n for n in ('rerun', 'foxglove') if n in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # none, on purpose
def test_rrd_and_mcap_carry_the_same_frames(view_dataset: Path, tmp_path: Path) -> None:
    write_view(view_dataset, "seq-a", tmp_path / "a.rrd", frames="0:3", res=2.0)
    write_view(view_dataset, "seq-a", tmp_path / "a.mcap", frames="0:3", res=2.0)
    rrd = read_rrd(tmp_path / "a.rrd")["/world/lidar/points"]
    mcap = [m.log_time for m in read_mcap(tmp_path / "a.mcap")[0] if m.topic == "/lidar/points"]
    assert rrd.time_ns == mcap
