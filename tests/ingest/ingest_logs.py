"""Small synthetic raw logs for ingest tests, written through the project's encoders."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rdbev_data.config import RadarConfig, RigConfig, default_rig, rig_to_toml
from rdbev_data.lidar import encode_pointcloud2
from rdbev_data.radar import FaultSpec, encode_frame_datagrams, inject_faults
from rdbev_data.records import CubeFrame
from rdbev_data.sources import LogWriter, encode_packet_cdr

SMALL_SHAPE = (2, 8, 16, 8)  # chirp, rx, range, doppler
RADAR_TOPIC = "/radar/packets"
LIDAR_TOPIC = "/lidar/points"
PORT = 55555
T0_NS = 1_700_000_000_000_000_000


def small_rig() -> RigConfig:
    base = default_rig()
    radar: RadarConfig = replace(base.radar, n_range=SMALL_SHAPE[2], n_doppler=SMALL_SHAPE[3])
    return replace(base, radar=radar)


@dataclass
class SynthLog:
    path: Path
    cubes: list[np.ndarray]  # per radar frame, in send order
    radar_times: list[int]
    lidar_times: list[int]
    points: list[np.ndarray]
    injected: dict[str, int]


def _cube(rng: np.random.Generator) -> np.ndarray:
    return rng.integers(-2000, 2000, size=(*SMALL_SHAPE, 2), dtype=np.int16)


def _points(rng: np.random.Generator, n: int) -> np.ndarray:
    pts = rng.uniform(-30, 30, size=(n, 4)).astype(np.float32)
    pts[:, 3] = rng.uniform(0, 1, n)
    return pts


def write_log(
    path: Path,
    fmt: str,
    *,
    seconds: float = 1.0,
    seed: int = 0,
    faults: FaultSpec | None = None,
    little_endian: bool = False,
    counter_start: int = 0,
    t0_ns: int = T0_NS,
    lidar_gap: tuple[float, float] | None = None,
) -> SynthLog:
    """A log with radar at 18 Hz and LiDAR at 10 Hz; ``fmt`` in mcap, rosbag2, rosbag1,
    rosbag2-sqlite3, pcap (radar.pcap + lidar.mcap in the folder ``path``)."""
    rng = np.random.default_rng(seed)
    n_radar = int(seconds * 18)
    n_lidar = int(seconds * 10)
    radar_times = [t0_ns + int(i * 1e9 / 18) + 3_000_000 for i in range(n_radar)]
    lidar_times = [t0_ns + int(i * 1e8) for i in range(n_lidar)]
    if lidar_gap is not None:
        lo, hi = (t0_ns + int(v * 1e9) for v in lidar_gap)
        lidar_times = [t for t in lidar_times if not lo <= t < hi]
    cubes = [_cube(rng) for _ in range(n_radar)]
    points = [_points(rng, 500 + 10 * i) for i in range(len(lidar_times))]
    events: list[tuple[int, str, bytes]] = []
    counter = counter_start
    injected: dict[str, int] = {}
    frng = np.random.default_rng(seed + 1)
    for i, (t, cube) in enumerate(zip(radar_times, cubes, strict=True)):
        frame = CubeFrame(cube=cube, frame_counter=1000 + i, sensor_time=(i + 1) << 32, time_ns=t)
        dgrams = encode_frame_datagrams(frame, message_counter=counter, little_endian=little_endian)
        counter = (counter + len(dgrams)) % 65536
        if faults is not None:
            dgrams, counts = inject_faults(dgrams, faults, frng)
            for k, v in counts.items():
                injected[k] = injected.get(k, 0) + v
        for j, d in enumerate(dgrams):
            events.append((t + j * 2000, "radar", d))
    for t, pts in zip(lidar_times, points, strict=True):
        n = pts.shape[0]
        cdr = encode_pointcloud2(
            pts[:, 0],
            pts[:, 1],
            pts[:, 2],
            pts[:, 3],
            np.zeros(n, np.uint16),
            np.zeros(n, np.float32),
            t,
        )
        events.append((t, "lidar", cdr))
    events.sort(key=lambda e: e[0])

    if fmt == "pcap":
        path.mkdir(parents=True, exist_ok=True)
        with LogWriter(path / "radar.pcap", "pcap") as pw:
            for t, kind, data in events:
                if kind == "radar":
                    pw.write_datagram(t, PORT, data)
        with LogWriter(path / "lidar.mcap", "mcap") as mw:
            mw.add_stream(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2")
            for t, kind, data in events:
                if kind == "lidar":
                    mw.write(LIDAR_TOPIC, t, data)
    else:
        kwargs = {}
        if fmt == "rosbag2-sqlite3":
            fmt, kwargs = "rosbag2", {"storage": "sqlite3"}
        with LogWriter(path, fmt, **kwargs) as w:
            w.add_stream(RADAR_TOPIC, "ethernet_msgs/msg/Packet")
            w.add_stream(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2")
            for t, kind, data in events:
                if kind == "radar":
                    w.write(RADAR_TOPIC, t, encode_packet_cdr(data, t, receiver_port=PORT))
                else:
                    w.write(LIDAR_TOPIC, t, data)
    return SynthLog(path, cubes, radar_times, lidar_times, points, injected)


def write_rig(path: Path) -> Path:
    path.write_text(rig_to_toml(small_rig()))
    return path
