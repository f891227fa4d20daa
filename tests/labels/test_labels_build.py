"""build_labels over a dataset: contents, record, idempotence, interruption, workers."""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr
from support.labels import SEQUENCES, SOURCES

from rdbev_data import __version__
from rdbev_data.config import GridSpec, LabelConfig, RigConfig, SplitConfig, SyncConfig
from rdbev_data.errors import ConfigError, DatasetNotFoundError, LabelError
from rdbev_data.labels import LABEL_ALGORITHM, FrameLabeler, build_labels, hfov_mask
from rdbev_data.sim import SequenceSim
from rdbev_data.store import (
    DatasetWriter,
    _appender,
    _direct_write,
    _fsops,
    _labels_io,
    _reader,
    open_dataset,
    write_labels,
)
from rdbev_data.store._direct import RowSource
from rdbev_data.store._direct_write import ShardWriter

from .reference import ref_label_frame

MakeDataset = Callable[..., Path]


def _labels(path: Path, res: str) -> dict[str, np.ndarray]:
    ds = open_dataset(path)
    return {info.id: np.asarray(ds.sequence(info.id).labels(res)[:]) for info in ds.sequences()}


def test_build_labels_writes_each_frames_states_and_the_record(labels_dataset: MakeDataset) -> None:
    path = labels_dataset()
    calls: list[tuple[str, int, int]] = []
    report = build_labels(path, 0.5, progress=lambda *a: calls.append(a))
    ds = open_dataset(path)
    assert ds.label_resolutions() == ["0.5"]
    grid = GridSpec(0.5)
    labeler = FrameLabeler(grid, ds.rig.radar, ds.rig.labels)
    for info in ds.sequences():
        reader = ds.sequence(info.id)
        states = np.asarray(reader.labels("0.5")[:])
        assert states.shape == (info.n_frames, 120, 152) and states.dtype == np.uint8
        for i in range(info.n_frames):
            np.testing.assert_array_equal(states[i], labeler.label(reader.points(i)))
        attrs = reader.label_attrs("0.5")
        assert attrs["algorithm"] == LABEL_ALGORITHM and attrs["toolkit_version"] == __version__
        assert attrs["grid"] == grid.to_dict() and attrs["complete"] is True
        assert attrs["label_config"] == {
            "ground": "height",
            "ground_z_m": -1.6,
            "plane_distance_m": 0.2,
            "bin_deg": 0.05,
            "occluded_occupied_observed": False,
        }
        assert attrs["radar"]["x_m"] == 1.2 and attrs["radar"]["hfov_deg"] == 64.0
        counts = np.bincount(states.ravel(), minlength=4)
        stats = attrs["stats"]
        assert stats["cells"] == dict(
            zip(("outside", "unknown", "free", "occupied"), counts.tolist(), strict=True)
        )
        assert stats["pos_frac"] == pytest.approx(counts[3] / (counts[2] + counts[3]), abs=1e-6)
        assert stats["observable_frac"] == pytest.approx(
            (counts[2] + counts[3]) / counts[1:].sum(), abs=1e-6
        )
        assert stats["unknown_frac"] == pytest.approx(counts[1] / counts[1:].sum(), abs=1e-6)
        assert stats["points"] == sum(reader.points(i).shape[0] for i in range(info.n_frames))
        assert 0 < stats["ground_points"] < stats["points"] and stats["frames"] == info.n_frames
    # report: per sequence and overall
    assert [s.seq_id for s in report.sequences] == list(SEQUENCES)
    assert report.labelled == 3 and report.skipped == 0
    overall = report.overall
    assert overall.n_frames == 13
    assert overall.cells["occupied"] == sum(s.cells["occupied"] for s in report.sequences)
    assert 0 < overall.pos_frac < 0.5 and 0 < overall.observable_frac < 1
    data = report.to_dict()
    assert data["res"] == "0.5" and data["overall"]["frames"] == 13 and len(data["sequences"]) == 3
    # progress after every frame, each sequence ending at its frame count
    assert calls[-1] == ("seq-c", 3, 3) and len(calls) == 13


def test_rerun_is_idempotent_and_resolutions_coexist(labels_dataset: MakeDataset) -> None:
    path = labels_dataset()
    first = build_labels(path, 0.5)
    shard = path / "sequences" / "seq-a" / "labels" / "0.5"
    stamps = {p: p.stat().st_mtime_ns for p in shard.rglob("*") if p.is_file()}
    again = build_labels(path, 0.5)
    assert again.labelled == 0 and again.skipped == 3
    assert {p: p.stat().st_mtime_ns for p in shard.rglob("*") if p.is_file()} == stamps
    assert [s.cells for s in again.sequences] == [s.cells for s in first.sequences]
    assert again.overall.pos_frac == first.overall.pos_frac
    build_labels(path, 1.0)
    assert open_dataset(path).label_resolutions() == ["0.5", "1.0"]
    assert _labels(path, "1.0")["seq-a"].shape == (6, 60, 76)


def test_another_configuration_needs_overwrite(labels_dataset: MakeDataset) -> None:
    path = labels_dataset()
    build_labels(path, 0.5)
    before = _labels(path, "0.5")
    with pytest.raises(
        LabelError,
        match=r"sequence 'seq-a' already has labels at '0.5' m built with another configuration \(label_config.ground_z_m: -1.6 -> -1.0\); pass --overwrite",
    ):
        build_labels(path, 0.5, config_overrides={"ground_z_m": -1.0})
    for seq_id, states in _labels(path, "0.5").items():  # nothing was touched
        np.testing.assert_array_equal(states, before[seq_id])
    report = build_labels(path, 0.5, config_overrides={"ground_z_m": -1.0}, overwrite=True)
    assert report.labelled == 3
    ds = open_dataset(path)
    assert ds.sequence("seq-b").label_attrs("0.5")["label_config"]["ground_z_m"] == -1.0
    assert any(not np.array_equal(s, before[k]) for k, s in _labels(path, "0.5").items())
    # a given LabelConfig replaces the rig's
    report = build_labels(path, 0.5, label_cfg=LabelConfig(bin_deg=0.1), overwrite=True)
    assert report.label_config["bin_deg"] == 0.1


def test_an_interrupted_run_leaves_no_labels_that_look_complete(
    labels_dataset: MakeDataset,
) -> None:
    path = labels_dataset()

    def stop(seq_id: str, done: int, total: int) -> None:
        if seq_id == "seq-b" and done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_labels(path, 0.5, progress=stop)
    ds = open_dataset(path)
    assert ds.sequence("seq-a").label_resolutions() == ["0.5"]
    assert ds.sequence("seq-b").label_resolutions() == []
    assert ds.sequence("seq-c").label_resolutions() == []
    with pytest.raises(LabelError, match="0.5"):
        ds.sequence("seq-b").labels("0.5")
    leftovers = [
        p.name for p in (path / "sequences" / "seq-b").rglob("*") if p.name.startswith(".tmp")
    ]
    assert leftovers == []
    report = build_labels(path, 0.5)
    assert [s.status for s in report.sequences] == ["skipped", "labelled", "labelled"]
    assert open_dataset(path).label_resolutions() == ["0.5"]


def test_missing_stats_are_counted_again_from_the_labels(labels_dataset: MakeDataset) -> None:
    path = labels_dataset()
    first = build_labels(path, 0.5)
    group = zarr.open_group(path / "sequences" / "seq-a" / "labels" / "0.5", mode="r+")
    group.attrs.pop("stats")  # as if written by write_labels without stats
    again = build_labels(path, 0.5)
    assert again.sequences[0].cells == first.sequences[0].cells
    assert (
        open_dataset(path).sequence("seq-a").label_attrs("0.5")["stats"]["cells"]
        == first.sequences[0].cells
    )


def test_stats_are_in_the_label_group_before_it_is_published(
    labels_dataset: MakeDataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The store publishes a label group with its statistics in one rename, so no
    moment (a kill included) leaves complete labels without them."""
    path = labels_dataset()
    published: list[dict] = []
    real = _labels_io.publish

    def checked(tmp: Path, final: Path, *, replace: bool) -> None:
        published.append(_fsops.read_node_attrs(tmp) or {})
        real(tmp, final, replace=replace)

    monkeypatch.setattr(_labels_io, "publish", checked)
    report = build_labels(path, 0.5)
    assert len(published) == len(report.sequences) == 3
    for attrs, seq in zip(published, report.sequences, strict=True):
        assert attrs["complete"] is True and attrs["stats"] == seq.record()


def _write_ones(path: Path, finish: Callable[[], dict]) -> None:
    n = open_dataset(path).sequence("seq-a").n_frames
    grid = GridSpec(0.5)
    states = (np.ones(grid.shape, np.uint8) for _ in range(n))
    write_labels(path, "seq-a", grid.key, states, {"grid": grid.to_dict()}, finish=finish)


def test_write_labels_takes_late_attributes_after_the_last_frame(
    labels_dataset: MakeDataset,
) -> None:
    path = labels_dataset()
    _write_ones(path, lambda: {"stats": {"frames": 2}})
    attrs = open_dataset(path).sequence("seq-a").label_attrs("0.5")
    assert attrs["stats"] == {"frames": 2} and attrs["n_frames"] > 0
    bad = labels_dataset("bad.zarr")
    with pytest.raises(LabelError, match=r"labels '0.5' of sequence 'seq-a'.*stats.*object"):
        _write_ones(bad, lambda: {"stats": "many"})
    assert open_dataset(bad).sequence("seq-a").label_resolutions() == []
    assert not list((bad / "sequences" / "seq-a").rglob(".tmp-*"))


@pytest.mark.slow
def test_workers_give_the_same_labels_as_a_serial_run(labels_dataset: MakeDataset) -> None:
    serial, parallel = labels_dataset("serial.zarr"), labels_dataset("parallel.zarr")
    a = build_labels(serial, 0.5, config_overrides={"ground": "plane"})
    b = build_labels(parallel, 0.5, config_overrides={"ground": "plane"}, workers=2)
    assert b.workers == 2
    for seq_id, states in _labels(serial, "0.5").items():
        np.testing.assert_array_equal(states, _labels(parallel, "0.5")[seq_id])
    strip = [{k: v for k, v in s.to_dict().items() if k != "seconds"} for s in a.sequences]
    assert strip == [{k: v for k, v in s.to_dict().items() if k != "seconds"} for s in b.sequences]


def _simulated_drive(tmp_path: Path) -> tuple[Path, SequenceSim, list[np.ndarray]]:
    """A dataset of one simulated drive of 3 real-size 128-beam scans (radar cubes all
    zero), whose points span a stored chunk boundary inside a frame."""
    sim = SequenceSim(0, seconds=0.3, seed=3)
    scans = [sim.lidar_scan(j).scan.points() for j in range(sim.n_lidar)]
    assert sum(map(len, scans)) > 262_144 + len(scans[-1])  # a frame spans two chunks
    path = tmp_path / "sim.zarr"
    writer = DatasetWriter(path, rig=sim.rig, sync=SyncConfig(), split=SplitConfig(), sources=[])
    with writer.sequence_writer("drive", source="sim") as seq:
        for i, points in enumerate(scans):
            t = 10**9 + i * 10**8
            seq.append(np.zeros(sim.rig.radar.cube_shape, np.int16), t, i, i, points, t)
    writer.finalize({"drive": "train"}, {})
    return path, sim, scans


@pytest.mark.slow
def test_labels_of_a_simulated_drive_equal_the_reference(tmp_path: Path) -> None:
    """End to end (points read past zarr-python, label shards written past it), a
    simulated drive's stored states and counts equal the numpy reference's on the
    points as zarr-python reads them: the labels are the same as before those paths."""
    path, sim, scans = _simulated_drive(tmp_path)
    report = build_labels(path, 0.35)

    folder = path / "sequences" / "drive"
    stored_points = zarr.open_array(folder / "lidar" / "points", mode="r")[:]
    offsets = zarr.open_array(folder / "lidar" / "offsets", mode="r")[:]
    states = zarr.open_array(folder / "labels" / "0.35" / "state", mode="r")[:]
    grid, config = GridSpec(0.35), sim.rig.labels
    hfov = hfov_mask(grid, sim.rig.radar)
    reader = open_dataset(path).sequence("drive")
    for i in range(len(scans)):
        points = stored_points[offsets[i] : offsets[i + 1]]
        assert reader.points(i).tobytes() == points.tobytes() == scans[i].tobytes()
        want = ref_label_frame(points, grid, hfov, config)["states"]
        assert states[i].tobytes() == want.tobytes(), f"frame {i}"
    cells = np.bincount(states.ravel(), minlength=4)
    assert report.sequences[0].cells == dict(
        zip(("outside", "unknown", "free", "occupied"), cells.tolist(), strict=True)
    )
    assert report.sequences[0].counters.points == sum(map(len, scans))


@pytest.mark.slow
def test_labels_are_bit_identical_to_the_zarr_python_paths(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The label files written with points read and label shards written past
    zarr-python are byte for byte the files of the implementation before (every read
    and write through zarr-python), and so are the recorded statistics."""
    path, _, _ = _simulated_drive(tmp_path)
    before = tmp_path / "before.zarr"
    shutil.copytree(path, before)
    report = build_labels(path, 0.35)
    reader = open_dataset(path).sequence("drive")
    reader.points(0)
    assert isinstance(reader._points_source, RowSource)  # the direct paths were taken
    assert isinstance(_label_shard_writer(path), ShardWriter)
    with monkeypatch.context() as patched:
        patched.setattr(_reader, "row_source", lambda array: None)
        patched.setattr(_appender, "shard_writer", lambda array: None)
        old = build_labels(before, 0.35)
        slow_reader = open_dataset(before).sequence("drive")
        slow_reader.points(0)
        assert slow_reader._points_source is None  # and here they were not

    def files(root: Path) -> dict[str, bytes]:
        folder = root / "sequences" / "drive" / "labels" / "0.35"
        return {
            p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != "zarr.json"
        }

    got, want = files(path), files(before)
    assert len(want) >= 1 and sorted(got) == sorted(want)
    for name in want:
        assert got[name] == want[name], name

    def stats(r: Any) -> list[dict[str, Any]]:
        return [{k: v for k, v in s.to_dict().items() if k != "seconds"} for s in r.sequences]

    assert stats(report) == stats(old)

    def attrs(root: Path) -> dict[str, Any]:
        record = dict(open_dataset(root).sequence("drive").label_attrs("0.35"))
        record["stats"] = {k: v for k, v in record["stats"].items() if k != "seconds"}
        return record

    assert attrs(path) == attrs(before)


def _label_shard_writer(path: Path) -> object:
    """The direct shard writer a label array of ``path`` gets (None: through zarr)."""
    array = zarr.open_array(path / "sequences" / "drive" / "labels" / "0.35" / "state", mode="r")
    return _direct_write.shard_writer(array)


def test_errors(labels_dataset: MakeDataset, tmp_path: Path) -> None:
    with pytest.raises(DatasetNotFoundError, match="no dataset"):
        build_labels(tmp_path / "nothing.zarr", 0.5)
    path = labels_dataset()
    with pytest.raises(ConfigError, match=r"labels.ground = 'lidar' is invalid"):
        build_labels(path, 0.5, config_overrides={"ground": "lidar"})
    with pytest.raises(ConfigError, match=r"label option override \{'ground_z': -1.0\} is invalid"):
        build_labels(path, 0.5, config_overrides={"ground_z": -1.0})
    with pytest.raises(ConfigError, match=r"grid.res_m = -0.5 is invalid"):
        build_labels(path, -0.5)
    with pytest.raises(ConfigError, match=r"labels.bin_deg = 0.07 must divide 360"):
        build_labels(path, 0.5, config_overrides={"bin_deg": 0.07})
    with pytest.raises(ConfigError, match=r"--workers 0 must be an integer >= 1"):
        build_labels(path, 0.5, workers=0)
    assert open_dataset(path).sequence("seq-a").label_resolutions() == []


def test_a_dataset_without_frames_is_an_error(tmp_path: Path) -> None:

    writer = DatasetWriter(
        tmp_path / "empty.zarr",
        rig=RigConfig(),
        sync=SyncConfig(),
        split=SplitConfig(),
        sources=SOURCES,
    )
    try:
        writer.finalize({}, {})
    except Exception as exc:  # the store may refuse an empty dataset itself
        pytest.skip(f"the store does not write empty datasets: {exc}")
    with pytest.raises(
        LabelError, match="the dataset has no frames to label; ingest some logs first"
    ):
        build_labels(tmp_path / "empty.zarr", 0.5)


def test_pos_frac_is_nan_without_supervised_cells() -> None:
    from rdbev_data.labels import SequenceLabelStats

    stats = SequenceLabelStats("x", 1)
    assert math.isnan(stats.pos_frac) and stats.record()["pos_frac"] is None


def test_a_rerun_consolidates_what_a_killed_run_published(
    labels_dataset: MakeDataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Killed after its last label set was published but before it consolidated, a run
    leaves nothing to label; the rerun must still bring the consolidated metadata up to date."""
    import rdbev_data.store as store

    path = labels_dataset()
    with monkeypatch.context() as patch:
        patch.setattr(store, "consolidate", lambda location: None)  # the kill
        build_labels(path, 0.5)
    key = "sequences/seq-a/labels/0.5"
    assert key not in store.consolidated_nodes(path)
    assert any("consolidated metadata is stale" in p for p in store.validate_dataset(path))
    again = build_labels(path, 0.5)
    assert again.labelled == 0 and again.skipped == 3
    assert key in store.consolidated_nodes(path)
    assert store.validate_dataset(path) == []
    stamp = (path / "zarr.json").stat().st_mtime_ns
    build_labels(path, 0.5)  # up to date: the root record is left alone
    assert (path / "zarr.json").stat().st_mtime_ns == stamp
