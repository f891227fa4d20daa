"""Radar cube reassembly speed: datagrams/s, against baselines measured in this process.

Builds 20 frames of the reference size (2 x 8 x 200 x 128 complex int16, datagrams of
1,458 bytes) with the encoder, then times :class:`CubeAssembler` on them in batches of
8,192 datagrams (what the log readers deliver).  Baselines: a plain copy of the same
bytes (numpy memcpy, and ``bytes`` slicing per datagram), the assembler as it was
before (numpy header parser, cube decoded byte by byte) and a naive per-datagram
Python reassembler (struct + Python CRC + bytearray), timed on a subset.

    python benchmarks/bench_radar.py [--frames 20] [--repeat 3] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path
from unittest import mock

import numba
import numpy as np

from rdbev_data.radar import (
    CubeAssembler,
    crc16_ccitt_false,
    encode_frame_datagrams,
    make_datagram_batch,
    scan_headers,
)
from rdbev_data.radar import _assemble as radar_assemble
from rdbev_data.radar._kernels import next_wire_row, wire_position
from rdbev_data.records import CubeFrame, DatagramBatch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from radar.reference import parse_datagrams_reference  # noqa: E402 (tests/radar/reference.py)

TARGET_DPS = 500_000  # per core
TARGET_MEMCPY = 4.0  # at most this many times a memcpy of the same bytes


def build(n_frames: int) -> tuple[list[bytes], list[CubeFrame]]:
    rng = np.random.default_rng(0)
    datagrams: list[bytes] = []
    frames = []
    counter = 0
    for k in range(n_frames):
        cube = rng.integers(-32768, 32768, size=(2, 8, 200, 128, 2), dtype=np.int16)
        frame = CubeFrame(cube=cube, frame_counter=k, sensor_time=k << 32, time_ns=k * 55_555_555)
        dgs = encode_frame_datagrams(frame, message_counter=counter)
        counter = (counter + len(dgs)) % 65536
        datagrams += dgs
        frames.append(frame)
    return datagrams, frames


def batches(datagrams: list[bytes], size: int = 8192) -> list[DatagramBatch]:
    return [
        make_datagram_batch(
            datagrams[i : i + size], np.arange(i, min(i + size, len(datagrams))) * 50_000, 55555
        )
        for i in range(0, len(datagrams), size)
    ]


@numba.njit(cache=True, nogil=True)
def decode_pieces_before(
    src: np.ndarray,
    src_start: np.ndarray,
    length: np.ndarray,
    dst_start: np.ndarray,
    out: np.ndarray,
    dims: np.ndarray,
    out_strides: np.ndarray,
    real_offset: int,
    imag_offset: int,
    big_endian: bool,
) -> None:
    """``rdbev_data.radar._kernels.decode_pieces`` as it was before it moved elements
    as 32-bit words: each int16 assembled byte by byte (the "before" of the table)."""
    n_total = out.shape[0]
    n3, s3 = dims[3], out_strides[3]
    for i in range(src_start.shape[0]):
        e = dst_start[i] // 4
        count = min(length[i] // 4, n_total - e)
        if count <= 0:
            continue
        c1, c2, c3, o = wire_position(e, dims, out_strides)
        p = src_start[i]
        for _ in range(count):
            a = p + real_offset
            b = p + imag_offset
            if big_endian:
                vr = (np.int32(src[a]) << 8) | np.int32(src[a + 1])
                vi = (np.int32(src[b]) << 8) | np.int32(src[b + 1])
            else:
                vr = (np.int32(src[a + 1]) << 8) | np.int32(src[a])
                vi = (np.int32(src[b + 1]) << 8) | np.int32(src[b])
            out[o, 0] = vr - ((vr & 0x8000) << 1)
            out[o, 1] = vi - ((vi & 0x8000) << 1)
            p += 4
            c3 += 1
            o += s3
            if c3 == n3:
                c1, c2, c3, o = next_wire_row(c1, c2, o, dims, out_strides)


def assemble_before(data: list[DatagramBatch]) -> list[CubeFrame]:
    """:class:`CubeAssembler` with the header parser and cube decoder it had before
    (the numpy formulation of ``parse_datagrams``, kept in tests/radar/reference.py as the
    kernel's twin, and :func:`decode_pieces_before`)."""
    with (
        mock.patch.object(radar_assemble, "parse_datagrams", parse_datagrams_reference),
        mock.patch.object(radar_assemble, "decode_pieces", decode_pieces_before),
    ):
        assembler = CubeAssembler()
        out = [f for b in data for f in assembler.feed(b)]
        return out + assembler.flush()


def naive_assemble(datagrams: list[bytes]) -> int:
    """Per-datagram Python: parse the transport and debug headers, check the CRC,
    append the data bytes to the frame's bytearray in arrival order (no reordering,
    no gap handling), decode the cube with numpy on the footer.  Returns frames."""
    done = 0
    buf = bytearray()
    frame_counter = -1
    for dg in datagrams:
        h = dg[2]
        (length,) = struct.unpack_from(">H", dg, 3)
        if dg[0] != 0x7E or len(dg) < h + length:
            continue
        if struct.unpack_from(">H", dg, h - 2)[0] != crc16_ccitt_false(dg[: h - 2]):
            continue
        (_message_counter,) = struct.unpack_from(">H", dg, 10)
        fc, flags = struct.unpack_from(">IB", dg, h)
        if flags == 1:
            frame_counter = fc
            buf = bytearray(dg[h + 72 : h + length])
        elif flags in (0, 2) and fc == frame_counter:
            buf += dg[h + 8 : h + length]
        elif flags == 3 and fc == frame_counter:
            wire = np.frombuffer(bytes(buf[:1_638_400]), dtype=">i2").reshape(2, 200, 8, 128, 2)
            wire = wire.transpose(0, 2, 1, 3, 4)
            cube = np.empty(wire.shape, dtype=np.int16)
            cube[..., 0] = wire[..., 1]
            cube[..., 1] = wire[..., 0]
            done += 1
    return done


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--profile", action="store_true", help="also profile 10 assemblies (cProfile)"
    )
    args = parser.parse_args()

    t0 = time.perf_counter()
    datagrams, frames = build(args.frames)
    t_encode = time.perf_counter() - t0
    n = len(datagrams)
    nbytes = sum(map(len, datagrams))
    data = batches(datagrams)
    print(
        f"{args.frames} frames, {n} datagrams, {nbytes / 1e6:.1f} MB, batches of 8192: {len(data)}"
    )
    print(f"encoder: {n / t_encode:,.0f} datagrams/s (incl. random cube generation)")

    def assemble() -> list[CubeFrame]:
        assembler = CubeAssembler()
        out = [f for b in data for f in assembler.feed(b)]
        return out + assembler.flush()

    out = assemble()  # warm-up: numba kernels load or compile
    assert len(out) == args.frames and all(
        np.array_equal(a.cube, b.cube) for a, b in zip(out, frames, strict=True)
    )
    before = assemble_before(data)
    assert all(np.array_equal(a.cube, b.cube) for a, b in zip(before, frames, strict=True))
    del before
    # Dropped before timing, as a streaming ingest drops cubes once written: 32 MB of
    # cubes held here made every cube of the timed runs fresh memory (page faults),
    # which halved the assembler's measured speed.
    del out

    subset = datagrams[: min(n, 2 * 1146)]
    jobs = {
        "assemble": assemble,
        "before": lambda: assemble_before(data),
        "scan": lambda: scan_headers(data),
        "memcpy": lambda: [b.data.copy() for b in data],
        "slices": lambda: [bytes(d) for d in datagrams],
        "naive": lambda: naive_assemble(subset),
    }
    # the CPU time of this thread: the assembler runs in it
    load = loadavg()
    wall, cpu = best_times(jobs, args.repeat, time.thread_time)
    print(f"load average {load} before, {loadavg()} after")
    for label, times in (("wall", wall), ("CPU", cpu)):
        t_asm, t_scan, t_memcpy, t_slices = (
            times[k] for k in ("assemble", "scan", "memcpy", "slices")
        )
        t_naive = times["naive"] * n / len(subset)
        rate = n / t_asm
        print(f"{label} time")
        print(
            f"  CubeAssembler.feed+flush : {rate:12,.0f} datagrams/s  "
            f"{nbytes / t_asm / 1e6:7.0f} MB/s  ({t_asm * 1e3 / args.frames:.2f} ms/frame)"
        )
        t_before = times["before"]
        print(
            f"  before (numpy parse, bytewise decode): {n / t_before:,.0f} datagrams/s  "
            f"-> now {t_before / t_asm:4.2f}x faster"
        )
        print(f"  scan_headers (count only): {n / t_scan:12,.0f} datagrams/s")
        print(
            f"  baseline numpy memcpy    : {n / t_memcpy:12,.0f} datagrams/s  -> assembly "
            f"takes {t_asm / t_memcpy:5.1f}x a memcpy"
        )
        print(
            f"  baseline bytes() per dg  : {n / t_slices:12,.0f} datagrams/s  -> assembly "
            f"takes {t_asm / t_slices:5.1f}x"
        )
        print(
            f"  baseline naive Python    : {n / t_naive:12,.0f} datagrams/s  -> assembly is   "
            f"{t_naive / t_asm:5.1f}x faster"
        )
        print(
            f"  target {TARGET_DPS:,} datagrams/s per core: "
            f"{'met' if rate >= TARGET_DPS else 'NOT met'} ({rate / TARGET_DPS:.2f}x); "
            f"within {TARGET_MEMCPY:.0f}x a memcpy: "
            f"{'met' if t_asm <= TARGET_MEMCPY * t_memcpy else 'NOT met'}"
        )
    if args.profile:
        profile(assemble)


def profile(assemble: Callable[[], object]) -> None:
    """Where the assembler's time goes: cProfile over 10 assemblies, by own time."""
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(10):
        assemble()
    profiler.disable()
    print(f"profile of 10 assemblies (load average {loadavg()})")
    pstats.Stats(profiler).sort_stats("tottime").print_stats(12)


def best_times(
    jobs: dict[str, Callable[[], object]], repeat: int, cpu_clock: Callable[[], float]
) -> tuple[dict[str, float], dict[str, float]]:
    """Best wall and CPU time (``cpu_clock``) of each job over ``repeat`` interleaved
    rounds: load changes on a shared machine hit all jobs alike, and the CPU time leaves
    out the time other processes held the core (the figure to compare on a busy machine)."""
    wall = dict.fromkeys(jobs, float("inf"))
    cpu = dict.fromkeys(jobs, float("inf"))
    for _ in range(repeat):
        for name, job in jobs.items():
            t0, c0 = time.perf_counter(), cpu_clock()
            job()
            cpu[name] = min(cpu[name], cpu_clock() - c0)
            wall[name] = min(wall[name], time.perf_counter() - t0)
    return wall, cpu


def loadavg() -> str:
    with open("/proc/loadavg") as fh:
        return " ".join(fh.read().split()[:3])


if __name__ == "__main__":
    main()
