"""Small synthetic raw logs, written through the project's encoders: the one log builder
of the tests (and of ``benchmarks/bench_ingest.py``).

:func:`radar_messages` turns cubes into SMS datagrams, :func:`lidar_message` a point
array into a PointCloud2 message, and :func:`write_messages` writes both streams in any
container (mcap, rosbag2, rosbag2-sqlite3, rosbag1, or pcap: ``radar.pcap`` with the
datagrams and ``lidar.mcap`` beside it in the folder ``path``).  :func:`write_log` (radar
at 18 Hz, LiDAR at 10 Hz, optional faults) and :func:`write_timed_log` (frames at given,
possibly jumping, receive times) are built on them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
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
DATAGRAM_SPACING_NS = 2000  # between the datagrams of one frame
FORMATS = ("mcap", "rosbag2", "rosbag2-sqlite3", "rosbag1", "pcap")


def small_rig() -> RigConfig:
    base = default_rig()
    radar: RadarConfig = replace(base.radar, n_range=SMALL_SHAPE[2], n_doppler=SMALL_SHAPE[3])
    return replace(base, radar=radar)


def rig_with_cube(shape: tuple[int, int, int, int]) -> RigConfig:
    """The small test rig with radar cubes of ``shape`` (chirp, rx, range, doppler)."""
    rig = small_rig()
    n_chirp, n_rx, n_range, n_doppler = shape
    radar = replace(
        rig.radar,
        chirp_labels=tuple("ABCDEFGH"[:n_chirp]),
        chirp_tx=tuple((0,) for _ in range(n_chirp)),
        n_rx=n_rx,
        rx_positions_m=tuple(0.002 * i for i in range(n_rx)),
        n_range=n_range,
        n_doppler=n_doppler,
    )
    return replace(rig, radar=radar)


def write_rig(path: Path) -> Path:
    path.write_text(rig_to_toml(small_rig()))
    return path


@dataclass
class SynthLog:
    path: Path
    cubes: list[np.ndarray]  # per radar frame, in send order
    radar_times: list[int]
    lidar_times: list[int]
    points: list[np.ndarray]
    injected: dict[str, int]


def radar_messages(
    cubes: Sequence[np.ndarray],
    times_ns: Sequence[int],
    *,
    counter_start: int = 0,
    little_endian: bool = False,
    faults: FaultSpec | None = None,
    fault_rng: np.random.Generator | None = None,
    injected: dict[str, int] | None = None,
) -> list[list[tuple[int, bytes]]]:
    """Per radar frame, its (receive time, SMS datagram) messages: frame ``i`` has frame
    counter ``1000 + i`` and sensor time ``(i + 1) << 32``, its datagrams follow ``times_ns[i]``
    :data:`DATAGRAM_SPACING_NS` apart, message counters run on from ``counter_start``.
    With ``faults``, :func:`inject_faults` (drawing from ``fault_rng``) changes each
    frame's datagrams and adds its counts to ``injected``."""
    out = []
    counter = counter_start
    for i, (t, cube) in enumerate(zip(times_ns, cubes, strict=True)):
        frame = CubeFrame(cube=cube, frame_counter=1000 + i, sensor_time=(i + 1) << 32, time_ns=t)
        dgrams = encode_frame_datagrams(frame, message_counter=counter, little_endian=little_endian)
        counter = (counter + len(dgrams)) % 65536
        if faults is not None:
            assert fault_rng is not None and injected is not None
            dgrams, counts = inject_faults(dgrams, faults, fault_rng)
            for k, v in counts.items():
                injected[k] = injected.get(k, 0) + v
        out.append([(t + j * DATAGRAM_SPACING_NS, d) for j, d in enumerate(dgrams)])
    return out


def lidar_message(time_ns: int, points: np.ndarray) -> bytes:
    """A PointCloud2 message (XYZIRT) of the float32 (N, 4) x, y, z, intensity points."""
    n = points.shape[0]
    return encode_pointcloud2(
        points[:, 0],
        points[:, 1],
        points[:, 2],
        points[:, 3],
        np.zeros(n, np.uint16),
        np.zeros(n, np.float32),
        time_ns,
    )


def write_messages(
    path: Path,
    fmt: str,
    messages: Iterable[tuple[int, str, bytes]],
    *,
    compression: str | None = None,
) -> None:
    """Write (time, "radar" | "lidar", payload) messages in the given order: radar
    payloads are SMS datagrams (UDP port :data:`PORT`; ``ethernet_msgs/msg/Packet`` on
    :data:`RADAR_TOPIC` in bags and MCAP), LiDAR payloads PointCloud2 messages on
    :data:`LIDAR_TOPIC`.  ``fmt`` is one of :data:`FORMATS`; ``compression`` goes to the
    MCAP writer."""
    messages = list(messages)
    mcap_kw = {} if compression is None else {"compression": compression}
    if fmt == "pcap":
        path.mkdir(parents=True, exist_ok=True)
        with LogWriter(path / "radar.pcap", "pcap") as pw:
            for t, kind, data in messages:
                if kind == "radar":
                    pw.write_datagram(t, PORT, data)
        with LogWriter(path / "lidar.mcap", "mcap", **mcap_kw) as mw:
            mw.add_stream(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2")
            for t, kind, data in messages:
                if kind == "lidar":
                    mw.write(LIDAR_TOPIC, t, data)
        return
    kwargs: dict[str, str] = dict(mcap_kw) if fmt == "mcap" else {}
    if fmt == "rosbag2-sqlite3":
        fmt, kwargs = "rosbag2", {"storage": "sqlite3"}
    with LogWriter(path, fmt, **kwargs) as w:
        w.add_stream(RADAR_TOPIC, "ethernet_msgs/msg/Packet")
        w.add_stream(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2")
        for t, kind, data in messages:
            if kind == "radar":
                w.write(RADAR_TOPIC, t, encode_packet_cdr(data, t, receiver_port=PORT))
            else:
                w.write(LIDAR_TOPIC, t, data)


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
    """A log with radar at 18 Hz and LiDAR at 10 Hz (none in ``lidar_gap``, seconds
    from the start); ``fmt`` is one of :data:`FORMATS`; messages in time order."""
    rng = np.random.default_rng(seed)
    n_radar = int(seconds * 18)
    n_lidar = int(seconds * 10)
    radar_times = [t0_ns + int(i * 1e9 / 18) + 3_000_000 for i in range(n_radar)]
    lidar_times = [t0_ns + int(i * 1e8) for i in range(n_lidar)]
    if lidar_gap is not None:
        lo, hi = (t0_ns + int(v * 1e9) for v in lidar_gap)
        lidar_times = [t for t in lidar_times if not lo <= t < hi]
    cubes = [
        rng.integers(-2000, 2000, size=(*SMALL_SHAPE, 2), dtype=np.int16) for _ in range(n_radar)
    ]
    points = [_points(rng, 500 + 10 * i) for i in range(len(lidar_times))]
    injected: dict[str, int] = {}
    frames = radar_messages(
        cubes,
        radar_times,
        counter_start=counter_start,
        little_endian=little_endian,
        faults=faults,
        fault_rng=np.random.default_rng(seed + 1),
        injected=injected,
    )
    events = [(t, "radar", d) for frame in frames for t, d in frame]
    events += [(t, "lidar", lidar_message(t, p)) for t, p in zip(lidar_times, points, strict=True)]
    events.sort(key=lambda e: e[0])
    write_messages(path, fmt, events)
    return SynthLog(path, cubes, radar_times, lidar_times, points, injected)


def write_timed_log(
    path: Path,
    fmt: str,
    radar_clock_ns: list[int],
    lidar_clock_ns: list[int],
    *,
    seed: int = 0,
    shape: tuple[int, int, int, int] = SMALL_SHAPE,
    full_range: bool = False,
) -> SynthLog:
    """A log whose frames carry the given (possibly jumping, repeated) receive times.

    Frames are written in list order (the order they arrived in), radar before LiDAR,
    each stamped with its clock value.  Cubes have ``shape`` (chirp, rx, range,
    doppler); ``full_range`` draws them from all of int16 (incompressible, for a
    dataset of a known size)."""
    rng = np.random.default_rng(seed)
    lo, hi = (-32768, 32768) if full_range else (-2000, 2000)
    cubes = [rng.integers(lo, hi, size=(*shape, 2), dtype=np.int16) for _ in radar_clock_ns]
    points = [
        rng.uniform(-30, 30, size=(50 + k, 4)).astype(np.float32)
        for k in range(len(lidar_clock_ns))
    ]
    frames = radar_messages(cubes, radar_clock_ns)
    events = [(t, "radar", d) for frame in frames for t, d in frame]
    events += [
        (t, "lidar", lidar_message(t, p)) for t, p in zip(lidar_clock_ns, points, strict=True)
    ]
    write_messages(path, fmt, events)
    return SynthLog(path, cubes, list(radar_clock_ns), list(lidar_clock_ns), points, {})
