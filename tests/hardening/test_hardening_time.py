"""Clocks that jump backwards or forwards, duplicate timestamps, a sensor missing for
part of a log: ingest pairs exactly what :func:`pair_frames` pairs on the log's clocks,
every stored pair lies within the tolerance, no frame is stored twice, every frame is
bit-exact, and the report lists the gaps."""

from __future__ import annotations

import json

import numpy as np
import pytest
import support.hardening as hl

from rdbev_data.sync import pair_frames

T0 = 1_700_000_000_000_000_000
TOL_NS = int(round(500 / 18 * 1e6))
RADAR = [T0 + int(i * 1e9 / 18) + 3_000_000 for i in range(36)]
LIDAR = [T0 + int(i * 1e8) for i in range(20)]


def _shift(times: list[int], start: int, by_ns: int) -> list[int]:
    return [t + by_ns if i >= start else t for i, t in enumerate(times)]


CASES = {
    "radar clock jumps back 0.3 s": (_shift(RADAR, 18, -300_000_000), LIDAR),
    "radar clock jumps ahead 3 s": (_shift(RADAR, 18, 3_000_000_000), LIDAR),
    "lidar clock jumps back 0.3 s": (RADAR, _shift(LIDAR, 10, -300_000_000)),
    "lidar clock jumps ahead 2.5 s": (RADAR, _shift(LIDAR, 10, 2_500_000_000)),
    "duplicate timestamps": (
        [RADAR[i // 2 * 2] for i in range(36)],
        [LIDAR[i // 2 * 2] for i in range(20)],
    ),
    "radar missing 0.55-1.1 s": ([t for i, t in enumerate(RADAR) if not 10 <= i < 20], LIDAR),
    "lidar missing 0.5-1.2 s": (RADAR, [t for i, t in enumerate(LIDAR) if not 5 <= i < 12]),
}


def _ingest(log: hl.SynthLog, tmp_path, name: str) -> dict:
    rig = hl.write_rig(tmp_path / "rig.toml")
    out = tmp_path / f"{name}.zarr"
    result = hl.invoke(
        ["ingest", str(log.path), "-o", str(out), "--rig", str(rig), "--json", "-"], expect=(0,)
    )
    return json.loads(result.stdout) | {"_out": out}


def _check_pairs(report: dict, log: hl.SynthLog) -> None:
    ds = hl.open_dataset(report["_out"])
    radar_seen: list[int] = []
    lidar_seen: list[int] = []
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        offsets = seq.radar_time_ns - seq.lidar_time_ns
        assert np.abs(offsets).max() <= TOL_NS
        assert (np.diff(seq.radar_time_ns) >= 0).all() and (np.diff(seq.lidar_time_ns) >= 0).all()
        for k in range(seq.n_frames):
            i = int(seq.radar_frame_counter[k]) - 1000
            np.testing.assert_array_equal(seq.cube(k), log.cubes[i])
            assert int(seq.radar_time_ns[k]) == log.radar_times[i]
            pts = seq.points(k)
            (j,) = [j for j, p in enumerate(log.points) if p.shape == pts.shape]  # sizes differ
            np.testing.assert_array_equal(pts, log.points[j])
            assert int(seq.lidar_time_ns[k]) == log.lidar_times[j]
            radar_seen.append(i)
            lidar_seen.append(j)
    assert len(set(radar_seen)) == len(radar_seen), "a radar frame was stored twice"
    assert len(set(lidar_seen)) == len(lidar_seen), "a LiDAR frame was stored twice"
    truth = pair_frames(np.array(log.radar_times), np.array(log.lidar_times), TOL_NS)
    assert sorted(zip(radar_seen, lidar_seen, strict=True)) == sorted(
        zip(truth.radar_index.tolist(), truth.lidar_index.tolist(), strict=True)
    )
    rec = report["recordings"][0]
    assert rec["pairs"] == len(truth) == report["frames"]
    assert rec["unpaired_radar"] == truth.unpaired_radar
    assert rec["unpaired_lidar"] == truth.unpaired_lidar


@pytest.mark.parametrize("fmt", ["pcap", "mcap"])
@pytest.mark.parametrize("case", list(CASES))
def test_clock_faults_pair_correctly(tmp_path, fmt, case) -> None:
    radar, lidar = CASES[case]
    where = tmp_path / ("drive_pcap" if fmt == "pcap" else "drive.mcap")
    log = hl.write_timed_log(where, fmt, radar, lidar, seed=len(case))
    report = _ingest(log, tmp_path, "ds")
    _check_pairs(report, log)


def _gaps(report: dict, sensor: str) -> list[dict]:
    return report["recordings"][0]["gaps"][sensor]


@pytest.mark.parametrize(
    ("case", "sensor", "other", "gap_and_missing"),
    [
        ("radar missing 0.55-1.1 s", "radar", "lidar", (RADAR[9], RADAR[20], 10)),
        ("lidar missing 0.5-1.2 s", "lidar", "radar", (LIDAR[4], LIDAR[12], 7)),
    ],
)
def test_missing_stretch_is_reported_as_a_gap(
    tmp_path, case: str, sensor: str, other: str, gap_and_missing: tuple[int, int, int]
) -> None:
    radar, lidar = CASES[case]
    log = hl.write_timed_log(tmp_path / "drive.mcap", "mcap", radar, lidar)
    report = _ingest(log, tmp_path, "ds")
    (gap,) = _gaps(report, sensor)
    assert (gap["start_ns"], gap["end_ns"], gap["missing_frames"]) == gap_and_missing
    assert _gaps(report, other) == []


def test_clock_jump_ahead_shows_as_gaps_of_both_sensors(tmp_path) -> None:
    """After the radar clock jumps 3 s ahead, the LiDAR has nothing in the last 3 s of
    the log and the radar nothing in the 3 s jumped over: both are reported."""
    radar, lidar = CASES["radar clock jumps ahead 3 s"]
    log = hl.write_timed_log(tmp_path / "drive.mcap", "mcap", radar, lidar)
    report = _ingest(log, tmp_path, "ds")
    (radar_gap,) = _gaps(report, "radar")
    assert (radar_gap["start_ns"], radar_gap["end_ns"]) == (radar[17], radar[18])
    (lidar_gap,) = _gaps(report, "lidar")
    assert (lidar_gap["start_ns"], lidar_gap["end_ns"]) == (LIDAR[-1], radar[-1])
    assert lidar_gap["missing_frames"] == round((radar[-1] - LIDAR[-1]) / 1e8)


def test_gaps_are_in_the_human_report(tmp_path) -> None:
    radar, lidar = CASES["lidar missing 0.5-1.2 s"]
    log = hl.write_timed_log(tmp_path / "drive.mcap", "mcap", radar, lidar)
    rig = hl.write_rig(tmp_path / "rig.toml")
    result = hl.invoke(
        ["ingest", str(log.path), "-o", str(tmp_path / "h.zarr"), "--rig", str(rig)], expect=(0,)
    )
    assert "lidar gaps: 1 (7 frames missing)" in result.stdout
