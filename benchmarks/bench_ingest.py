"""Ingest speed: a reference-size MCAP log (2 x 8 x 200 x 128 cubes, 1,458-byte SMS
datagrams in ethernet_msgs/Packet messages, PointCloud2 scans) against the time to
merely read the log's bytes and to merely write the same arrays to a dataset.

    python benchmarks/bench_ingest.py [--seconds 2] [--repeat 3]

Prints datagrams/s of the whole ingest (both passes, pairing, writing) and the ratios
ingest / read and ingest / write, and the ingest as it was before (pass 1 decoding every
cube, the assembler of ``bench_radar.py``'s "before"), all measured in this process (interleaved, best of
``--repeat``, wall and CPU time).  ``--profile`` also times the parts of an ingest one
by one (hashing the log, reading its radar and LiDAR streams twice, assembling times
only and cubes, decoding scans): what the time beyond writing goes to.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from unittest import mock

import numpy as np
from bench_radar import best_times, decode_pieces_before, loadavg, parse_datagrams_reference

from rdbev_data.config import RigConfig, SplitConfig, SyncConfig, default_rig
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.ingest import _frames as ingest_frames
from rdbev_data.radar import _assemble as radar_assemble
from rdbev_data.store import DatasetWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import support.logs as logs  # noqa: E402 (the tests' log builder, tests/support/logs.py)

T0 = 1_700_000_000_000_000_000


def write_log(path: Path, seconds: float) -> tuple[int, list[np.ndarray], list[np.ndarray]]:
    """A reference-size MCAP log (uncompressed chunks) through the tests' log builder."""
    rng = np.random.default_rng(0)
    rig = default_rig()
    n_radar, n_lidar = int(seconds * 18), int(seconds * 10)
    cubes = [rng.normal(0, 200, size=rig.radar.cube_shape).astype(np.int16) for _ in range(n_radar)]
    points = [rng.normal(0, 20, size=(200_000, 4)).astype(np.float32) for _ in range(n_lidar)]
    frames = logs.radar_messages(
        cubes, [T0 + int(i * 1e9 / 18) + 3_000_000 for i in range(n_radar)]
    )
    events = [(t, "radar", d) for frame in frames for t, d in frame]
    events += [
        (T0 + i * 100_000_000, "lidar", logs.lidar_message(T0 + i * 100_000_000, pts))
        for i, pts in enumerate(points)
    ]
    events.sort(key=lambda e: e[0])
    logs.write_messages(path, "mcap", events, compression="none")
    return sum(len(f) for f in frames), cubes, points


PARTS = {
    "sha256": "SHA-256 of the log (the dataset's provenance record)",
    "radar-read": "read the radar datagram batches, twice (the 2 passes)",
    "lidar-read": "read the LiDAR messages, twice (the 2 passes)",
    "times": "pass 1: assemble frames, times only",
    "cubes": "pass 2: assemble and decode cubes",
    "points": "pass 2: decode PointCloud2 scans",
}


def parts(log: Path, rig: RigConfig) -> dict[str, Callable[[], object]]:
    """The parts of an ingest, each timed alone (reads count twice: two passes)."""
    from rdbev_data.ingest._pipeline import _sha256
    from rdbev_data.ingest._select import select_streams
    from rdbev_data.lidar import decode_lidar
    from rdbev_data.radar import CubeAssembler
    from rdbev_data.sources import open_recording

    recording = open_recording([log])
    selection = select_streams(recording.streams(), rig, str(log))
    radar = [s.name for s in selection.radar]
    batches = list(recording.datagram_batches(radar))
    messages = list(recording.messages([selection.lidar.name]))

    def twice(job: Callable[[], object]) -> Callable[[], object]:
        return lambda: (job(), job())

    def times() -> None:
        assembler = CubeAssembler(times_only=True)
        for batch in batches:
            assembler.feed_times(batch)
        assembler.flush_times()

    def cubes() -> None:
        assembler = CubeAssembler()
        for batch in batches:
            assembler.feed(batch)
        assembler.flush()

    return {
        "sha256": lambda: _sha256(log),
        "radar-read": twice(lambda: sum(len(b) for b in recording.datagram_batches(radar))),
        "lidar-read": twice(lambda: sum(1 for _ in recording.messages([selection.lidar.name]))),
        "times": times,
        "cubes": cubes,
        "points": lambda: [
            decode_lidar(selection.lidar.msgtype, m.payload, m.time_ns) for m in messages
        ],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--profile", action="store_true", help="also time the parts of an ingest one by one"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "drive.mcap"
        n_dgrams, cubes, points = write_log(log, args.seconds)
        size_mb = log.stat().st_size / 1e6
        rig = default_rig()
        n_pairs = len(points)

        def read() -> None:
            with log.open("rb") as fh:
                while fh.read(1 << 24):
                    pass

        def write_only() -> None:
            out = Path(tmp) / "write_only.zarr"
            shutil.rmtree(out, ignore_errors=True)
            writer = DatasetWriter(out, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=[])
            with writer.sequence_writer("w-000", source=str(log), expected_frames=n_pairs) as seq:
                for i in range(n_pairs):
                    seq.append(cubes[i * 18 // 10], T0 + i, i, i, points[i], T0 + i)
            writer.finalize({"w-000": "train"}, {})

        reports = []

        def run_ingest() -> None:
            out = Path(tmp) / "ds.zarr"
            shutil.rmtree(out, ignore_errors=True)
            reports.append(ingest([log], out, IngestOptions(rig=rig)))

        def run_ingest_before() -> None:
            with (
                mock.patch.object(
                    ingest_frames, "iter_radar_times", ingest_frames.iter_radar_frames
                ),
                mock.patch.object(radar_assemble, "parse_datagrams", parse_datagrams_reference),
                mock.patch.object(radar_assemble, "decode_pieces", decode_pieces_before),
            ):
                run_ingest()

        run_ingest_before()  # warm-up: the "before" kernel compiles
        jobs: dict[str, Callable[[], object]] = {
            "read": read,
            "write": write_only,
            "ingest": run_ingest,
            "before": run_ingest_before,
        }
        if args.profile:
            jobs.update(parts(log, rig))
        # the CPU time of this process, all its threads
        load = loadavg()
        wall, cpu = best_times(jobs, args.repeat, time.process_time)
        assert all(r.frames == n_pairs for r in reports), [r.frames for r in reports]

    print(
        f"log: {size_mb:.0f} MB, {n_dgrams} datagrams, {len(cubes)} radar frames, "
        f"{len(points)} LiDAR scans -> {n_pairs} pairs; load average {load} before, "
        f"{loadavg()} after; best of {args.repeat}"
    )
    print("                        wall      CPU")
    print(f"read log bytes     {wall['read']:7.2f} s {cpu['read']:7.2f} s")
    print(f"write arrays only  {wall['write']:7.2f} s {cpu['write']:7.2f} s")
    print(
        f"ingest (2 passes)  {wall['ingest']:7.2f} s {cpu['ingest']:7.2f} s  "
        f"({n_dgrams / wall['ingest']:9.0f} datagrams/s wall, "
        f"{len(cubes) / wall['ingest']:.1f} radar frames/s; the sensor sends 18)"
    )
    print(
        f"before             {wall['before']:7.2f} s {cpu['before']:7.2f} s  "
        "(pass 1 decoding cubes, numpy header parser, cubes decoded byte by byte)"
    )
    for label, times in (("wall", wall), ("CPU", cpu)):
        print(
            f"{label:4s} ratio ingest / read = {times['ingest'] / times['read']:5.1f}   "
            f"ingest / write = {times['ingest'] / times['write']:4.2f}   "
            f"before / write = {times['before'] / times['write']:4.2f}"
        )
    if args.profile:
        print("parts of the ingest, one by one (CPU s; the write is above)")
        for name, what in PARTS.items():
            print(f"  {what:58s} {cpu[name]:6.3f}")
        named = sum(cpu[name] for name in PARTS) + cpu["write"]
        print(
            f"  {'the rest (pairing, index, records, finalize)':58s} {cpu['ingest'] - named:6.3f}"
        )


if __name__ == "__main__":
    main()
