"""Ingest end to end on small logs of every container."""

from __future__ import annotations

import numpy as np
import pytest
from support.logs import small_rig, write_log
from support.real_data import UMRR_CAPTURE, real_file

from rdbev_data.config import SplitConfig
from rdbev_data.errors import SourceError
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.radar import FaultSpec
from rdbev_data.store import open_dataset, validate_dataset
from rdbev_data.sync import pair_frames

FORMATS = {
    "mcap": "drive.mcap",
    "rosbag2": "drive_bag",
    "rosbag2-sqlite3": "drive_sqlite",
    "rosbag1": "drive.bag",
    "pcap": "drive_pcap",
}


def _expected_pairs(log) -> tuple[np.ndarray, np.ndarray]:
    pairs = pair_frames(
        np.array(log.radar_times), np.array(log.lidar_times), int(round(500 / 18 * 1e6))
    )
    return pairs.radar_index, pairs.lidar_index


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_every_container_ingests_bit_exact(tmp_path, fmt) -> None:
    log = write_log(tmp_path / FORMATS[fmt], fmt, seconds=1.0, seed=3)
    out = tmp_path / "ds.zarr"
    report = ingest([log.path], out, IngestOptions(rig=small_rig()))
    radar_idx, lidar_idx = _expected_pairs(log)
    assert report.frames == len(radar_idx) == 10
    rec = report.recordings[0]
    assert rec.radar_frames == 18 and rec.lidar_frames == 10
    assert rec.unpaired_radar == 8 and rec.unpaired_lidar == 0
    assert validate_dataset(out) == []
    ds = open_dataset(out)
    (info,) = ds.sequences()
    seq = ds.sequence(info.id)
    assert seq.n_frames == 10
    for k in range(seq.n_frames):
        np.testing.assert_array_equal(seq.cube(k), log.cubes[radar_idx[k]])
        np.testing.assert_array_equal(seq.points(k), log.points[lidar_idx[k]])
    np.testing.assert_array_equal(seq.radar_time_ns, np.array(log.radar_times)[radar_idx])
    np.testing.assert_array_equal(seq.lidar_time_ns, np.array(log.lidar_times)[lidar_idx])
    index = ds.index().to_pydict()
    assert index["radar_frame_counter"] == [1000 + int(r) for r in radar_idx]
    assert set(index["split"]) == {info.split}


@pytest.mark.parametrize("little_endian", [False, True])
def test_body_endianness_and_counter_wrap(tmp_path, little_endian) -> None:
    log = write_log(
        tmp_path / "wrap.mcap",
        "mcap",
        seconds=1.0,
        little_endian=little_endian,
        counter_start=65530,
    )
    out = tmp_path / "ds.zarr"
    report = ingest([log.path], out, IngestOptions(rig=small_rig()))
    assert report.recordings[0].radar_frames == 18
    seq = open_dataset(out).sequence(report.sequences[0].id)
    radar_idx, _ = _expected_pairs(log)
    np.testing.assert_array_equal(seq.cube(0), log.cubes[radar_idx[0]])


def test_faulty_stream_keeps_complete_frames_and_counts_the_rest(tmp_path) -> None:
    faults = FaultSpec(drop=0.05, duplicate=0.05, reorder=0.05)
    log = write_log(tmp_path / "faulty.mcap", "mcap", seconds=2.0, faults=faults, seed=5)
    out = tmp_path / "ds.zarr"
    report = ingest([log.path], out, IngestOptions(rig=small_rig()))
    rec = report.recordings[0]
    totals = rec.radar["totals"]
    assert log.injected["dropped"] > 0
    assert totals["frames_incomplete"] == log.injected["frames_damaged"]
    assert sum(totals["frames_dropped"].values()) == log.injected["frames_damaged"]
    assert rec.radar_frames + log.injected["frames_damaged"] == 36
    assert 0 < rec.radar_frames < 36
    ds = open_dataset(out)
    seq = ds.sequence(report.sequences[0].id)
    counters = ds.index().column("radar_frame_counter").to_pylist()
    for k, counter in enumerate(counters):
        np.testing.assert_array_equal(seq.cube(k), log.cubes[counter - 1000])


def test_sequences_cut_at_gaps_and_split(tmp_path) -> None:
    log = write_log(tmp_path / "gappy.mcap", "mcap", seconds=4.0, lidar_gap=(1.5, 3.0))
    out = tmp_path / "ds.zarr"
    report = ingest([log.path], out, IngestOptions(rig=small_rig(), split=SplitConfig(gap_s=1.0)))
    assert [s.frames for s in report.sequences] == [15, 10]
    assert {s.split for s in report.sequences} == {"train", "val"}
    assert report.splits == {"train": 15, "val": 10} or report.splits == {"train": 10, "val": 15}


def test_rerun_after_interruption_completes_the_dataset(tmp_path, monkeypatch) -> None:
    a = write_log(tmp_path / "a.mcap", "mcap", seconds=1.0, seed=1)
    b = write_log(tmp_path / "b.mcap", "mcap", seconds=1.0, seed=2)
    out = tmp_path / "ds.zarr"
    opts = IngestOptions(rig=small_rig())

    from rdbev_data.ingest import _pipeline

    real = _pipeline.radar_time
    calls = {"n": 0}

    def flaky(frame, source):
        calls["n"] += 1
        if calls["n"] == 15:  # log a written (10 frames), then mid-way in log b
            raise KeyboardInterrupt
        return real(frame, source)

    monkeypatch.setattr(_pipeline, "radar_time", flaky)
    with pytest.raises(KeyboardInterrupt):
        ingest([a.path, b.path], out, opts)
    monkeypatch.setattr(_pipeline, "radar_time", real)
    report = ingest([a.path, b.path], out, opts)
    assert [s.skipped_existing for s in report.sequences] == [True, False]
    assert validate_dataset(out) == []
    assert open_dataset(out).index().num_rows == 20


def test_missing_lidar_stream_is_one_clear_error(tmp_path) -> None:
    log = write_log(tmp_path / "p", "pcap", seconds=0.5)
    with pytest.raises(SourceError, match=r"no LiDAR stream found .*--lidar-topic"):
        ingest([log.path / "radar.pcap"], tmp_path / "ds.zarr", IngestOptions(rig=small_rig()))
    assert not (tmp_path / "ds.zarr" / "index.parquet").exists()


def test_named_stream_must_exist(tmp_path) -> None:
    log = write_log(tmp_path / "x.mcap", "mcap", seconds=0.5)
    opts = IngestOptions(rig=small_rig(), lidar_topics=("/nope",))
    with pytest.raises(
        SourceError, match=r"stream '/nope' not found; streams here: /radar/packets"
    ):
        ingest([log.path], tmp_path / "ds.zarr", opts)


def test_target_list_capture_has_no_cubes(tmp_path) -> None:
    capture = real_file(UMRR_CAPTURE)
    with pytest.raises(SourceError, match="no LiDAR stream"):
        ingest([capture], tmp_path / "ds.zarr", IngestOptions(rig=small_rig()))


def test_only_non_logs_is_an_error(tmp_path) -> None:
    (tmp_path / "rig.toml").write_text("")
    with pytest.raises(SourceError, match=r"no raw logs among the inputs \(skipped: .*rig.toml"):
        ingest([tmp_path / "rig.toml"], tmp_path / "ds.zarr", IngestOptions(rig=small_rig()))
