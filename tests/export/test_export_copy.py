"""`export_dataset`: the Zarr v2 copy read back with plain zarr and pyarrow, subsets,
the v3 subset copy, streaming and atomic replacement."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr
from support.export import (
    SEQUENCES,
    children,
    dims,
    node_array,
    node_group,
    open_copy,
    read,
    root_record,
)
from support.http_servers import Server

import rdbev_data.export as export_mod
from rdbev_data.export import ExportReport, export_dataset
from rdbev_data.store import SEQUENCE_ARRAYS, CheckedArray, open_dataset, validate_dataset

ARRAYS = (*SEQUENCE_ARRAYS, "extra/missing_fraction", "extra/partial")


def source_arrays(src: Path, seq_id: str) -> dict[str, zarr.Array]:
    """Every array of a source sequence, opened with plain zarr (v3)."""
    group = node_group(open_copy(src, 3), f"sequences/{seq_id}")
    return {
        name: node for name, node in group.members(max_depth=None) if isinstance(node, zarr.Array)
    }


def v2_files(out: Path, name: str) -> list[Path]:
    return sorted(out.rglob(name))


def test_v2_copy_equals_the_dataset(source_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy.zarr"
    report = export_dataset(source_dataset, out)
    assert isinstance(report, ExportReport)
    assert report.sequences == ["a", "b", "c"] and report.frames == 28 and report.zarr_format == 2
    assert report.splits == {"train": 24, "val": 4}
    assert report.resolutions == {"a": ["4.0", "5.0"], "b": ["4.0", "5.0"], "c": ["5.0"]}
    assert report.arrays == 9 * 3 + 5 and report.bytes_written > 0
    assert json.loads(json.dumps(report.to_dict()))["out"] == str(out)

    copy = open_copy(out)
    ds = open_dataset(source_dataset)
    record = root_record(copy)
    note = record.pop("exported_from")
    assert record == ds.record
    assert note["dataset_id"] == ds.dataset_id and note["location"] == ds.location
    assert note["zarr_format"] == 2 and note["checksums"] is None and note["sharded"] is False
    assert note["selection"] == {
        "split": None,
        "sequences": None,
        "resolutions": report.resolutions,
    }

    compared = 0
    for seq_id in SEQUENCES:
        reader = ds.sequence(seq_id)
        seq_group = node_group(copy, f"sequences/{seq_id}")
        assert dict(seq_group.attrs) == reader.attrs
        originals = source_arrays(source_dataset, seq_id)
        assert set(originals) == {
            *ARRAYS,
            *(f"labels/{k}/state" for k in report.resolutions[seq_id]),
        }
        for name, original in originals.items():
            copied = node_array(copy, f"sequences/{seq_id}/{name}")
            assert isinstance(copied, zarr.Array) and copied.metadata.zarr_format == 2
            assert copied.dtype == original.dtype and copied.shape == original.shape, name
            np.testing.assert_array_equal(copied[...], original[...], err_msg=f"{seq_id}/{name}")
            attrs = dict(copied.attrs)
            assert attrs.pop("_ARRAY_DIMENSIONS") == dims(original), name
            assert attrs == dict(original.attrs), name
            compared += 1
        for key in report.resolutions[seq_id]:
            assert node_group(
                copy, f"sequences/{seq_id}/labels/{key}"
            ).attrs.asdict() == reader.label_attrs(key)
    assert compared == report.arrays

    # The arrays the readers hand out agree too (points per frame, labels).
    reader = ds.sequence("a")
    offsets = read(copy, "sequences/a/lidar/offsets")
    for i in (0, 3, 20):
        np.testing.assert_array_equal(
            read(copy, "sequences/a/lidar/points")[offsets[i] : offsets[i + 1]], reader.points(i)
        )
    assert offsets[4] == offsets[3]  # frame 3 has no points
    np.testing.assert_array_equal(
        read(copy, "sequences/b/labels/4.0/state"), reader_labels(ds, "b", "4.0")
    )
    assert read(copy, "sequences/a/radar/sensor_time").min() >= 2**63

    index = pq.read_table(out / "index.parquet")
    assert index.equals(ds.index())


def reader_labels(ds: Any, seq_id: str, key: str) -> np.ndarray:
    labels = ds.sequence(seq_id).labels(key)
    assert isinstance(labels, CheckedArray)
    return labels[:]


def test_v2_metadata_is_plain_v2(source_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy.zarr"
    export_dataset(source_dataset, out)
    assert not v2_files(out, "zarr.json"), "a Zarr v2 copy must hold no v3 metadata"
    zarrays = v2_files(out, ".zarray")
    assert len(zarrays) == 32
    for path in zarrays:
        meta = json.loads(path.read_text())
        rel = path.parent.relative_to(out).as_posix()
        assert meta["zarr_format"] == 2, rel
        cname = "lz4" if meta["dtype"] in ("<i2", "<f4") else "zstd"
        assert meta["compressor"]["id"] == "blosc" and meta["compressor"]["cname"] == cname, rel
        assert meta["filters"] is None and "crc32c" not in path.read_text(), rel
        if rel.endswith(("radar/cube", "state")):
            assert meta["chunks"][0] == 1 and meta["chunks"][1:] == meta["shape"][1:], rel
    # One chunk file per frame of the cubes, nothing else in the folder.
    cube_dir = out / "sequences/a/radar/cube"
    assert sorted(p.name for p in cube_dir.iterdir()) == sorted(
        [".zarray", ".zattrs", *(f"{i}.0.0.0.0.0" for i in range(21))]
    )
    consolidated = json.loads((out / ".zmetadata").read_text())["metadata"]
    assert "sequences/b/labels/5.0/state/.zarray" in consolidated
    group = zarr.open_consolidated(out, zarr_format=2)
    assert node_array(group, "sequences/c/radar/cube").shape == (3, 2, 8, 8, 4, 2)


def test_split_and_sequence_subsets(source_dataset: Path, tmp_path: Path) -> None:
    ds = open_dataset(source_dataset)
    out = tmp_path / "val.zarr"
    report = export_dataset(source_dataset, out, split="val", resolutions=["4"])
    assert report.sequences == ["b"] and report.frames == 4 and report.resolutions == {"b": ["4.0"]}
    copy = open_copy(out)
    assert children(copy, "sequences") == ["b"]
    assert children(copy, "sequences/b/labels") == ["4.0"]
    record = root_record(copy)
    assert [s["id"] for s in record["sequences"]] == ["b"]
    assert record["frames"] == 4 and record["splits"] == {"val": 4}
    assert record["exported_from"]["selection"]["split"] == "val"
    index = pq.read_table(out / "index.parquet")
    original = ds.index().filter(
        ds.index().column("sequence_id").to_numpy(zero_copy_only=False) == "b"
    )
    assert index.column_names == ds.index().column_names and index.schema == ds.index().schema
    assert index.column("frame").to_pylist() == [0, 1, 2, 3]
    assert index.drop_columns(["frame"]).equals(original.drop_columns(["frame"]))

    out = tmp_path / "ac.zarr"
    report = export_dataset(source_dataset, out, sequences=["c", "a", "c"], resolutions=[])
    assert report.sequences == ["a", "c"] and report.resolutions == {"a": [], "c": []}
    copy = open_copy(out)
    assert "labels" not in children(copy, "sequences/a")
    np.testing.assert_array_equal(
        read(copy, "sequences/c/radar/cube"), ds.sequence("c").cubes(0, 3)
    )
    index = pq.read_table(out / "index.parquet")
    assert index.column("sequence_id").to_pylist() == ["a"] * 21 + ["c"] * 3
    assert index.column("frame").to_pylist() == list(range(24))
    assert root_record(copy)["exported_from"]["selection"]["sequences"] == ["a", "c"]

    report = export_dataset(
        source_dataset, tmp_path / "train-a.zarr", split="train", sequences=["a"]
    )
    assert report.sequences == ["a"] and report.resolutions == {"a": ["4.0", "5.0"]}


def test_v3_subset_is_a_valid_dataset(source_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "train.zarr"
    report = export_dataset(source_dataset, out, zarr_format=3, split="train", resolutions=[5.0])
    assert report.sequences == ["a", "c"] and report.zarr_format == 3
    assert validate_dataset(out) == []
    copy, ds = open_dataset(out), open_dataset(source_dataset)
    assert copy.dataset_id == ds.dataset_id and copy.n_frames == 24
    assert copy.record["exported_from"]["checksums"] == "crc32c"
    assert [s.id for s in copy.sequences()] == ["a", "c"] and copy.label_resolutions() == ["5.0"]
    for seq_id in ("a", "c"):
        for name, original in source_arrays(source_dataset, seq_id).items():
            if name == "labels/4.0/state":
                continue
            copied = node_array(open_copy(out, 3), f"sequences/{seq_id}/{name}")
            assert copied.metadata.to_dict()["codecs"] == original.metadata.to_dict()["codecs"], (
                name
            )
            assert dims(copied) == dims(original)
            np.testing.assert_array_equal(copied[...], original[...], err_msg=name)


@pytest.mark.parametrize("zarr_format", [2, 3])
def test_streams_a_bounded_block_at_a_time(
    source_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, zarr_format: int
) -> None:
    """Reads never ask for more than one shard of rows (nor, in v2, more than
    BLOCK_BYTES), and the copy is still exact when blocks are smaller than shards."""
    cube_row = 2 * 8 * 8 * 4 * 2 * 2
    monkeypatch.setattr(export_mod, "BLOCK_BYTES", 3 * cube_row)
    reads: list[tuple[str, int]] = []
    original_getitem = CheckedArray.__getitem__

    def recording_getitem(self: CheckedArray, selection: Any) -> np.ndarray:
        data = original_getitem(self, selection)
        reads.append((self.array_path, data.nbytes if data.ndim else 0))
        if isinstance(selection, slice):
            shards = self.zarr_array.shards or self.zarr_array.chunks
            assert len(range(*selection.indices(len(self)))) <= shards[0], self.array_path
        return data

    monkeypatch.setattr(CheckedArray, "__getitem__", recording_getitem)
    out = tmp_path / "copy.zarr"
    export_dataset(source_dataset, out, zarr_format=zarr_format, sequences=["a"])
    cube_reads = [nbytes for path, nbytes in reads if path == "sequences/a/radar/cube"]
    if zarr_format == 2:
        assert len(cube_reads) == 7 and max(cube_reads) == 3 * cube_row  # 21 frames, 3 at a time
    else:
        assert len(cube_reads) == 2 and max(cube_reads) == 16 * cube_row  # whole shards
    monkeypatch.undo()
    copy = open_copy(out, zarr_format)
    np.testing.assert_array_equal(
        read(copy, "sequences/a/radar/cube"),
        open_dataset(source_dataset).sequence("a").cubes(0, 21),
    )


def test_overwrite_replaces_an_earlier_export(source_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy.zarr"
    export_dataset(source_dataset, out, sequences=["b"])
    report = export_dataset(source_dataset, out, sequences=["c"], overwrite=True)
    assert report.sequences == ["c"]
    copy = open_copy(out)
    assert children(copy, "sequences") == ["c"]
    export_dataset(source_dataset, out, zarr_format=3, sequences=["a"], overwrite=True)
    assert validate_dataset(out) == []
    empty = tmp_path / "empty"
    empty.mkdir()
    assert export_dataset(source_dataset, empty, sequences=["b"], overwrite=True).sequences == ["b"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.zarr", "empty"]


def test_failure_leaves_nothing_behind(
    source_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "copy.zarr"
    export_dataset(source_dataset, out, sequences=["b"])
    before = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    calls = 0
    original = export_mod._copy_array

    def failing_copy(*args: Any) -> None:
        nonlocal calls
        calls += 1
        if calls == 12:
            raise OSError(28, "No space left on device")
        original(*args)

    monkeypatch.setattr(export_mod, "_copy_array", failing_copy)
    with pytest.raises(OSError, match="No space left"):
        export_dataset(source_dataset, out, overwrite=True)
    calls = 0
    with pytest.raises(OSError, match="No space left"):
        export_dataset(source_dataset, tmp_path / "new.zarr")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.zarr"], (
        "temporary folder left behind"
    )
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == before


def test_leftovers_of_dead_exports_are_removed(source_dataset: Path, tmp_path: Path) -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    pid = int(dead.stdout)
    leftover = tmp_path / f".tmp-copy.zarr-{pid}"
    (leftover / "sequences").mkdir(parents=True)
    live = tmp_path / f".tmp-copy.zarr-{1}"  # pid 1 is alive: another export's work in progress
    live.mkdir()
    other = tmp_path / ".tmp-other.zarr-7"
    other.mkdir()
    export_dataset(source_dataset, tmp_path / "copy.zarr", sequences=["b"])
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".tmp-copy.zarr-1",
        ".tmp-other.zarr-7",
        "copy.zarr",
    ]


@pytest.mark.timeout(60)
def test_export_from_a_url(source_dataset: Path, tmp_path: Path) -> None:
    """A remote dataset (plain HTTP, no range requests) exports like a local one."""
    server = Server("http.server", source_dataset.parent, tmp_path / "www")
    try:
        url = server.url(source_dataset.name)
        out = tmp_path / "val.zarr"
        report = export_dataset(url, out, split="val")
        assert report.source == url and report.sequences == ["b"]
        copy = open_copy(out)
        assert root_record(copy)["exported_from"]["location"] == url
        reader = open_dataset(source_dataset).sequence("b")
        np.testing.assert_array_equal(read(copy, "sequences/b/radar/cube"), reader.cubes(0, 4))
        np.testing.assert_array_equal(
            read(copy, "sequences/b/labels/4.0/state"), reader.labels("4.0")[:]
        )
    finally:
        server.stop()
