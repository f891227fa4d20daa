"""write_labels, label lookup, and open_dataset / SequenceReader error branches."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zarr
from support.store import GRID, label_attrs, label_state

from rdbev_data.config import GridSpec
from rdbev_data.errors import DatasetError, DatasetNotFoundError, LabelError
from rdbev_data.store import (
    consolidate,
    open_dataset,
    parse_label_key,
    parse_storage_options,
    validate_dataset,
    write_labels,
)

SEQ = "drive-0001"  # 5 frames


def states(n: int, grid: GridSpec = GRID, value: int | None = None) -> Iterator[np.ndarray]:
    for i in range(n):
        yield np.full(grid.shape, value, np.uint8) if value is not None else label_state(1, i, grid)


def test_labels_at_a_second_resolution(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    grid = GridSpec(res_m=10.0)
    ds = open_dataset(path)
    with pytest.raises(
        LabelError,
        match=r"no labels at resolution '10.0' for sequence 'drive-0001'; run `rdbev labels DATASET --res 10.0`",
    ):
        ds.sequence(SEQ).labels(10)
    write_labels(path, SEQ, "10.0", states(5, grid), label_attrs(grid))
    reader = open_dataset(path).sequence(SEQ)
    assert reader.label_resolutions() == ["5.0", "10.0"]
    np.testing.assert_array_equal(reader.labels(10.0)[4], label_state(1, 4, grid))
    attrs = reader.label_attrs("10.0")
    assert attrs["complete"] is True and attrs["n_frames"] == 5 and attrs["res"] == "10.0"
    assert attrs["label_config"] == {"ground": "height"} and attrs["toolkit_version"]
    ds = open_dataset(path)
    assert ds.label_resolutions() == ["5.0"] and ds.label_coverage() == {"5.0": 2, "10.0": 1}
    assert any("consolidated metadata is stale" in p for p in validate_dataset(path))
    consolidate(path)
    assert validate_dataset(path) == []


def test_existing_labels_need_overwrite(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    with pytest.raises(
        LabelError,
        match=r"labels at resolution '5.0' already exist for sequence 'drive-0001'; pass overwrite=True",
    ):
        write_labels(path, SEQ, "5.0", states(5), label_attrs())
    write_labels(path, SEQ, "5.0", states(5, value=3), label_attrs(), overwrite=True)
    assert int(np.asarray(open_dataset(path).sequence(SEQ).labels("5.0")).min()) == 3
    assert sorted(p.name for p in (path / "sequences" / SEQ / "labels").iterdir()) == [
        "5.0",
        "zarr.json",
    ]


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"seq_id": "../x"}, DatasetError, "invalid sequence id '../x'"),
        ({"seq_id": "ghost"}, DatasetError, "no complete sequence 'ghost' to label"),
        ({"res_key": "0.350"}, LabelError, "invalid label key '0.350': write it as '0.35'"),
        ({"res_key": "fine"}, LabelError, "invalid label resolution 'fine'"),
        (
            {"res_key": "10.0"},
            LabelError,
            "grid res_m 5.0 does not match the resolution key '10.0'",
        ),
        ({"attrs": {"grid": {"res_m": 5.0}}}, LabelError, "'height' is a required property"),
        ({"attrs": "grid"}, LabelError, "attrs must be a dict"),
        ({"attrs": {**label_attrs(), "when": object()}}, LabelError, "cannot be stored as JSON"),
        ({"states": states(4)}, LabelError, "4 frames given, the sequence has 5"),
        ({"states": states(6)}, LabelError, "more than 5 frames given"),
        ({"states": states(5, value=4)}, LabelError, "frame 0: state value 4 is not a label state"),
        (
            {"states": [np.zeros((3, 3), np.uint8)]},
            LabelError,
            r"state shape \(3, 3\) differs from the grid's \(12, 16\)",
        ),
        (
            {"states": [np.zeros(GRID.shape, np.int64)]},
            LabelError,
            "state must be a uint8 array, got int64",
        ),
        ({"location": "https://host/d.zarr"}, DatasetError, "only local datasets can be written"),
    ],
)
def test_write_labels_errors(
    dataset_copy: Callable[[], Path], kwargs: dict, error: type, message: str
) -> None:
    path = dataset_copy()
    args = {
        "location": path,
        "seq_id": SEQ,
        "res_key": "5.0",
        "states": states(5),
        "attrs": label_attrs(),
        "overwrite": True,
    } | kwargs
    before = (path / "sequences" / SEQ / "labels/5.0/zarr.json").read_text()
    with pytest.raises(error, match=message):
        write_labels(**args)
    labels_dir = path / "sequences" / SEQ / "labels"
    assert not [p for p in labels_dir.iterdir() if p.name.startswith(".")]
    assert (labels_dir / "5.0/zarr.json").read_text() == before
    assert validate_dataset(path, check_data=False) == []


def test_dead_label_writer_leftovers_are_removed(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    grid = GridSpec(res_m=10.0)
    leftover = path / "sequences" / SEQ / "labels" / ".tmp-10.0-424242"
    zarr.open_group(leftover, mode="w")
    assert any(".tmp-10.0-424242: leftover" in p for p in validate_dataset(path, check_data=False))
    write_labels(path, SEQ, "10.0", states(5, grid), label_attrs(grid))
    assert not leftover.exists()


def test_parse_label_key() -> None:
    assert parse_label_key(0.35) == parse_label_key("0.35") == parse_label_key("0.350") == "0.35"
    assert parse_label_key(0.5) == "0.5" and parse_label_key(1) == "1.0"
    with pytest.raises(LabelError, match=r"expected metres in \(0, 1000\)"):
        parse_label_key(-1)


def test_open_errors(tmp_path: Path, dataset_copy: Callable[[], Path]) -> None:
    with pytest.raises(
        DatasetNotFoundError, match=r"no dataset at '.*missing.zarr': check the path"
    ):
        open_dataset(tmp_path / "missing.zarr")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetNotFoundError, match=r"the folder has no zarr.json"):
        open_dataset(tmp_path / "empty")
    zarr.open_group(tmp_path / "plain.zarr", mode="w")
    with pytest.raises(DatasetError, match="not an rdbev dataset .* make one with `rdbev ingest`"):
        open_dataset(tmp_path / "plain.zarr")
    with pytest.raises(DatasetError, match="storage options .* apply to URLs only"):
        open_dataset(tmp_path / "plain.zarr", {"anon": True})
    path = dataset_copy()
    meta = json.loads((path / "zarr.json").read_text())
    meta["attributes"]["rdbev"]["format_version"] = "2.0"
    (path / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(
        DatasetError, match=r"format_version '2.0' is not supported .* upgrade rdbev"
    ):
        open_dataset(path)


def test_untrusted_records_are_checked_before_use(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    meta = json.loads((path / "zarr.json").read_text())
    meta["attributes"]["rdbev"]["sequences"][0]["id"] = "../../etc"
    (path / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="the dataset record is malformed"):
        open_dataset(path)


def test_absurd_sizes_are_refused(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    offsets = zarr.open_array(path / "sequences" / SEQ / "lidar/offsets", mode="r+")
    points = zarr.open_array(path / "sequences" / SEQ / "lidar/points", mode="r+")
    points.resize((20_000_000, 4))  # metadata only: no data written
    offsets[:] = np.array([0, 0, 20_000_000, 20_000_000, 20_000_000, 20_000_000])
    with pytest.raises(
        DatasetError, match="a frame of 20000000 points, more than the limit 10000000"
    ):
        open_dataset(path).sequence(SEQ).points(1)
    cube = zarr.open_array(path / "sequences" / SEQ / "radar/cube", mode="r+")
    cube.resize((5, 2, 8, 70_000, 8, 2))
    with pytest.raises(DatasetError, match="cube shape .* is not .* within the limits"):
        open_dataset(path).sequence(SEQ).cube(0)


def test_reader_lookups(good_dataset: Path) -> None:
    ds = open_dataset(good_dataset)
    with pytest.raises(
        DatasetError, match="no sequence 'nope'; known sequences: drive-0000, drive-0001"
    ):
        ds.sequence("nope")
    with pytest.raises(DatasetError, match="invalid sequence id"):
        ds.sequence("../drive-0000")
    reader = ds.sequence(SEQ)
    with pytest.raises(IndexError, match="frame 5 out of range for 5 frames"):
        reader.cube(5)
    with pytest.raises(IndexError, match=r"frames 3..9 out of range"):
        reader.cubes(3, 9)
    with pytest.raises(TypeError, match="frame index must be an int"):
        reader.points(1.0)  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="has no extra 'x'; it has \\['missing_fraction'\\]"):
        reader.extra("x")
    assert "drive-0001" in repr(reader) and "frames=25" in repr(ds)
    labels = reader.labels("5.0")
    assert len(labels) == 5 and labels.ndim == 3 and [f.shape for f in labels] == [GRID.shape] * 5


def test_parse_storage_options() -> None:
    assert parse_storage_options(["anon=true", "n=3", "region=eu-west-1", 'kw={"a": 1}']) == {
        "anon": True, "n": 3, "region": "eu-west-1", "kw": {"a": 1}
    }  # fmt: skip
    with pytest.raises(DatasetError, match="storage option 'anon' is not KEY=VALUE"):
        parse_storage_options(["anon"])
