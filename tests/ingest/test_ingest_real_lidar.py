"""Ingest of assembled RadarCube messages beside the real VLS-128 VelodyneScan packets."""

from __future__ import annotations

import numpy as np
import pytest
from support.logs import SMALL_SHAPE, small_rig
from support.real_data import VLS128_BAG, real_file

from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.lidar import decode_velodyne_scan
from rdbev_data.radar import encode_radar_cube_msg
from rdbev_data.records import CubeFrame
from rdbev_data.sources import LogWriter, open_log
from rdbev_data.store import open_dataset, validate_dataset


def test_radar_cube_messages_with_real_velodyne_scans(tmp_path) -> None:
    bag = open_log(real_file(VLS128_BAG))
    scans = list(bag.messages(["/velodyne_packets"]))
    assert len(scans) == 4
    rng = np.random.default_rng(0)
    t_first, t_last = scans[0].time_ns, scans[-1].time_ns
    radar_times = list(range(t_first - 20_000_000, t_last + 20_000_000, int(1e9 / 18)))
    cubes = [rng.integers(-999, 999, size=(*SMALL_SHAPE, 2), dtype=np.int16) for _ in radar_times]
    log = tmp_path / "drive.mcap"
    events = [(t, "r", i) for i, t in enumerate(radar_times)] + [
        (m.time_ns, "l", i) for i, m in enumerate(scans)
    ]
    with LogWriter(log, "mcap") as w:
        w.add_stream("/radar/cube", "edgefirst_msgs/msg/RadarCube")
        w.add_stream("/velodyne_packets", "velodyne_msgs/msg/VelodyneScan")
        for t, kind, i in sorted(events):
            if kind == "r":
                frame = CubeFrame(cube=cubes[i], frame_counter=i, sensor_time=i, time_ns=t)
                w.write("/radar/cube", t, encode_radar_cube_msg(frame))
            else:
                w.write("/velodyne_packets", t, bytes(scans[i].payload))
    out = tmp_path / "ds.zarr"
    report = ingest([log], out, IngestOptions(rig=small_rig()))
    (rec,) = report.recordings
    assert rec.lidar_frames == 4 and rec.pairs == 4
    assert validate_dataset(out) == []
    ds = open_dataset(out)
    seq = ds.sequence(report.sequences[0].id)
    for k in range(4):
        expected = decode_velodyne_scan(bytes(scans[k].payload), scans[k].time_ns).points
        np.testing.assert_array_equal(seq.points(k), expected)
        i = int(np.argmin(np.abs(np.array(radar_times) - scans[k].time_ns)))
        np.testing.assert_array_equal(seq.cube(k), cubes[i])
    # the full scans hold about 209,000 points each (first scan is partial)
    assert [len(seq.points(k)) > 200_000 for k in range(4)] == [False, True, True, True]


def test_lidar_only_bag_is_refused_clearly(tmp_path) -> None:
    from rdbev_data.errors import SourceError

    bag = real_file(VLS128_BAG)
    with pytest.raises(SourceError, match="no radar stream found"):
        ingest([bag], tmp_path / "ds.zarr", IngestOptions(rig=small_rig()))
