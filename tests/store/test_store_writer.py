"""DatasetWriter: refusals, bad frames, interruption and resume."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import zarr
from support import child_env
from support.store import CUBE_SHAPE, SOURCES, frame, small_rig_config

from rdbev_data.config import RadarConfig, RigConfig, SplitConfig, SyncConfig
from rdbev_data.errors import DatasetError
from rdbev_data.store import DatasetWriter, open_dataset, validate_dataset


def new_writer(path: Path, rig: RigConfig, **kwargs: object) -> DatasetWriter:
    return DatasetWriter(
        path, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=SOURCES, **kwargs
    )  # type: ignore[arg-type]


def write_seq(writer: DatasetWriter, seq_id: str, n: int, seq: int = 0) -> None:
    with writer.sequence_writer(seq_id, "src") as sw:
        for i in range(n):
            sw.append(**frame(seq, i))


def visible_sequences(path: Path) -> list[str]:
    return sorted(
        p.name for p in (path / "sequences").iterdir() if p.is_dir() and not p.name.startswith(".")
    )


@pytest.mark.parametrize(
    "bad", ["..", ".", "../escape", "a/b", "/abs/path", "a\\b", "", ".hidden", "-x", "x" * 201, 5]
)
def test_path_escaping_ids_are_refused(tmp_path: Path, small_rig: RigConfig, bad: object) -> None:
    writer = new_writer(tmp_path / "d.zarr", small_rig)
    with pytest.raises(DatasetError, match="invalid sequence id"):
        writer.sequence_writer(bad, "src")  # type: ignore[arg-type]
    assert not (tmp_path / "escape").exists()


def test_refuses_foreign_folder_even_with_overwrite(tmp_path: Path, small_rig: RigConfig) -> None:
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("precious")
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match="not an rdbev dataset; refusing"):
            new_writer(folder, small_rig, overwrite=overwrite)
    assert (folder / "thesis.tex").read_text() == "precious"
    (tmp_path / "file").write_text("x")
    with pytest.raises(DatasetError, match="not a folder"):
        new_writer(tmp_path / "file", small_rig)


def test_empty_folder_is_fine_and_overwrite_replaces(tmp_path: Path, small_rig: RigConfig) -> None:
    path = tmp_path / "d.zarr"
    path.mkdir()
    writer = new_writer(path, small_rig)
    write_seq(writer, "a", 2)
    writer.finalize({"a": "train"}, {})
    first_id = open_dataset(path).dataset_id
    writer = new_writer(path, small_rig, overwrite=True)
    assert writer.completed_sequences() == set()
    write_seq(writer, "b", 3)
    writer.finalize({"b": "val"}, {})
    ds = open_dataset(path)
    assert [s.id for s in ds.sequences()] == ["b"] and ds.dataset_id != first_id


def test_resume_needs_the_same_inputs(tmp_path: Path, small_rig: RigConfig) -> None:
    path = tmp_path / "d.zarr"
    new_writer(path, small_rig)
    with pytest.raises(DatasetError, match="different split configuration"):
        DatasetWriter(
            path, rig=small_rig, sync=SyncConfig(), split=SplitConfig(seed=9), sources=SOURCES
        )
    with pytest.raises(DatasetError, match="different sources configuration"):
        DatasetWriter(path, rig=small_rig, sync=SyncConfig(), split=SplitConfig(), sources=[])


def test_resume_refuses_another_format_version(tmp_path: Path, small_rig: RigConfig) -> None:
    path = tmp_path / "d.zarr"
    new_writer(path, small_rig)
    meta = json.loads((path / "zarr.json").read_text())
    meta["attributes"]["rdbev"]["format_version"] = "2.0"
    (path / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="format_version '2.0'; this rdbev writes 1.0"):
        new_writer(path, small_rig)
    new_writer(path, small_rig, overwrite=True)


def test_writing_urls_is_refused(small_rig: RigConfig) -> None:
    with pytest.raises(DatasetError, match="only local datasets can be written"):
        new_writer("s3://bucket/d.zarr", small_rig)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"cube": np.zeros(CUBE_SHAPE, np.int32)}, "cube must be a numpy int16 array"),
        ({"cube": np.zeros((2, 8, 16, 9, 2), np.int16)}, r"cube shape .* differs from the rig's"),
        ({"cube": [1, 2]}, "cube must be a numpy int16 array, got list"),
        ({"points": np.zeros((5, 3), np.float32)}, r"points must be a float array \(N, 4\)"),
        ({"points": np.zeros((5, 4), np.int32)}, "points must be floating point"),
        ({"radar_time_ns": 1.5}, "radar_time_ns = 1.5 is not an integer"),
        ({"sensor_time": -1}, "sensor_time = -1 is not an integer"),
        ({"frame_counter": 2**32}, "frame_counter = 4294967296 is not an integer"),
        ({"lidar_time_ns": True}, "lidar_time_ns = True is not an integer"),
        ({"extra": {"bad name": 1}}, "extra name 'bad name' must be"),
        ({"extra": {"x": "text"}}, "extra 'x' = 'text' is not a bool, int or float"),
        ({"extra": [1]}, "extra must be a dict"),
    ],
)
def test_bad_frames_are_refused(
    tmp_path: Path, small_rig: RigConfig, change: dict, message: str
) -> None:
    writer = new_writer(tmp_path / "d.zarr", small_rig)
    with pytest.raises(DatasetError, match=message), writer.sequence_writer("s", "src") as sw:
        sw.append(**(frame(0, 0) | change))
    assert visible_sequences(tmp_path / "d.zarr") == []
    assert not any((tmp_path / "d.zarr" / "sequences").glob(".tmp-*"))


def test_frame_to_frame_consistency(tmp_path: Path, small_rig: RigConfig) -> None:
    writer = new_writer(tmp_path / "d.zarr", small_rig)
    with (
        pytest.raises(DatasetError, match="times go backwards"),
        writer.sequence_writer("s", "src") as sw,
    ):
        sw.append(**frame(0, 1))
        sw.append(**frame(0, 0))
    with (
        pytest.raises(DatasetError, match="extra names .* differ"),
        writer.sequence_writer("t", "src") as sw,
    ):
        sw.append(**frame(0, 0), extra={"a": 1.0})
        sw.append(**frame(0, 1), extra={"b": 1.0})
    with (
        pytest.raises(DatasetError, match="is not int64 like the first"),
        writer.sequence_writer("u", "src") as sw,
    ):
        sw.append(**frame(0, 0), extra={"a": 1})
        sw.append(**frame(0, 1), extra={"a": 1.5})
    assert visible_sequences(tmp_path / "d.zarr") == []


def test_writer_misuse(tmp_path: Path, small_rig: RigConfig) -> None:
    writer = new_writer(tmp_path / "d.zarr", small_rig)
    sw = writer.sequence_writer("s", "src")
    with pytest.raises(DatasetError, match=r"append\(\) outside its context manager"):
        sw.append(**frame(0, 0))
    with pytest.raises(DatasetError, match="has no frames"), writer.sequence_writer("empty", "src"):
        pass
    with pytest.raises(DatasetError, match="source must be non-empty text"):
        writer.sequence_writer("s", "")
    with pytest.raises(DatasetError, match="expected_frames -1"):
        writer.sequence_writer("s", "src", expected_frames=-1)
    write_seq(writer, "done", 1)
    with pytest.raises(DatasetError, match="'done' is already complete"):
        writer.sequence_writer("done", "src")
    with writer.sequence_writer("open", "src") as open_writer:
        open_writer.append(**frame(0, 0))
        with pytest.raises(DatasetError, match="already being written"):
            writer.sequence_writer("open", "src")
        with pytest.raises(DatasetError, match="cannot finalize while"):
            writer.finalize({"done": "train", "open": "val"}, {})
    with pytest.raises(DatasetError, match="entered once only"), open_writer:
        pass


def test_finalize_checks_splits_and_report(tmp_path: Path, small_rig: RigConfig) -> None:
    writer = new_writer(tmp_path / "d.zarr", small_rig)
    write_seq(writer, "a", 2)
    with pytest.raises(DatasetError, match=r"no split given for the sequences \['a'\]"):
        writer.finalize({}, {})
    with pytest.raises(DatasetError, match=r"never written: \['ghost'\]"):
        writer.finalize({"a": "train", "ghost": "val"}, {})
    for bad in ("../x", "a/b", "", 3):
        with pytest.raises(DatasetError, match="is not a split name"):
            writer.finalize({"a": bad}, {})  # type: ignore[dict-item]
    assert zarr.open_group(tmp_path / "d.zarr" / "sequences" / "a", mode="r").attrs["split"] is None
    with pytest.raises(DatasetError, match="cannot be stored as JSON"):
        writer.finalize({"a": "train"}, {"when": object()})
    with pytest.raises(DatasetError, match="not a finite number"):
        writer.finalize({"a": "train"}, {"rate": float("nan")})
    writer.finalize({"a": "train"}, {"counts": np.array([1, 2]), "n": np.int64(3)})
    assert open_dataset(tmp_path / "d.zarr").record["ingest_report"] == {"counts": [1, 2], "n": 3}


def test_bad_rig_or_sources(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"sources/0/sha256"):
        DatasetWriter(
            tmp_path / "d.zarr",
            rig=small_rig_config(),
            sync=SyncConfig(),
            split=SplitConfig(),
            sources=[{"path": "x", "format": "mcap", "size_bytes": 1, "sha256": "nothex"}],
        )
    huge = RigConfig(radar=RadarConfig(n_range=65536, n_doppler=65536))
    writer = new_writer(tmp_path / "e.zarr", huge)
    with pytest.raises(DatasetError, match="elements per frame"):
        writer.sequence_writer("s", "src")


def test_exception_inside_the_context_leaves_no_sequence(
    tmp_path: Path, small_rig: RigConfig
) -> None:
    path = tmp_path / "d.zarr"
    writer = new_writer(path, small_rig)
    with (
        pytest.raises(RuntimeError, match="decoder crashed"),
        writer.sequence_writer("s", "src") as sw,
    ):
        for i in range(18):
            sw.append(**frame(0, i))
        raise RuntimeError("decoder crashed")
    assert [p.name for p in (path / "sequences").iterdir()] == ["zarr.json"]
    assert writer.completed_sequences() == set()
    write_seq(writer, "s", 3)
    writer.finalize({"s": "train"}, {})
    assert validate_dataset(path) == []


KILLED_WRITER = """
import os
from support.store import SOURCES, frame, small_rig_config
from rdbev_data.config import SplitConfig, SyncConfig
from rdbev_data.store import DatasetWriter
writer = DatasetWriter({path!r}, rig=small_rig_config(), sync=SyncConfig(), split=SplitConfig(), sources=SOURCES)
with writer.sequence_writer("first", "src") as sw:
    for i in range(4):
        sw.append(**frame(0, i))
with writer.sequence_writer("second", "src") as sw:
    for i in range(17):
        sw.append(**frame(1, i))
    os._exit(9)  # killed mid-sequence: no clean-up runs
"""


def test_killed_writer_leaves_no_visible_sequence_and_a_rerun_completes(
    tmp_path: Path, small_rig: RigConfig
) -> None:
    path = tmp_path / "d.zarr"
    script = KILLED_WRITER.format(path=str(path))
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script)],
        capture_output=True,
        timeout=120,
        env=child_env(),
    )
    assert result.returncode == 9, result.stderr
    leftovers = [
        p.name for p in (path / "sequences").iterdir() if p.name.startswith(".tmp-second-")
    ]
    assert len(leftovers) == 1 and visible_sequences(path) == ["first"]
    with pytest.raises(DatasetError, match="not finalized"):
        open_dataset(path)
    assert zarr.open_group(path / "sequences", mode="r").attrs is not None
    writer = new_writer(path, small_rig)  # resume: removes the dead writer's leftovers
    assert writer.removed_leftovers == leftovers
    assert writer.completed_sequences() == {"first"}
    write_seq(writer, "second", 17, seq=1)
    writer.finalize({"first": "train", "second": "val"}, {})
    ds = open_dataset(path)
    assert ds.n_frames == 21 and ds.splits() == {"train": 4, "val": 17}
    np.testing.assert_array_equal(ds.sequence("second").cube(16), frame(1, 16)["cube"])
    assert validate_dataset(path) == []


def test_live_writers_temp_groups_are_kept(tmp_path: Path, small_rig: RigConfig) -> None:
    """A second writer (e.g. a worker process) must not delete a live writer's work."""
    path = tmp_path / "d.zarr"
    writer = new_writer(path, small_rig)
    live = path / "sequences" / ".tmp-busy-1"
    live.mkdir()
    (live / ".rdbev-writer.json").write_text(
        json.dumps({"host": socket.gethostname(), "pid": os.getppid()})
    )
    dead = path / "sequences" / ".tmp-dead-2"
    dead.mkdir()
    writer = new_writer(path, small_rig)
    assert writer.removed_leftovers == [".tmp-dead-2"] and live.exists() and not dead.exists()


def test_a_killed_index_writes_temp_file_is_removed(tmp_path: Path, small_rig: RigConfig) -> None:
    path = tmp_path / "d.zarr"
    new_writer(path, small_rig)
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # its pid is now free: a writer killed while writing the index
    stale = path / f".tmp-index.parquet-{gone.pid}"
    live = path / f".tmp-index.parquet-{os.getppid()}"
    stale.write_bytes(b"PAR1 half")
    live.write_bytes(b"PAR1 busy")
    writer = new_writer(path, small_rig)
    assert stale.name in writer.removed_leftovers and not stale.exists()
    assert live.exists() and live.name not in writer.removed_leftovers


def test_a_second_writer_keeps_an_open_sequence(tmp_path: Path, small_rig: RigConfig) -> None:
    path = tmp_path / "d.zarr"
    writer = new_writer(path, small_rig)
    with writer.sequence_writer("s", "src") as sw:
        for i in range(17):
            sw.append(**frame(0, i))
        assert new_writer(path, small_rig).removed_leftovers == []
    assert writer.completed_sequences() == {"s"}
    assert not (path / "sequences" / "s" / ".rdbev-writer.json").exists()
