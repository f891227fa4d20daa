"""Write -> read round trips, the index, and reading with plain zarr + pyarrow."""

from __future__ import annotations

import json
import multiprocessing
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.store import CUBE_SHAPE, GRID, SEQUENCES, SOURCES, frame, label_state

from rdbev_data import __version__
from rdbev_data.config import RigConfig, SplitConfig, SyncConfig, rig_to_dict
from rdbev_data.store import (
    FORMAT_VERSION,
    DatasetWriter,
    _layout,
    dataset_card,
    open_dataset,
    validate_dataset,
)


def test_read_back_equals_written(good_dataset: Path) -> None:
    ds = open_dataset(good_dataset)
    assert [s.id for s in ds.sequences()] == list(SEQUENCES)
    assert [s.id for s in ds.sequences("val")] == ["drive-0001"]
    for seq_id, (seq, n, split) in SEQUENCES.items():
        reader = ds.sequence(seq_id)
        assert (reader.n_frames, reader.split, reader.source) == (n, split, "logs/drive.mcap")
        frames = [frame(seq, i) for i in range(n)]
        np.testing.assert_array_equal(reader.radar_time_ns, [f["radar_time_ns"] for f in frames])
        np.testing.assert_array_equal(reader.lidar_time_ns, [f["lidar_time_ns"] for f in frames])
        np.testing.assert_array_equal(reader.radar_sensor_time, [f["sensor_time"] for f in frames])
        np.testing.assert_array_equal(
            reader.radar_frame_counter, [f["frame_counter"] for f in frames]
        )
        assert reader.radar_sensor_time.dtype == np.uint64
        np.testing.assert_allclose(reader.extra("missing_fraction"), [0.01 * i for i in range(n)])
        for i, f in enumerate(frames):
            cube = reader.cube(i)
            assert cube.dtype == np.int16 and cube.shape == CUBE_SHAPE
            np.testing.assert_array_equal(cube, f["cube"])
            np.testing.assert_array_equal(reader.points(i), f["points"])
            assert reader.points(i).dtype == np.float32
        np.testing.assert_array_equal(
            reader.cubes(1, 4), np.stack([f["cube"] for f in frames[1:4]])
        )
        np.testing.assert_array_equal(reader.cube(-1), frames[-1]["cube"])
        labels = reader.labels(GRID.res_m)
        assert labels.shape == (n, *GRID.shape) and labels.dtype == np.uint8
        np.testing.assert_array_equal(
            np.asarray(labels), np.stack([label_state(seq, i) for i in range(n)])
        )
        assert reader.labels("5.0")[2].shape == GRID.shape
        assert reader.label_attrs("5.0")["grid"]["height"] == GRID.height


def test_root_record(good_dataset: Path, small_rig: RigConfig) -> None:
    ds = open_dataset(good_dataset)
    rec = ds.record
    assert rec["format"] == "rdbev-dataset" and ds.format_version == FORMAT_VERSION == "1.0"
    assert rec["toolkit_version"] == __version__
    assert rec["rig"] == rig_to_dict(small_rig) and ds.rig == small_rig
    assert (
        rec["sync"]["anchor"] == "lidar"
        and rec["split"]["val_fraction"] == SplitConfig().val_fraction
    )
    assert rec["sources"] == SOURCES and rec["ingest_report"] == {"frames_paired": 25}
    assert rec["frames"] == 25 and rec["splits"] == {"train": 20, "val": 5}
    assert len(ds.dataset_id) == 36 and rec["complete"] is True
    assert ds.label_resolutions() == ["5.0"]


def test_index_rows(good_dataset: Path) -> None:
    table = open_dataset(good_dataset).index()
    assert table.column_names == [
        "frame", "sequence_id", "index", "split", "radar_time_ns", "lidar_time_ns",
        "offset_ns", "radar_frame_counter", "n_points", "source",
    ]  # fmt: skip
    rows = table.to_pylist()
    assert [r["frame"] for r in rows] == list(range(25))
    assert [r["index"] for r in rows] == list(range(20)) + list(range(5))
    assert [r["sequence_id"] for r in rows] == ["drive-0000"] * 20 + ["drive-0001"] * 5
    assert {r["split"] for r in rows[:20]} == {"train"} and {r["split"] for r in rows[20:]} == {
        "val"
    }
    for r in rows:
        f = frame(int(r["sequence_id"][-1]), r["index"])
        assert r["radar_time_ns"] == f["radar_time_ns"] and r["lidar_time_ns"] == f["lidar_time_ns"]
        assert r["offset_ns"] == f["radar_time_ns"] - f["lidar_time_ns"]
        assert r["radar_frame_counter"] == f["frame_counter"] and r["n_points"] == len(f["points"])
        assert r["source"] == "logs/drive.mcap"


def test_layout_on_disk(good_dataset: Path) -> None:
    """Dimension names, one-frame chunks, sharding with crc32c everywhere."""
    seq = zarr.open_group(good_dataset / "sequences" / "drive-0000", mode="r")
    cube = seq["radar/cube"]
    meta = json.loads((good_dataset / "sequences/drive-0000/radar/cube/zarr.json").read_text())
    assert meta["dimension_names"] == ["frame", "chirp", "rx", "range", "doppler", "complex"]
    (sharding,) = meta["codecs"]
    assert sharding["name"] == "sharding_indexed"
    assert sharding["configuration"]["chunk_shape"] == [1, *CUBE_SHAPE]
    assert meta["chunk_grid"]["configuration"]["chunk_shape"][0] == 16
    assert sharding["configuration"]["codecs"][-1]["name"] == "crc32c"
    assert sharding["configuration"]["index_codecs"][-1]["name"] == "crc32c"
    assert cube.shape == (20, *CUBE_SHAPE)
    for rel in ("radar/time_ns", "lidar/points", "lidar/offsets", "labels/5.0/state"):
        m = json.loads((good_dataset / "sequences/drive-0000" / rel / "zarr.json").read_text())
        assert m["codecs"][0]["configuration"]["codecs"][-1]["name"] == "crc32c", rel
        assert m["dimension_names"], rel
    assert len(list((good_dataset / "sequences/drive-0000/radar/cube/c").rglob("*"))) >= 2


def test_plain_zarr_and_pyarrow_read_the_documented_layout(good_dataset: Path) -> None:
    """Only the documented layout, no rdbev import: what another team would do."""
    root = zarr.open_group(good_dataset, mode="r")
    record = root.attrs["rdbev"]
    assert record["format"] == "rdbev-dataset"
    index = pq.read_table(good_dataset / "index.parquet").to_pylist()
    row = index[23]
    seq = root[f"sequences/{row['sequence_id']}"]
    assert seq.attrs["split"] == row["split"] and seq.attrs["n_frames"] == 5
    i = row["index"]
    assert int(seq["radar/time_ns"][i]) == row["radar_time_ns"]
    offsets = seq["lidar/offsets"][:]
    points = seq["lidar/points"][offsets[i] : offsets[i + 1]]
    expected = frame(1, i)
    np.testing.assert_array_equal(points, expected["points"])
    np.testing.assert_array_equal(seq["radar/cube"][i], expected["cube"])
    np.testing.assert_array_equal(seq["labels/5.0/state"][i], label_state(1, i))


def test_card_loading_snippet_runs_without_rdbev(good_dataset: Path) -> None:
    card = dataset_card(open_dataset(good_dataset))
    code = card.split("```python\n")[1].split("```")[0]
    assert len(code.strip().splitlines()) == 5
    check = f"{code}\nassert cube.shape == {CUBE_SHAPE!r} and points.shape[1] == 4 and index.num_rows == 25\n"
    guard = "import sys; sys.modules['rdbev_data'] = None\n"  # make any rdbev import fail
    result = subprocess.run(
        [sys.executable, "-c", guard + check],
        cwd=good_dataset.parent,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr


def test_readers_are_picklable_and_fork_safe(good_dataset: Path) -> None:
    ds = open_dataset(good_dataset)
    reader = ds.sequence("drive-0000")
    reader.cube(0)  # opens arrays in the parent before forking
    clone = pickle.loads(pickle.dumps(reader))
    np.testing.assert_array_equal(clone.cube(5), frame(0, 5)["cube"])
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(2) as pool:
        sums = pool.map(_cube_sum, [(reader, i) for i in range(4)])
    assert sums == [int(frame(0, i)["cube"].astype(np.int64).sum()) for i in range(4)]


def _cube_sum(args: tuple[object, int]) -> int:
    reader, i = args
    return int(reader.cube(i).astype(np.int64).sum())  # type: ignore[attr-defined]


@pytest.fixture
def tiny_shards(monkeypatch: pytest.MonkeyPatch) -> None:
    """Shards of a few rows, so short sequences cross many shard boundaries."""
    monkeypatch.setattr(_layout, "CUBE_FRAMES_PER_SHARD", 3)
    monkeypatch.setattr(_layout, "SCALAR_FRAMES_PER_CHUNK", 2)
    monkeypatch.setattr(_layout, "SCALAR_CHUNKS_PER_SHARD", 2)
    monkeypatch.setattr(_layout, "POINTS_PER_CHUNK", 8)
    monkeypatch.setattr(_layout, "POINT_CHUNKS_PER_SHARD", 2)


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n_frames=st.integers(1, 11),
    expected=st.none() | st.integers(0, 14),
    points=st.lists(st.integers(0, 40), min_size=11, max_size=11),
)
def test_round_trip_across_shard_boundaries(
    tmp_path_factory: pytest.TempPathFactory,
    small_rig: RigConfig,
    tiny_shards: None,
    n_frames: int,
    expected: int | None,
    points: list[int],
) -> None:
    """Any frame count, with or without (wrong) expected_frames, any points per frame."""
    path = tmp_path_factory.mktemp("rt") / "rt.zarr"
    writer = DatasetWriter(
        path, rig=small_rig, sync=SyncConfig(), split=SplitConfig(), sources=SOURCES
    )
    rng = np.random.default_rng(n_frames)
    cubes = rng.integers(-5, 5, (n_frames, *CUBE_SHAPE)).astype(np.int16)
    clouds = [rng.normal(size=(points[i], 4)).astype(np.float32) for i in range(n_frames)]
    with writer.sequence_writer("s", "src", expected_frames=expected) as seq:
        for i in range(n_frames):
            seq.append(cubes[i], 10 * i, i, i, clouds[i], 10 * i + 1)
    writer.finalize({"s": "train"}, {})
    reader = open_dataset(path).sequence("s")
    np.testing.assert_array_equal(reader.cubes(0, n_frames), cubes)
    np.testing.assert_array_equal(reader.lidar_offsets, np.r_[0, np.cumsum(points[:n_frames])])
    for i in range(n_frames):
        np.testing.assert_array_equal(reader.points(i), clouds[i])
    assert validate_dataset(path) == []
