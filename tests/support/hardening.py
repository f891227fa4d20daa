"""Logs and CLI helpers of the hardening tests.

Logs come from :mod:`support.logs` (every container through the project's encoders);
this module adds a pcapng variant, an uncompressed-MCAP variant (so a cut
inside its chunk can deliver the messages before the cut), independent walkers giving
where each record of a log ends, and :func:`invoke`, which runs a CLI command and checks
the CLI contract (exit 0 or 1, never a traceback, an error is one line).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from click.testing import CliRunner, Result
from rdbev_cli.main import cli
from support.captures import Section, build_pcapng
from support.logs import (  # noqa: F401 (re-exported for the hardening tests)
    LIDAR_TOPIC,
    PORT,
    RADAR_TOPIC,
    SMALL_SHAPE,
    T0_NS,
    SynthLog,
    rig_with_cube,
    small_rig,
    write_log,
    write_rig,
    write_timed_log,
)

from rdbev_data.config import rig_to_toml  # noqa: F401
from rdbev_data.sources import LogWriter, open_log
from rdbev_data.store import open_dataset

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
