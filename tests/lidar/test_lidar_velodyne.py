"""decode_velodyne_scan on a real VLS-128 (Alpha Prime) recording, and its error paths.

The bag (tier4/nebula test resources) is read with the stdlib sqlite3 so this test does
not depend on the sources package.  Reference: nebula's own decoding of scan 2.
"""

from __future__ import annotations

import sqlite3
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg
from support.real_data import VLS128_BAG, VLS128_REFERENCE_PCD, real_file

from rdbev_data.errors import DecodeError
from rdbev_data.lidar import (
    VELODYNE_PACKET_BYTES,
    PointColumn,
    decode_lidar,
    decode_velodyne_scan,
    read_velodyne_packets,
)

SCAN2_LOG_NS = 1_585_897_255_376_374_245
PACKETS_PER_SCAN = [383, 603, 603, 604]
# velodyne-decoder 3.x, default Config (model detected, bundled VLS-128 calibration,
# 0.1..200 m).  Scan 0 is partial (the bag starts mid-rotation).
POINTS_PER_SCAN = [135_343, 209_466, 209_475, 209_865]
REFERENCE_POINTS = 208_680


def _typestore():
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(
        get_types_from_msg(
            "builtin_interfaces/Time stamp\nuint8[1206] data", "velodyne_msgs/msg/VelodynePacket"
        )
        | get_types_from_msg(
            "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets",
            "velodyne_msgs/msg/VelodyneScan",
        )
    )
    return ts


@pytest.fixture(scope="module")
def scans() -> list[tuple[int, bytes]]:
    path = real_file(VLS128_BAG)
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as con:
        rows = con.execute("SELECT timestamp, data FROM messages ORDER BY timestamp").fetchall()
    return [(int(t), bytes(d)) for t, d in rows]


@pytest.fixture(scope="module")
def reference_points() -> np.ndarray:
    raw = real_file(VLS128_REFERENCE_PCD).read_bytes()
    end = raw.index(b"DATA binary\n") + len(b"DATA binary\n")
    header = dict(
        line.split(" ", 1)
        for line in raw[:end].decode("ascii").splitlines()
        if not line.startswith("#")
    )
    assert header["FIELDS"] == "x y z" and header["TYPE"] == "F F F" and header["SIZE"] == "4 4 4"
    n = int(header["POINTS"])
    points = np.frombuffer(raw, dtype="<f4", count=3 * n, offset=end).reshape(n, 3)
    assert len(raw) == end + points.nbytes
    return points


def test_packet_layout_matches_rosbags(scans: list[tuple[int, bytes]]) -> None:
    ts = _typestore()
    for (_, cdr), n_packets in zip(scans, PACKETS_PER_SCAN, strict=True):
        stamp_ns, packets = read_velodyne_packets(cdr)
        msg = ts.deserialize_cdr(cdr, "velodyne_msgs/msg/VelodyneScan")
        assert len(packets) == len(msg.packets) == n_packets
        assert stamp_ns == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        for (pkt_ns, offset), pkt in zip(packets[::50], msg.packets[::50], strict=True):
            assert pkt_ns == pkt.stamp.sec * 10**9 + pkt.stamp.nanosec
            assert cdr[offset : offset + VELODYNE_PACKET_BYTES] == pkt.data.tobytes()
            assert pkt.data[-1] == 0xA1  # VLS-128 model byte


def test_real_scans_point_counts(scans: list[tuple[int, bytes]]) -> None:
    assert [t for t, _ in scans][1] == SCAN2_LOG_NS
    for (log_ns, cdr), expected in zip(scans, POINTS_PER_SCAN, strict=True):
        frame = decode_velodyne_scan(cdr, log_ns)
        assert frame.points.shape == (expected, 4) and frame.points.dtype == np.float32
        assert frame.time_ns == log_ns
        assert frame.header_stamp_ns == log_ns  # this bag logged each scan at its stamp
        assert frame.dropped_nonfinite == 0
    ranges = np.linalg.norm(frame.points[:, : PointColumn.z + 1], axis=1)
    assert ranges.min() >= 0.1 and ranges.max() <= 200.0
    intensity = frame.points[:, PointColumn.intensity]
    assert intensity.min() >= 0 and intensity.max() <= 255 and np.unique(intensity).size > 100


def test_scan2_matches_nebula_reference(
    scans: list[tuple[int, bytes]], reference_points: np.ndarray
) -> None:
    neighbors = pytest.importorskip("sklearn.neighbors")
    assert reference_points.shape == (REFERENCE_POINTS, 3)
    frame = decode_lidar("velodyne_msgs/msg/VelodyneScan", scans[1][1], scans[1][0])
    xyz = frame.points[:, : PointColumn.z + 1]
    rng = np.random.default_rng(0)
    tree = neighbors.NearestNeighbors(n_neighbors=1).fit(reference_points)
    dist, _ = tree.kneighbors(xyz[rng.choice(xyz.shape[0], 20_000, replace=False)])
    median_m = float(np.median(dist))
    # Observed 0.0195 m: the two decoders' calibrations differ slightly.  A wrong axis
    # convention or scale would give metres.
    assert median_m == pytest.approx(0.0195, abs=0.003)
    assert float(np.percentile(dist, 90)) < 0.15


def test_velodyne_registry_name_and_memoryview(scans: list[tuple[int, bytes]]) -> None:
    frame = decode_lidar("velodyne_msgs/VelodyneScan", memoryview(scans[0][1]), 1)
    assert frame.points.shape == (POINTS_PER_SCAN[0], 4)


def _scan_cdr(packets: list[bytes], stamp_ns: int = 5 * 10**9 + 7) -> bytes:
    ts = _typestore()
    pkt = ts.types["velodyne_msgs/msg/VelodynePacket"]
    time = ts.types["builtin_interfaces/msg/Time"]
    msg = ts.types["velodyne_msgs/msg/VelodyneScan"](
        header=ts.types["std_msgs/msg/Header"](
            stamp=time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id="v"
        ),
        packets=[
            pkt(stamp=time(sec=5, nanosec=k), data=np.frombuffer(p, np.uint8))
            for k, p in enumerate(packets)
        ],
    )
    return bytes(ts.serialize_cdr(msg, "velodyne_msgs/msg/VelodyneScan"))


def test_empty_scan_gives_empty_frame() -> None:
    frame = decode_velodyne_scan(_scan_cdr([]), 3)
    assert frame.points.shape == (0, 4) and frame.header_stamp_ns == 5 * 10**9 + 7


def test_unknown_model_is_a_decode_error() -> None:
    with pytest.raises(
        DecodeError,
        match="VelodyneScan with 2 packets: velodyne-decoder rejected it: .*unsupported Velodyne model",
    ):
        decode_velodyne_scan(_scan_cdr([bytes(VELODYNE_PACKET_BYTES)] * 2), 0)


def test_truncated_and_corrupt_scans() -> None:
    cdr = _scan_cdr([bytes(VELODYNE_PACKET_BYTES)] * 3)
    with pytest.raises(
        DecodeError, match=r"VelodyneScan: packets\[2\].data at offset \d+ needs 1206 bytes"
    ):
        decode_velodyne_scan(cdr[:-3], 0)
    with pytest.raises(
        DecodeError, match=r"packets length 3 at offset 20 needs at least 3642 bytes but only"
    ):
        decode_velodyne_scan(cdr[:-100], 0)
    count_at = cdr.index(struct.pack("<I", 3), 4 + 8 + 4 + 2)
    bad = cdr[:count_at] + struct.pack("<I", 10**6) + cdr[count_at + 4 :]
    with pytest.raises(
        DecodeError, match=r"packets length 1000000 at offset \d+ needs at least 1214000000 bytes"
    ):
        decode_velodyne_scan(bad, 0)
