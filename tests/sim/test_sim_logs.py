"""Simulated logs: every format decodes back to the simulated frames, bit for bit."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from rdbev_data.config import RigConfig, load_rig
from rdbev_data.errors import SimError
from rdbev_data.lidar import decode_pointcloud2
from rdbev_data.radar import CubeAssembler, FaultSpec
from rdbev_data.records import StreamKind
from rdbev_data.sim import (
    FORMATS,
    LidarEvent,
    RadarEvent,
    SequenceSim,
    SimOptions,
    load_truth,
    simulate,
)
from rdbev_data.sim._writer import datagram_times_ns
from rdbev_data.sources import open_recording

from .small import LIGHT, SMALL_RIG

SECONDS = 0.3


def _decode(log_path: Path):
    rec = open_recording([log_path])
    streams = rec.streams()
    radar = [s.name for s in streams if s.kind == StreamKind.RADAR_DATAGRAMS]
    lidar = [s.name for s in streams if s.kind == StreamKind.LIDAR_POINTS]
    assembler = CubeAssembler()
    frames = []
    for batch in rec.datagram_batches(radar):
        frames += assembler.feed(batch)
    frames += assembler.flush()
    scans = [decode_pointcloud2(m.payload, m.time_ns) for m in rec.messages(lidar)]
    return frames, scans, assembler.stats


def _expected(rig: RigConfig, options: SimOptions, seconds: float = SECONDS, index: int = 0):
    sim = SequenceSim(index, seconds=seconds, seed=0, rig=rig, options=options)
    events = list(sim.events())
    return (
        [e.frame for e in events if isinstance(e, RadarEvent)],
        [e.scan for e in events if isinstance(e, LidarEvent)],
    )


def _recording_path(out: Path, report_paths: list[str]) -> Path:
    return out / Path(report_paths[0]).parts[0]  # the file, or the folder of a pcap drive


def _assert_same(frames, scans, want_frames, want_scans) -> None:
    assert len(frames) == len(want_frames) and len(scans) == len(want_scans)
    for got, want in zip(frames, want_frames, strict=True):
        assert got.complete
        assert np.array_equal(got.cube, want.cube)
        assert (got.frame_counter, got.sensor_time, got.time_ns) == (
            want.frame_counter,
            want.sensor_time,
            want.time_ns,
        )
        assert got.bin_properties == want.bin_properties
    for got, want in zip(scans, want_scans, strict=True):
        assert np.array_equal(got.points, want.points())
        assert (got.time_ns, got.header_stamp_ns) == (want.time_ns, want.stamp_ns)


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_decodes_bit_for_bit(tmp_path: Path, fmt: str) -> None:
    report = simulate(tmp_path, sequences=1, seconds=SECONDS, fmt=fmt, rig=SMALL_RIG, options=LIGHT)
    seq = report.sequences[0]
    frames, scans, stats = _decode(_recording_path(tmp_path, seq.paths))
    want_frames, want_scans = _expected(SMALL_RIG, LIGHT)
    _assert_same(frames, scans, want_frames, want_scans)
    totals = stats.to_dict()["totals"]
    assert totals["bad_datagrams"] == 0 and totals["frames_complete"] == seq.radar_frames == 5
    assert seq.lidar_scans == 3 and seq.clipped_values == 0
    assert load_rig(tmp_path / "rig.toml") == SMALL_RIG
    truth = load_truth(tmp_path / seq.truth_path)
    assert truth["occupancy"].shape[0] == 3
    assert truth["lidar_time_ns"].tolist() == [s.time_ns for s in want_scans]


def test_reference_rig_round_trip(tmp_path: Path) -> None:
    report = simulate(tmp_path, sequences=1, seconds=0.12, options=LIGHT)
    frames, scans, _ = _decode(tmp_path / report.sequences[0].paths[0])
    _assert_same(frames, scans, *_expected(RigConfig(), LIGHT, seconds=0.12))
    assert frames[0].cube.shape == (2, 8, 200, 128, 2)
    # about 1,150 datagrams of at most 1,458 bytes per frame
    assert 1100 < report.sequences[0].datagrams / len(frames) < 1200


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("fmt", FORMATS)
def test_same_command_same_bytes(tmp_path: Path, fmt: str) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        simulate(out, sequences=2, seconds=0.12, fmt=fmt, rig=SMALL_RIG, options=LIGHT)
    ha, hb = _hashes(a), _hashes(b)
    assert ha.keys() == hb.keys() and len(ha) >= 5
    # the report names its own folder; everything else is identical byte for byte
    differing = {k for k in ha if ha[k] != hb[k]}
    assert differing <= {"simulation.json"}
    ja, jb = (json.loads((o / "simulation.json").read_text()) for o in (a, b))
    assert ja["sequences"] == jb["sequences"]


def test_other_seed_other_logs(tmp_path: Path) -> None:
    one = simulate(tmp_path / "one", sequences=1, seconds=0.12, rig=SMALL_RIG, options=LIGHT)
    two = simulate(
        tmp_path / "two", sequences=1, seconds=0.12, seed=1, rig=SMALL_RIG, options=LIGHT
    )
    assert one.sequences[0].objects != two.sequences[0].objects or (
        _hashes(tmp_path / "one")["seq_0000.mcap"] != _hashes(tmp_path / "two")["seq_0000.mcap"]
    )


def test_datagram_stream_is_realistic(tmp_path: Path) -> None:
    report = simulate(tmp_path, sequences=1, seconds=0.12, options=LIGHT)
    per_frame = report.sequences[0].datagrams // report.sequences[0].radar_frames
    rec = open_recording([tmp_path / "seq_0000.mcap"])
    batch = next(rec.datagram_batches(["/radar/packets"], max_datagrams=1 << 20))
    data, offsets = batch.data, batch.offsets
    counters = [(int(data[o + 10]) << 8) | int(data[o + 11]) for o in offsets[:-1]]
    assert all((b - a) % 65536 == 1 for a, b in zip(counters, counters[1:], strict=False))
    t = batch.time_ns
    assert np.all(np.diff(t) > 0)
    frame_span_ms = (t[per_frame - 1] - t[0]) / 1e6
    assert 10.0 < frame_span_ms < 20.0  # ~1,150 datagrams at 1 Gbit/s
    # each datagram's log time is also its Packet stamp
    assert batch.header_stamp_ns is None or np.array_equal(batch.header_stamp_ns, t)


def test_datagram_times_follow_the_link_rate() -> None:
    times = datagram_times_ns(1000, [b"x" * 934, b"y" * 10, b"z"], 1e9)
    assert times.tolist() == [1000, 1000 + 8000, 1000 + 8000 + 608]


def test_faults_are_injected_reported_and_seen_by_the_decoder(tmp_path: Path) -> None:
    spec = FaultSpec(drop=0.02, duplicate=0.02, reorder=0.02, corrupt=0.01)
    report = simulate(tmp_path, sequences=1, seconds=0.5, rig=SMALL_RIG, options=LIGHT, faults=spec)
    faults = report.sequences[0].faults
    assert faults["dropped"] > 0 and faults["duplicated"] > 0 and faults["corrupted"] > 0
    assert report.to_dict()["fault_spec"]["drop"] == 0.02
    assert report.totals()["faults_dropped"] == faults["dropped"]
    frames, scans, stats = _decode(tmp_path / "seq_0000.mcap")
    totals = stats.to_dict()["totals"]
    assert totals["bad_datagrams"] >= faults["corrupted"]
    assert len(frames) < report.sequences[0].radar_frames
    want = {f.frame_counter: f for f in _expected(SMALL_RIG, LIGHT, seconds=0.5)[0]}
    for frame in frames:  # every frame that survived is exact
        assert np.array_equal(frame.cube, want[frame.frame_counter].cube)
    assert len(scans) == report.sequences[0].lidar_scans


def test_simulate_checks_its_arguments(tmp_path: Path) -> None:
    with pytest.raises(SimError, match="format 'csv'"):
        simulate(tmp_path, fmt="csv")
    with pytest.raises(SimError, match="sequences = 0"):
        simulate(tmp_path, sequences=0)
    with pytest.raises(SimError, match="seconds = -1"):
        simulate(tmp_path, seconds=-1.0)
    a_file = tmp_path / "file"
    a_file.write_text("x")
    with pytest.raises(SimError, match="is a file"):
        simulate(a_file)
    simulate(tmp_path / "out", sequences=1, seconds=0.06, rig=SMALL_RIG, options=LIGHT)
    with pytest.raises(SimError, match="exists; pass --overwrite"):
        simulate(tmp_path / "out", sequences=1, seconds=0.06, rig=SMALL_RIG, options=LIGHT)
    again = simulate(
        tmp_path / "out", sequences=1, seconds=0.06, rig=SMALL_RIG, options=LIGHT, overwrite=True
    )
    assert again.sequences[0].radar_frames == 1


def test_sim_options_are_checked() -> None:
    with pytest.raises(SimError, match="udp_port"):
        SimOptions(udp_port=0)
    with pytest.raises(SimError, match="sequence_gap_s"):
        SimOptions(sequence_gap_s=0.0)


def test_progress_reports_every_frame(tmp_path: Path) -> None:
    events: list[str] = []
    simulate(
        tmp_path,
        sequences=2,
        seconds=0.12,
        rig=SMALL_RIG,
        options=LIGHT,
        progress=lambda event, info: events.append(event),
    )
    assert events.count("sequence") == 2 and events.count("sequence_done") == 2
    # 0.12 s: 2 radar frames (18 Hz) and 1 LiDAR scan (10 Hz) per sequence
    assert events.count("radar") == 2 * 2 and events.count("lidar") == 2 * 1


@pytest.mark.slow
def test_workers_write_the_same_bytes(tmp_path: Path) -> None:
    serial = simulate(tmp_path / "one", sequences=2, seconds=0.12, rig=SMALL_RIG, options=LIGHT)
    events: list[str] = []
    parallel = simulate(
        tmp_path / "two",
        sequences=2,
        seconds=0.12,
        rig=SMALL_RIG,
        options=LIGHT,
        workers=2,
        progress=lambda event, info: events.append(event),
    )
    one, two = _hashes(tmp_path / "one"), _hashes(tmp_path / "two")
    assert {k: v for k, v in one.items() if k != "simulation.json"} == {
        k: v for k, v in two.items() if k != "simulation.json"
    }
    assert [s.to_dict() for s in serial.sequences] == [s.to_dict() for s in parallel.sequences]
    assert events == ["sequence", "sequence", "sequence_done", "sequence_done"]
    with pytest.raises(SimError, match="workers = 0"):
        simulate(tmp_path / "three", sequences=1, seconds=0.12, workers=0)
    assert not (tmp_path / "three").exists()  # arguments are checked before writing


@pytest.mark.parametrize("fmt", ["rosbag2", "pcap"])
def test_overwrite_replaces_only_simulated_logs(tmp_path: Path, fmt: str) -> None:
    simulate(tmp_path, sequences=1, seconds=0.06, fmt=fmt, rig=SMALL_RIG, options=LIGHT)
    again = simulate(
        tmp_path, sequences=1, seconds=0.06, fmt=fmt, rig=SMALL_RIG, options=LIGHT, overwrite=True
    )
    assert not (tmp_path / ".partial").exists()
    frames, _, _ = _decode(tmp_path / "seq_0000")
    assert len(frames) == again.sequences[0].radar_frames == 1
    foreign = tmp_path / "other"
    (foreign / "seq_0000").mkdir(parents=True)
    (foreign / "seq_0000" / "notes.txt").write_text("mine")
    with pytest.raises(SimError, match="not a simulated log"):
        simulate(
            foreign,
            sequences=1,
            seconds=0.06,
            fmt=fmt,
            rig=SMALL_RIG,
            options=LIGHT,
            overwrite=True,
        )
    assert (foreign / "seq_0000" / "notes.txt").read_text() == "mine"


def test_interrupted_run_leaves_no_log_that_looks_complete(tmp_path: Path) -> None:
    def stop(event: str, info: dict) -> None:
        if event == "radar" and info["frame"] % 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(tmp_path, sequences=1, seconds=0.3, rig=SMALL_RIG, options=LIGHT, progress=stop)
    assert not (tmp_path / "seq_0000.mcap").exists()
    assert not (tmp_path / "simulation.json").exists()
    report = simulate(tmp_path, sequences=1, seconds=0.3, rig=SMALL_RIG, options=LIGHT)
    assert (tmp_path / "seq_0000.mcap").is_file() and not (tmp_path / ".partial").exists()
    assert report.sequences[0].radar_frames == 5
