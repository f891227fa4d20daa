"""Fuzz targets shared by the hardening tests (hypothesis) and ``benchmarks/bench_fuzz.py``.

A target is a set of valid seed inputs built through the project's own encoders, a
mutator and a ``run`` function that feeds one input to a decoder.  Mutations are
lists of integer triples ``(op, a, b)`` that :func:`mutate_bytes` maps onto any byte
string, so hypothesis (which shrinks the triples) and the benchmark (which draws them
from a numpy generator) exercise exactly the same code.

The contract under test: only the project's own errors (:class:`RdbevError`) may
escape a decoder; anything else (IndexError, struct.error, OverflowError, MemoryError,
a segfault) is a bug.

Run one target by itself (the velodyne target runs this way, in a child process, since
velodyne-decoder is C++ and a crash there would kill the test runner)::

    PYTHONPATH=tests python -m support.fuzz_targets velodyne --inputs 300 --seed 0
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import struct
import tempfile
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from support.captures import Section, build_pcapng, udp_frame

from rdbev_data.config import default_rig, load_rig, rig_from_dict, rig_to_dict, rig_to_toml
from rdbev_data.errors import RdbevError
from rdbev_data.lidar import decode_pointcloud2, decode_velodyne_scan, encode_pointcloud2
from rdbev_data.lidar._cdr import CdrWriter
from rdbev_data.radar import (
    CubeAssembler,
    decode_radar_cube_msg,
    encode_frame_datagrams,
    encode_radar_cube_msg,
    make_datagram_batch,
)
from rdbev_data.records import BinProperties, CubeFrame, StreamKind
from rdbev_data.sources import LogWriter, encode_packet_cdr, open_log

Op = tuple[int, int, int]
N_OPS = 9
# Values that sit on boundaries of the integer fields of every format read here.
INTERESTING = (
    0,
    1,
    2,
    3,
    4,
    7,
    8,
    12,
    16,
    22,
    0x7F,
    0x80,
    0xFF,
    0x100,
    0x7FFF,
    0x8000,
    0xFFFF,
    0x10000,
    0x7FFFFFFF,
    0x80000000,
    0xFFFFFFFF,
    0xFFFFFFFE,
    1206,
    1458,
)


def mutate_bytes(data: bytes, ops: Sequence[Op]) -> bytes:
    """Apply byte-level mutations; every op is valid for any input (positions wrap).

    op 0 flip a bit, 1 set a byte, 2/3 write an interesting 32-bit value little/big
    endian, 4 truncate, 5 delete a range, 6 insert bytes, 7 duplicate a range, 8 write
    an interesting 16-bit value (big endian)."""
    buf = bytearray(data)
    for op, a, b in ops:
        n = len(buf)
        op %= N_OPS
        if op == 6:
            pos = a % (n + 1)
            buf[pos:pos] = bytes((b >> (8 * k)) & 0xFF for k in range(b % 7 + 1))
            continue
        if n == 0:
            continue
        pos = a % n
        if op == 0:
            buf[pos] ^= 1 << (b % 8)
        elif op == 1:
            buf[pos] = b & 0xFF
        elif op in (2, 3):
            value = INTERESTING[b % len(INTERESTING)]
            if b & 0x100:
                value = (value + (b >> 9) % 5 - 2) & 0xFFFFFFFF
            raw = struct.pack("<I" if op == 2 else ">I", value)
            buf[pos : pos + 4] = raw[: max(0, min(4, n - pos))]
        elif op == 4:
            del buf[pos:]
        elif op == 5:
            del buf[pos : pos + 1 + b % 64]
        elif op == 7:
            piece = buf[pos : pos + 1 + b % 256]
            at = (b >> 8) % (n + 1)
            buf[at:at] = piece
        elif op == 8:
            raw = struct.pack(">H", INTERESTING[b % len(INTERESTING)] & 0xFFFF)
            buf[pos : pos + 2] = raw[: max(0, min(2, n - pos))]
    return bytes(buf)


def random_ops(rng: np.random.Generator, max_ops: int = 8) -> list[Op]:
    """Mutation ops drawn from ``rng`` (the benchmark's generator)."""
    k = int(rng.integers(1, max_ops + 1))
    ops = rng.integers(0, 2**31, size=(k, 3))
    return [(int(o), int(a), int(b)) for o, a, b in ops]


def reraise_foreign(func: Callable[[], Any]) -> None:
    """Run ``func``; the project's own errors are expected, anything else escapes."""
    with contextlib.suppress(RdbevError):
        func()


# -- SMS datagrams -------------------------------------------------------------------------

_PROPS = BinProperties(speed_per_bin_mps=0.1, range_per_bin_m=0.3, bins_per_speed=10.0)


def _cube_frame(shape: tuple[int, ...], seed: int, counter: int) -> CubeFrame:
    rng = np.random.default_rng(seed)
    cube = rng.integers(-32768, 32768, size=(*shape, 2), dtype=np.int16)
    return CubeFrame(
        cube=cube,
        frame_counter=counter,
        sensor_time=(counter % 1000 + 1) << 32,
        time_ns=0,
        bin_properties=_PROPS,
    )


def sms_seeds() -> list[list[bytes]]:
    """Datagram streams of three small frames each, in a few encodings."""
    seeds = []
    for k, (little, size, padding, excess) in enumerate(
        [(False, 100, 0, 0), (True, 120, 3, 0), (False, 200, 0, 10), (False, 1458, 0, 0)]
    ):
        counter = 65530 if k == 0 else 0
        dgs: list[bytes] = []
        for f in range(3):
            frame = _cube_frame(
                (1, 2, 5, 4), seed=10 * k + f, counter=(4_294_967_294 + f) & 0xFFFFFFFF
            )
            out = encode_frame_datagrams(
                frame,
                message_counter=counter,
                little_endian=little,
                datagram_size=size,
                padding_bytes=padding,
                excess_bytes=excess,
            )
            counter = (counter + len(out)) % 65536
            dgs.extend(out)
        seeds.append(dgs)
    return seeds


def mutate_datagrams(dgs: list[bytes], ops: Sequence[Op]) -> list[bytes]:
    """List-level damage (drop, duplicate, swap, insert junk) and byte damage inside
    single datagrams, chosen by the same op triples."""
    out = list(dgs)
    for op, a, b in ops:
        if not out:
            out.append(bytes(b % 16))
            continue
        i = a % len(out)
        kind = op % 6
        if kind == 0:
            del out[i]
        elif kind == 1:
            out.insert(b % (len(out) + 1), out[i])
        elif kind == 2:
            j = b % len(out)
            out[i], out[j] = out[j], out[i]
        elif kind == 3:
            out.insert(i, mutate_bytes(out[b % len(out)][:40], [(b, a, b >> 3)]))
        else:
            out[i] = mutate_bytes(out[i], [(b, a >> 4, b >> 5)])
    return out


def run_sms(dgs: list[bytes], n_batches: int, keep_incomplete: bool, two_ports: bool) -> None:
    """Feed the datagrams in ``n_batches`` batches (two UDP ports when ``two_ports``);
    the counters must stay consistent with what was fed."""

    def go() -> None:
        assembler = CubeAssembler(keep_incomplete=keep_incomplete)
        n = len(dgs)
        bounds = np.linspace(0, n, max(1, n_batches) + 1).astype(int)
        frames = []
        ports = np.where(np.arange(n) % 3 == 0, 55556, 55555) if two_ports else 55555
        ports_arr = np.broadcast_to(np.asarray(ports), (n,))
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            if hi > lo:
                batch = make_datagram_batch(
                    dgs[lo:hi], np.arange(lo, hi) * 1000, ports_arr[lo:hi].copy()
                )
                frames.extend(assembler.feed(batch))
        frames.extend(assembler.flush())
        totals = assembler.stats.to_dict()["totals"]
        if totals["datagrams"] != n:
            raise AssertionError(f"{totals['datagrams']} datagrams counted, {n} fed")
        kept = totals["frames_complete"] + totals["frames_kept_incomplete"]
        if len(frames) != kept:
            raise AssertionError(f"{len(frames)} frames returned, stats say {kept}")
        for frame in frames:
            if frame.cube.dtype != np.int16 or frame.cube.ndim != 5 or frame.cube.shape[4] != 2:
                raise AssertionError(f"bad cube {frame.cube.dtype} {frame.cube.shape}")

    reraise_foreign(go)


# -- PointCloud2 ---------------------------------------------------------------------------


def _generic_cloud(big: bool, organized: bool) -> bytes:
    """PointCloud2 with float64 x, y, z, uint16 intensity, padding, row padding."""
    rng = np.random.default_rng(5)
    height, width = (2, 3) if organized else (1, 5)
    point_step, row_step = 32, 32 * width + (8 if organized else 0)
    o = ">" if big else "<"
    data = bytearray(row_step * height)
    for r in range(height):
        for c in range(width):
            at = r * row_step + c * point_step
            x, y, z = rng.normal(size=3)
            struct.pack_into(o + "dddH", data, at, x, y, z, int(rng.integers(0, 65535)))
    w = CdrWriter()
    w.stamp_ns(1_700_000_000_123_456_789)
    w.string("velodyne")
    w.u32(height)
    w.u32(width)
    w.u32(4)
    for name, offset, dtype in (("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("intensity", 24, 4)):
        w.string(name)
        w.u32(offset)
        w.u8(dtype)
        w.u32(1)
    w.u8(1 if big else 0)
    w.u32(point_step)
    w.u32(row_step)
    w.u32(len(data))
    w.raw(bytes(data))
    w.u8(1)
    return w.getvalue()


def pointcloud2_seeds() -> list[bytes]:
    rng = np.random.default_rng(3)
    n = 12
    xyzi = rng.normal(size=(4, n)).astype(np.float32)
    xyzi[0, 3] = np.nan
    xirt = encode_pointcloud2(
        *xyzi, np.arange(n, dtype=np.uint16), np.zeros(n, np.float32), 1_700_000_000_000_000_000
    )
    return [xirt, _generic_cloud(False, False), _generic_cloud(True, True)]


def run_pointcloud2(cdr: bytes) -> None:
    def go() -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # garbage must not print warnings
            frame = decode_pointcloud2(cdr, 7)
        if frame.points.dtype != np.float32 or frame.points.ndim != 2:
            raise AssertionError(f"bad points {frame.points.dtype} {frame.points.shape}")
        if frame.points.shape[1] != 4 or not np.isfinite(frame.points).all():
            raise AssertionError("points must be finite (N, 4)")

    reraise_foreign(go)


# -- edgefirst RadarCube -------------------------------------------------------------------


def radar_cube_seeds() -> list[bytes]:
    return [
        encode_radar_cube_msg(_cube_frame((2, 2, 3, 4), seed=1, counter=9)),
        encode_radar_cube_msg(_cube_frame((1, 1, 2, 2), seed=2, counter=0)),
    ]


def run_radar_cube(cdr: bytes) -> None:
    def go() -> None:
        frame = decode_radar_cube_msg(cdr, 5)
        if frame.cube.dtype != np.int16 or frame.cube.ndim != 5 or frame.cube.shape[4] != 2:
            raise AssertionError(f"bad cube {frame.cube.dtype} {frame.cube.shape}")

    reraise_foreign(go)


# -- Velodyne packets ----------------------------------------------------------------------

_VELODYNE_MODELS = {
    "vlp16": (0x22, (0xEEFF,)),
    "vls128": (0xA1, (0xEEFF, 0xDDFF, 0xCCFF, 0xBBFF)),
}


def velodyne_packet(model: str, azimuth0: int, seed: int) -> bytes:
    """One 1206-byte Velodyne data packet (12 firing blocks, timestamp, factory bytes)."""
    byte, flags = _VELODYNE_MODELS[model]
    rng = np.random.default_rng(seed)
    out = bytearray()
    for b in range(12):
        out += struct.pack("<HH", flags[b % len(flags)], (azimuth0 + 20 * b) % 36000)
        for _ in range(32):
            out += struct.pack("<HB", int(rng.integers(100, 20000)), int(rng.integers(0, 255)))
    out += struct.pack("<IBB", 123_456, 0x37, byte)
    return bytes(out)


def velodyne_scan_cdr(packets: Sequence[bytes], stamp_ns: int = 5 * 10**9 + 7) -> bytes:
    """CDR of a velodyne_msgs/msg/VelodyneScan holding ``packets``."""
    w = CdrWriter()
    w.stamp_ns(stamp_ns)
    w.string("velodyne")
    w.u32(len(packets))
    for k, p in enumerate(packets):
        w.stamp_ns(stamp_ns + k)
        w.raw(p)
    return w.getvalue()


def velodyne_seeds() -> list[bytes]:
    return [
        velodyne_scan_cdr([velodyne_packet("vlp16", 240 * k, k) for k in range(3)]),
        velodyne_scan_cdr([velodyne_packet("vls128", 80 * k, k) for k in range(2)]),
    ]


def mutate_velodyne(cdr: bytes, ops: Sequence[Op]) -> bytes:
    """Byte mutations, half of them aimed at the packets' factory bytes and flags (the
    model byte decides which decoder velodyne-decoder runs)."""
    aimed: list[Op] = []
    for op, a, b in ops:
        if b & 1:
            packet = (a >> 12) % max(1, (len(cdr) - 28) // 1214)
            base = 28 + packet * 1214 + 8
            where = (1204, 1205, 0, 1, 100, 101)[a % 6] if a & 2 else a % 1206
            aimed.append((op, base + where, b >> 1))
        else:
            aimed.append((op, a, b))
    return mutate_bytes(cdr, aimed)


def run_velodyne(cdr: bytes) -> None:
    def go() -> None:
        frame = decode_velodyne_scan(cdr, 5)
        if frame.points.dtype != np.float32 or frame.points.shape[1:] != (4,):
            raise AssertionError(f"bad points {frame.points.dtype} {frame.points.shape}")

    reraise_foreign(go)


# -- log files -----------------------------------------------------------------------------

_T0 = 1_700_000_000_000_000_000
_PORT = 55555


def _tiny_events() -> list[tuple[int, str, bytes]]:
    """Two radar frames (6 datagrams) and two LiDAR scans of 6 points."""
    events = []
    counter = 0
    for f in range(2):
        frame = _cube_frame((1, 2, 3, 2), seed=f, counter=100 + f)
        dgs = encode_frame_datagrams(frame, message_counter=counter, datagram_size=100)
        counter += len(dgs)
        t = _T0 + f * 55_555_555
        events.extend((t + j * 1000, "radar", d) for j, d in enumerate(dgs))
    rng = np.random.default_rng(0)
    for k in range(2):
        xyzi = rng.normal(size=(4, 6)).astype(np.float32)
        cdr = encode_pointcloud2(
            *xyzi, np.zeros(6, np.uint16), np.zeros(6, np.float32), _T0 + k * 10**8
        )
        events.append((_T0 + k * 10**8 + 500, "lidar", cdr))
    events.sort(key=lambda e: e[0])
    return events


def log_file_seeds(folder: Path) -> dict[str, bytes]:
    """Bytes of tiny logs: pcap, pcapng, MCAP (chunked, with summary), ROS 1 bag."""
    folder.mkdir(parents=True, exist_ok=True)
    events = _tiny_events()
    out: dict[str, bytes] = {}
    with LogWriter(folder / "seed.pcap", "pcap") as w:
        for t, kind, data in events:
            if kind == "radar":
                w.write_datagram(t, _PORT, data)
    out["pcap"] = (folder / "seed.pcap").read_bytes()
    section = Section(
        interfaces=[(1, 9, 0), (1, None, 0)],
        blocks=[("epb", 0, t, udp_frame(d, _PORT)) for t, k, d in events if k == "radar"][:4]
        + [("spb", udp_frame(events[0][2], _PORT)), ("nrb",)]
        + [("epb", 1, 1000, udp_frame(b"\x7e" * 30, _PORT + 1))],
    )
    out["pcapng"] = build_pcapng([section, Section(big=True, interfaces=[(101, 6, 3)])])
    for fmt, name in (("mcap", "seed.mcap"), ("rosbag1", "seed.bag")):
        with LogWriter(folder / name, fmt) as w:
            w.add_stream("/radar/packets", "ethernet_msgs/msg/Packet")
            w.add_stream("/lidar/points", "sensor_msgs/msg/PointCloud2")
            for t, kind, data in events:
                if kind == "radar":
                    w.write("/radar/packets", t, encode_packet_cdr(data, t, receiver_port=_PORT))
                else:
                    w.write("/lidar/points", t, data)
        out[fmt] = (folder / name).read_bytes()
    return out


_SUFFIX = {"pcap": ".pcap", "pcapng": ".pcapng", "mcap": ".mcap", "rosbag1": ".bag"}


def run_log_file(data: bytes, fmt: str, folder: Path) -> None:
    """Write the bytes to a file and read everything in it: streams, messages, batches
    of every datagram stream, and the SMS frames in them."""
    path = folder / f"fuzz-{os.getpid()}{_SUFFIX[fmt]}"
    path.write_bytes(data)

    def go() -> None:
        reader = open_log(path)
        streams = reader.streams()
        for _ in reader.messages():
            pass
        radar = [s.name for s in streams if s.kind == StreamKind.RADAR_DATAGRAMS]
        if radar:
            assembler = CubeAssembler()
            for batch in reader.datagram_batches(radar, max_datagrams=4):
                assembler.feed(batch)
            assembler.flush()
        if reader.truncated_at is not None and not 0 <= reader.truncated_at <= len(data):
            raise AssertionError(f"truncated_at {reader.truncated_at} outside the file")

    try:
        reraise_foreign(go)
    finally:
        path.unlink(missing_ok=True)


# -- rig configuration ---------------------------------------------------------------------

_ODD_VALUES: tuple[Any, ...] = (
    0,
    -1,
    1,
    2**31,
    2**63,
    10**400,
    -(10**400),
    0.0,
    -0.0,
    1e308,
    float("inf"),
    float("-inf"),
    float("nan"),
    "",
    "x",
    "\x00",
    "receive",
    "height",
    True,
    False,
    [],
    [0],
    [[0]],
    [["a"]],
    [[1.5]],
    [[None]],
    [[True]],
    ["A", "B"],
    [1.0, 2.0],
    {},
    {"a": 1},
    None,
)


def rig_dict_seed() -> dict[str, Any]:
    return rig_to_dict(default_rig())


def mutate_rig_dict(data: dict[str, Any], ops: Sequence[Op]) -> dict[str, Any]:
    """Replace, delete or add keys of the rig dict (values from :data:`_ODD_VALUES`)."""
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    sections = ["radar", "lidar", "labels"]
    for op, a, b in ops:
        kind = op % 5
        value = _ODD_VALUES[b % len(_ODD_VALUES)]
        if kind == 0:
            section = sections[a % 3]
            table = out.get(section)
            if isinstance(table, dict) and table:
                key = sorted(table)[(a >> 2) % len(table)]
                table[key] = value
        elif kind == 1:
            section = sections[a % 3]
            table = out.get(section)
            if isinstance(table, dict) and table:
                del table[sorted(table)[(a >> 2) % len(table)]]
        elif kind == 2:
            out[sections[a % 3] if a & 4 else "name"] = value
        elif kind == 3:
            table = out.get(sections[a % 3])
            if isinstance(table, dict):
                table[f"unknown_{a % 3}"] = value
        else:
            out[["bogus", "radar", "lidar"][a % 3]] = value
    return out


def run_rig_dict(data: dict[str, Any]) -> None:
    reraise_foreign(lambda: rig_from_dict(data, where="fuzz"))


def rig_text_seed() -> bytes:
    return rig_to_toml(default_rig()).encode()


def run_rig_text(text: bytes, folder: Path) -> None:
    path = folder / f"rig-{os.getpid()}.toml"
    path.write_bytes(text)
    try:
        reraise_foreign(lambda: load_rig(path))
    finally:
        path.unlink(missing_ok=True)


# -- the engine the benchmark (and the velodyne child process) uses --------------------------


@dataclass
class Engine:
    """One target's seeds and a ``step(rng)`` that mutates one seed and runs it."""

    name: str
    step: Callable[[np.random.Generator], None]


def make_engines(folder: Path) -> dict[str, Engine]:
    sms = sms_seeds()
    pc2 = pointcloud2_seeds()
    cubes = radar_cube_seeds()
    velo = velodyne_seeds()
    logs = log_file_seeds(folder / "seeds")
    rig = rig_dict_seed()
    rig_text = rig_text_seed()

    def pick(rng: np.random.Generator, items: Sequence[Any]) -> Any:
        return items[int(rng.integers(0, len(items)))]

    def sms_step(rng: np.random.Generator) -> None:
        dgs = mutate_datagrams(pick(rng, sms), random_ops(rng, 10))
        run_sms(dgs, int(rng.integers(1, 5)), bool(rng.integers(0, 2)), bool(rng.integers(0, 2)))

    def file_step(fmt: str) -> Callable[[np.random.Generator], None]:
        def step(rng: np.random.Generator) -> None:
            run_log_file(mutate_bytes(logs[fmt], random_ops(rng, 4)), fmt, folder)

        return step

    engines = {
        "sms": Engine("sms", sms_step),
        "pointcloud2": Engine(
            "pointcloud2",
            lambda rng: run_pointcloud2(mutate_bytes(pick(rng, pc2), random_ops(rng))),
        ),
        "radar_cube": Engine(
            "radar_cube",
            lambda rng: run_radar_cube(mutate_bytes(pick(rng, cubes), random_ops(rng))),
        ),
        "velodyne": Engine(
            "velodyne",
            lambda rng: run_velodyne(mutate_velodyne(pick(rng, velo), random_ops(rng, 4))),
        ),
        "rig_dict": Engine(
            "rig_dict", lambda rng: run_rig_dict(mutate_rig_dict(rig, random_ops(rng, 4)))
        ),
        "rig_text": Engine(
            "rig_text",
            lambda rng: run_rig_text(mutate_bytes(rig_text, random_ops(rng, 4)), folder),
        ),
    }
    for fmt in logs:
        engines[f"file_{fmt}"] = Engine(f"file_{fmt}", file_step(fmt))
    return engines


def failure_key(exc: BaseException) -> str:
    """Where an unexpected exception came from: type and innermost project frame."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "rdbev_data" in f.filename] or frames
    last = ours[-1] if ours else None
    where = f"{Path(last.filename).name}:{last.lineno}" if last else "?"
    return f"{type(exc).__name__} at {where}"


def fuzz(engine: Engine, inputs: int, seed: int) -> dict[str, Any]:
    """Run ``inputs`` generated inputs; returns counts and distinct failures (by type and
    place, with the first message seen)."""
    rng = np.random.default_rng(seed)
    failures: dict[str, dict[str, Any]] = {}
    for _ in range(inputs):
        try:
            engine.step(rng)
        except Exception as exc:  # the point: anything but RdbevError is a finding
            found = failures.setdefault(failure_key(exc), {"count": 0, "example": str(exc)[:160]})
            found["count"] += 1
    return {"target": engine.name, "inputs": inputs, "failures": failures}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("target")
    parser.add_argument("--inputs", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rdbev-fuzz-") as tmp:
        engine = make_engines(Path(tmp))[args.target]
        print(json.dumps(fuzz(engine, args.inputs, args.seed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
