"""Ingest speed: a reference-size MCAP log (2 x 8 x 200 x 128 cubes, 1,458-byte SMS
datagrams in ethernet_msgs/Packet messages, PointCloud2 scans) against the time to
merely read the log's bytes and to merely write the same arrays to a dataset.

    python benchmarks/bench_ingest.py [--seconds 2]

Prints datagrams/s of the whole ingest (both passes, pairing, writing) and the ratios
ingest / read and ingest / write, all measured in this process.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rdbev_data.config import SplitConfig, SyncConfig, default_rig
from rdbev_data.ingest import IngestOptions, ingest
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "drive.mcap"
        n_dgrams, cubes, points = write_log(log, args.seconds)
        size_mb = log.stat().st_size / 1e6

        t = time.perf_counter()
        with log.open("rb") as fh:
            while fh.read(1 << 24):
                pass
        read_s = time.perf_counter() - t

        rig = default_rig()
        n_pairs = len(points)
        t = time.perf_counter()
        writer = DatasetWriter(
            Path(tmp) / "write_only.zarr",
            rig=rig,
            sync=SyncConfig(),
            split=SplitConfig(),
            sources=[],
        )
        with writer.sequence_writer("w-000", source=str(log), expected_frames=n_pairs) as seq:
            for i in range(n_pairs):
                seq.append(cubes[i * 18 // 10], T0 + i, i, i, points[i], T0 + i)
        writer.finalize({"w-000": "train"}, {})
        write_s = time.perf_counter() - t

        t = time.perf_counter()
        report = ingest([log], Path(tmp) / "ds.zarr", IngestOptions(rig=rig))
        ingest_s = time.perf_counter() - t
        assert report.frames == n_pairs, report.frames

    print(
        f"log: {size_mb:.0f} MB, {n_dgrams} datagrams, {len(cubes)} radar frames, "
        f"{len(points)} LiDAR scans -> {report.frames} pairs"
    )
    print(f"read log bytes     {read_s:7.2f} s  ({size_mb / read_s:7.0f} MB/s)")
    print(f"write arrays only  {write_s:7.2f} s")
    print(
        f"ingest (2 passes)  {ingest_s:7.2f} s  ({n_dgrams / ingest_s:9.0f} datagrams/s, "
        f"{len(cubes) / ingest_s:.1f} radar frames/s; the sensor sends 18)"
    )
    print(f"ratio ingest / read  = {ingest_s / read_s:.1f}")
    print(f"ratio ingest / write = {ingest_s / write_s:.1f}")


if __name__ == "__main__":
    main()
