"""validate_dataset and corruption detection: every problem is found and named."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import zarr
from support.store import flip_byte_in_chunk

from rdbev_data.errors import DatasetError, DatasetNotFoundError
from rdbev_data.store import DatasetCorruptError, consolidate, open_dataset, validate_dataset

SEQ0 = "sequences/drive-0000"


def edit_attrs(node: Path, change: Callable[[dict], None]) -> None:
    meta_path = node / "zarr.json"
    meta = json.loads(meta_path.read_text())
    change(meta["attributes"])
    meta_path.write_text(json.dumps(meta))


def test_good_dataset_is_valid(good_dataset: Path) -> None:
    assert validate_dataset(good_dataset) == []
    assert validate_dataset(good_dataset, check_data=False) == []


def test_flipped_byte_in_a_cube_is_found_and_named(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    flip_byte_in_chunk(path / SEQ0 / "radar/cube/c/0/0/0/0/0/0", chunk=5, chunks_per_shard=16)
    problems = validate_dataset(path)
    assert problems == [f"{SEQ0}/radar/cube: frame 5 (chunk 5): crc32c checksum mismatch"]
    assert validate_dataset(path, check_data=False) == []
    reader = open_dataset(path).sequence("drive-0000")
    reader.cube(4)
    reader.cube(6)
    with pytest.raises(
        DatasetCorruptError,
        match=r"drive-0000/radar/cube frame 5 is corrupt: crc32c checksum mismatch",
    ):
        reader.cube(5)
    with pytest.raises(DatasetCorruptError, match=r"radar/cube frame 5 is corrupt"):
        reader.cubes(0, 16)
    with pytest.raises(DatasetError, match="re-download the dataset"):
        np.asarray(reader.cube_array())


def test_flipped_byte_in_points_labels_and_scalars(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    flip_byte_in_chunk(path / SEQ0 / "lidar/points/c/0/0", chunk=0, chunks_per_shard=4)
    flip_byte_in_chunk(path / SEQ0 / "labels/5.0/state/c/0/0/0", chunk=3, chunks_per_shard=64)
    flip_byte_in_chunk(path / SEQ0 / "radar/time_ns/c/0", chunk=0, chunks_per_shard=16)
    problems = validate_dataset(path)
    n_points = zarr.open_array(path / SEQ0 / "lidar/points", mode="r").shape[0]
    assert problems == [
        f"{SEQ0}/radar/time_ns: frames 0..19 (chunk 0): crc32c checksum mismatch",
        f"{SEQ0}/lidar/points: rows 0..{n_points - 1} (chunk 0): crc32c checksum mismatch",
        f"{SEQ0}/labels/5.0/state: frame 3 (chunk 3): crc32c checksum mismatch",
    ]
    reader = open_dataset(path).sequence("drive-0000")
    with pytest.raises(DatasetCorruptError, match="lidar/points frame 2 is corrupt"):
        reader.points(2)
    with pytest.raises(DatasetCorruptError, match=r"labels/5.0/state frame 3 is corrupt"):
        reader.labels("5.0")[0:8]
    with pytest.raises(DatasetCorruptError, match="radar/time_ns frame 0 is corrupt"):
        _ = reader.radar_time_ns


def test_corrupt_shard_index_is_found(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    shard = path / SEQ0 / "radar/cube/c/0/0/0/0/0/0"
    data = bytearray(shard.read_bytes())
    data[-10] ^= 0xFF
    shard.write_bytes(bytes(data))
    problems = validate_dataset(path)
    assert problems[0] == f"{SEQ0}/radar/cube: frame 0 (chunk 0): crc32c checksum mismatch"
    assert problems[-1] == f"{SEQ0}/radar/cube: 6 more corrupt chunks"
    with pytest.raises(DatasetCorruptError, match="radar/cube frame 0 is corrupt"):
        open_dataset(path).sequence("drive-0000").cube(0)


def test_shape_mismatch_is_reported(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    zarr.open_array(path / "sequences/drive-0001/radar/time_ns", mode="r+").resize((4,))
    consolidate(path)
    problems = validate_dataset(path)
    assert "sequences/drive-0001/radar/time_ns: 4 rows, expected 5 for 5 frames" in problems
    with pytest.raises(DatasetError, match="radar/time_ns has 4 rows, expected 5"):
        _ = open_dataset(path).sequence("drive-0001").radar_time_ns


def test_bad_records_are_reported_with_names(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    edit_attrs(path, lambda a: a["rdbev"]["sources"][0].update(sha256="xyz"))
    edit_attrs(path / SEQ0, lambda a: a.pop("source"))
    edit_attrs(path / SEQ0 / "labels/5.0", lambda a: a["grid"].update(height=-1))
    problems = validate_dataset(path)
    assert any(
        p.startswith("dataset record: sources/0/sha256: 'xyz' does not match") for p in problems
    )
    assert (
        f"{SEQ0}: (record): 'source' is a required property (schema sequence.schema.json)"
        in problems
    )
    assert any(
        p.startswith(f"{SEQ0}/labels/5.0: grid/height: -1 is less than the minimum")
        for p in problems
    )
    with pytest.raises(
        DatasetError, match="the dataset record is malformed .*sha256.*; run `rdbev validate`"
    ):
        open_dataset(path)


def test_array_and_offset_problems(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    shutil.rmtree(path / SEQ0 / "radar/frame_counter")
    offsets = zarr.open_array(path / SEQ0 / "lidar/offsets", mode="r+")
    offsets[3] = 10**6
    zarr.open_array(path / SEQ0 / "labels/5.0/state", mode="r+")[2, 0, 0] = 7
    consolidate(path)
    problems = validate_dataset(path)
    assert f"{SEQ0}/radar/frame_counter: missing" in problems
    assert any(p.startswith(f"{SEQ0}/lidar/offsets: must rise from 0 to") for p in problems)
    assert f"{SEQ0}/labels/5.0/state: frame 2 holds state 7, not a label state (0..3)" in problems
    assert (
        "index.parquet rows of 'drive-0000': n_points differs from the arrays (first at index 2)"
        in problems
    )


def test_label_grid_mismatch(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    edit_attrs(path / SEQ0 / "labels/5.0", lambda a: a["grid"].update(height=13))
    problems = validate_dataset(path)
    assert f"{SEQ0}/labels/5.0: grid height/width (13, 16) should be (12, 16)" in problems
    assert (
        f"{SEQ0}/labels/5.0/state: shape (20, 12, 16) should be (20, 13, 16) (n_frames, grid)"
        in problems
    )


def test_index_problems(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    table = pq.read_table(path / "index.parquet")
    times = table.column("radar_time_ns").to_numpy().copy()
    times[3] += 1
    table = table.set_column(4, "radar_time_ns", pa.array(times))
    pq.write_table(
        table.set_column(0, "frame", table.column("frame").cast(pa.int32())), path / "index.parquet"
    )
    problems = validate_dataset(path)
    assert problems == [
        "index.parquet: column 'frame' has type int32, expected int64 (schema index.schema.json)"
    ]
    pq.write_table(table, path / "index.parquet")
    assert validate_dataset(path) == [
        "index.parquet rows of 'drive-0000': radar_time_ns differs from the arrays (first at index 3)",
    ]
    pq.write_table(table.slice(0, 22), path / "index.parquet")
    assert "index.parquet: 2 rows for sequence 'drive-0001', it has 5 frames" in validate_dataset(
        path
    )
    (path / "index.parquet").unlink()
    assert validate_dataset(path) == [
        "index.parquet: index.parquet is missing: rerun the ingest to finalize the dataset"
    ]
    with pytest.raises(DatasetError, match="index.parquet is missing"):
        open_dataset(path).index()


def test_leftovers_and_stale_consolidated_metadata(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    zarr.open_group(path / "sequences" / ".tmp-drive-0002-99", mode="w")
    zarr.open_group(path / "sequences" / "stray", mode="w")
    problems = validate_dataset(path)
    assert (
        "sequences/.tmp-drive-0002-99: leftover of an interrupted writer; rerun the ingest or remove it"
        in problems
    )
    assert "sequences/stray: not listed in the dataset record" in problems
    assert any(
        "consolidated metadata is stale (1 nodes missing" in p and "'sequences/stray'" in p
        for p in problems
    )
    shutil.rmtree(path / "sequences" / "drive-0001")
    assert "sequences/drive-0001: listed in the dataset record but missing" in validate_dataset(
        path
    )


def test_not_a_dataset(tmp_path: Path) -> None:
    with pytest.raises(DatasetNotFoundError, match="no dataset at .*nothing"):
        validate_dataset(tmp_path / "nothing")
    zarr.open_group(tmp_path / "plain.zarr", mode="w", attributes={"other": 1})
    assert validate_dataset(tmp_path / "plain.zarr") == [
        "not an rdbev dataset: the root group has no attributes['rdbev'] with format 'rdbev-dataset'"
    ]


def test_unfinished_and_future_datasets(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    edit_attrs(path, lambda a: a["rdbev"].update(complete=False))
    assert validate_dataset(path) == [
        "dataset record: the dataset is not finalized (interrupted ingest): rerun the ingest"
    ]
    edit_attrs(path, lambda a: a["rdbev"].update(complete=True, format_version="2.0"))
    assert validate_dataset(path)[-1] == "dataset record: format_version '2.0' is not 1.x"
