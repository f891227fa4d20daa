"""Logs and CLI helpers of the hardening tests.

Logs come from ``tests/ingest/ingest_logs.py`` (every container through the project's
encoders); this module adds a pcapng variant, an uncompressed-MCAP variant (so a cut
inside its chunk can deliver the messages before the cut), independent walkers giving
where each record of a log ends, and :func:`invoke`, which runs a CLI command and checks
the CLI contract (exit 0 or 1, never a traceback, an error is one line).
"""

from __future__ import annotations

import struct
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from click.testing import CliRunner, Result

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "ingest"))
sys.path.insert(0, str(HERE.parent / "sources"))

from ingest_logs import (  # noqa: E402,F401
    LIDAR_TOPIC,
    PORT,
    RADAR_TOPIC,
    SMALL_SHAPE,
    T0_NS,
    SynthLog,
    small_rig,
    write_log,
    write_rig,
)
from rdbev_cli.main import cli  # noqa: E402
from sources_helpers import Section, build_pcapng  # noqa: E402

from rdbev_data.config import RigConfig, rig_to_toml  # noqa: E402,F401
from rdbev_data.sources import LogWriter, open_log  # noqa: E402
from rdbev_data.store import open_dataset  # noqa: E402

__all__ = [
    "LIDAR_TOPIC",
    "PORT",
    "RADAR_TOPIC",
    "SynthLog",
    "invoke",
    "small_rig",
    "write_log",
    "write_rig",
]


def invoke(args: list[str], expect: tuple[int, ...] = (0, 1)) -> Result:
    """Run ``rdbev ARGS`` in-process and check the CLI contract: the exit code is one of
    ``expect``, no exception escaped (a swallowed traceback would also exit 1), and an
    error is a single ``error: ...`` line on stderr."""
    result = CliRunner().invoke(cli, args)
    exc = result.exception
    assert exc is None or isinstance(exc, SystemExit), (
        f"rdbev {' '.join(args)} raised {type(exc).__name__}: {exc}"
    )
    assert result.exit_code in expect, (
        f"rdbev {' '.join(args)} exited {result.exit_code}: {result.output[-2000:]}"
    )
    assert "Traceback" not in result.output
    if result.exit_code == 1 and args[0] != "validate":
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return result


# -- container variants ----------------------------------------------------------------------


def pcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(time_ns, frame offset, frame length) of each record of a little-endian ns pcap."""
    out, pos = [], 24
    while pos + 16 <= len(data):
        sec, frac, caplen, _ = struct.unpack_from("<IIII", data, pos)
        if pos + 16 + caplen > len(data):
            break
        out.append((sec * 10**9 + frac, pos + 16, caplen))
        pos += 16 + caplen
    return out


def pcap_to_pcapng(pcap: Path, out: Path) -> None:
    """The same frames as EPBs of a pcapng (nanosecond interface)."""
    data = pcap.read_bytes()
    blocks = [("epb", 0, t, data[a : a + n]) for t, a, n in pcap_records(data)]
    out.write_bytes(build_pcapng([Section(interfaces=[(1, 9, 0)], blocks=blocks)]))


def rewrite_mcap_uncompressed(src: Path, dst: Path) -> None:
    """The messages of the MCAP ``src`` in an MCAP with one uncompressed chunk."""
    reader = open_log(src)
    types = {s.name: s.msgtype for s in reader.streams()}
    with LogWriter(dst, "mcap", compression="none") as w:
        for name, msgtype in types.items():
            w.add_stream(name, msgtype)
        for m in reader.messages():
            w.write(m.stream, m.time_ns, bytes(m.payload))


def write_pcapng_log(path: Path, **kw) -> SynthLog:
    """``write_log(..., "pcap")`` with the radar capture converted to pcapng."""
    log = write_log(path, "pcap", **kw)
    pcap_to_pcapng(path / "radar.pcap", path / "radar.pcapng")
    (path / "radar.pcap").unlink()
    return log


def write_uncompressed_mcap_log(path: Path, **kw) -> SynthLog:
    path.parent.mkdir(parents=True, exist_ok=True)
    log = write_log(path.with_name(path.name + ".zstd.mcap"), "mcap", **kw)
    rewrite_mcap_uncompressed(log.path, path)
    log.path.unlink()
    log.path = path
    return log


# -- where records end (independent of the readers under test) --------------------------------


def pcap_record_ends(data: bytes) -> list[int]:
    return [a + n for _, a, n in pcap_records(data)]


def pcapng_packet_ends(data: bytes) -> list[int]:
    out, pos = [], 0
    while pos + 12 <= len(data):
        btype, blen = struct.unpack_from("<II", data, pos)
        if btype == 6:
            out.append(pos + blen)
        pos += blen
    return out


def mcap_message_ends(data: bytes) -> list[int]:
    """File offsets where each Message record ends, inside uncompressed chunks too."""
    out = []

    def walk(pos: int, end: int) -> None:
        while pos + 9 <= end:
            op = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            body = pos + 9
            if op == 0x05:
                out.append(body + length)
            elif op == 0x06:
                (clen,) = struct.unpack_from("<I", data, body + 28)
                assert data[body + 32 : body + 32 + clen] == b"", "chunk must be uncompressed"
                (rlen,) = struct.unpack_from("<Q", data, body + 32 + clen)
                start = body + 32 + clen + 8
                walk(start, start + rlen)
            pos = body + length

    walk(8, len(data))
    return out


@dataclass
class Delivered:
    """What a reader must deliver from a log cut at a byte: radar frames whose datagrams
    all lie before the cut (by index into the log's frames) and LiDAR scans before it."""

    radar: list[int]
    lidar: list[int]


def delivered_before(
    log: SynthLog, n_radar_msgs: int | None, n_lidar_msgs: int | None
) -> Delivered:
    """Frames complete when only the first ``n_radar_msgs`` radar datagrams and the first
    ``n_lidar_msgs`` LiDAR messages arrived (None: all).  Frames are sent one after the
    other, so frame k is complete when its last datagram arrived."""
    per_frame = _datagrams_per_frame(log)
    last = np.cumsum(per_frame)  # datagrams up to and including frame k
    n_r = last[-1] if n_radar_msgs is None else n_radar_msgs
    radar = [k for k in range(len(per_frame)) if last[k] <= n_r]
    n_l = len(log.lidar_times) if n_lidar_msgs is None else n_lidar_msgs
    return Delivered(radar=radar, lidar=list(range(min(n_l, len(log.lidar_times)))))


def _datagrams_per_frame(log: SynthLog) -> list[int]:
    from rdbev_data.radar import encode_frame_datagrams
    from rdbev_data.records import CubeFrame

    return [
        len(encode_frame_datagrams(CubeFrame(cube=c, frame_counter=0, sensor_time=0, time_ns=0)))
        for c in log.cubes
    ]


def check_dataset_matches_log(out: Path, log: SynthLog) -> int:
    """Every stored frame is bit-exact to the log frame it claims to be (radar frame
    counter ``1000 + i``, LiDAR time); returns the number of frames."""
    ds = open_dataset(out)
    lidar_index = {t: i for i, t in enumerate(log.lidar_times)}
    total = 0
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        counters = seq.radar_frame_counter
        for k in range(seq.n_frames):
            i = int(counters[k]) - 1000
            np.testing.assert_array_equal(seq.cube(k), log.cubes[i])
            assert int(seq.radar_time_ns[k]) == log.radar_times[i]
            j = lidar_index[int(seq.lidar_time_ns[k])]
            np.testing.assert_array_equal(seq.points(k), log.points[j])
        total += seq.n_frames
    return total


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

    Frames are written in list order (the order they arrived in), each stamped with its
    clock value: ``fmt`` "pcap" writes radar.pcap (record times as given, in file
    order) and lidar.mcap beside it in the folder ``path``; "mcap" writes one file.
    Cubes have ``shape`` (chirp, rx, range, doppler); ``full_range`` draws them from all
    of int16 (incompressible, for a dataset of a known size)."""
    from rdbev_data.lidar import encode_pointcloud2
    from rdbev_data.radar import encode_frame_datagrams
    from rdbev_data.records import CubeFrame
    from rdbev_data.sources import encode_packet_cdr

    rng = np.random.default_rng(seed)
    lo, hi = (-32768, 32768) if full_range else (-2000, 2000)
    cubes = [rng.integers(lo, hi, size=(*shape, 2), dtype=np.int16) for _ in radar_clock_ns]
    points = []
    for k in range(len(lidar_clock_ns)):
        pts = rng.uniform(-30, 30, size=(50 + k, 4)).astype(np.float32)
        points.append(pts)
    radar_msgs: list[list[tuple[int, bytes]]] = []
    counter = 0
    for i, (t, cube) in enumerate(zip(radar_clock_ns, cubes, strict=True)):
        frame = CubeFrame(cube=cube, frame_counter=1000 + i, sensor_time=(i + 1) << 32, time_ns=t)
        dgs = encode_frame_datagrams(frame, message_counter=counter)
        counter = (counter + len(dgs)) % 65536
        radar_msgs.append([(t + 2000 * j, d) for j, d in enumerate(dgs)])
    lidar_msgs = []
    for t, pts in zip(lidar_clock_ns, points, strict=True):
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
        lidar_msgs.append((t, cdr))
    if fmt == "pcap":
        path.mkdir(parents=True, exist_ok=True)
        with LogWriter(path / "radar.pcap", "pcap") as pw:
            for frame_msgs in radar_msgs:
                for t, d in frame_msgs:
                    pw.write_datagram(t, PORT, d)
        with LogWriter(path / "lidar.mcap", "mcap") as mw:
            mw.add_stream(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2")
            for t, cdr in lidar_msgs:
                mw.write(LIDAR_TOPIC, t, cdr)
    else:
        with LogWriter(path, fmt) as w:
            w.add_stream(RADAR_TOPIC, "ethernet_msgs/msg/Packet")
            w.add_stream(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2")
            for frame_msgs in radar_msgs:
                for t, d in frame_msgs:
                    w.write(RADAR_TOPIC, t, encode_packet_cdr(d, t, receiver_port=PORT))
            for t, cdr in lidar_msgs:
                w.write(LIDAR_TOPIC, t, cdr)
    return SynthLog(path, cubes, list(radar_clock_ns), list(lidar_clock_ns), points, {})


def rig_with_cube(shape: tuple[int, int, int, int]) -> RigConfig:
    """The small test rig with radar cubes of ``shape`` (chirp, rx, range, doppler)."""
    import dataclasses

    rig = small_rig()
    n_chirp, n_rx, n_range, n_doppler = shape
    radar = dataclasses.replace(
        rig.radar,
        chirp_labels=tuple("ABCDEFGH"[:n_chirp]),
        chirp_tx=tuple((0,) for _ in range(n_chirp)),
        n_rx=n_rx,
        rx_positions_m=tuple(0.002 * i for i in range(n_rx)),
        n_range=n_range,
        n_doppler=n_doppler,
    )
    return dataclasses.replace(rig, radar=radar)
