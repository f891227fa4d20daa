"""Memory and speed of ``rdbev view`` against the sequence length.

Writes one small-rig dataset (2 chirps x 2 rx x 32 range x 16 Doppler cubes, 2,000
LiDAR points a scan, labels at 2.0 m) with one sequence of ``--frames`` frames (default
10,000), then, each in a fresh process, writes its first 1,000 frames and all of them as
``.rrd`` and as ``.mcap`` and prints each run's peak RSS, seconds and frames/s.  The
baseline is the 1,000-frame run: streaming means the long run's peak RSS stays at the
short one's (ratio near 1) while the file grows tenfold.

Run: ``python benchmarks/bench_view.py [--frames 10000] [--points 2000] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rdbev_data.config import GridSpec, RadarConfig, RigConfig, SplitConfig, SyncConfig
from rdbev_data.store import DatasetWriter, consolidate, write_labels

GRID = GridSpec(res_m=2.0)
RIG = RigConfig(radar=RadarConfig(n_rx=2, n_range=32, n_doppler=16, rx_positions_m=(0.0, 0.002)))
SOURCE = {"path": "bench.mcap", "format": "mcap", "size_bytes": 1, "sha256": "0" * 64}

_CHILD = """
import json, resource, sys, time
from rdbev_data.view import write_view
t0 = time.perf_counter()
report = write_view(sys.argv[1], "seq", sys.argv[2], frames=sys.argv[3], res=2.0)
seconds = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({"frames": report.frames, "seconds": seconds, "peak_rss_mb": peak,
                  "size_mb": report.size_bytes / 1e6}))
"""


def write_dataset(path: Path, n_frames: int, n_points: int) -> None:
    rng = np.random.default_rng(0)
    writer = DatasetWriter(path, rig=RIG, sync=SyncConfig(), split=SplitConfig(), sources=[SOURCE])
    period = 55_555_555
    with writer.sequence_writer("seq", SOURCE["path"]) as seq:
        for i in range(n_frames):
            cube = rng.integers(-500, 500, size=RIG.radar.cube_shape, dtype=np.int16)
            points = np.column_stack(
                [
                    rng.uniform(0, 60, n_points),
                    rng.uniform(-38, 38, n_points),
                    rng.uniform(-2, 2, n_points),
                    rng.uniform(0, 1, n_points),
                ]
            ).astype(np.float32)
            t = 1_700_000_000_000_000_000 + 2 * i * period
            seq.append(cube, t, i, i, points, t + 1_000_000)
    writer.finalize({"seq": "val"}, {})
    states = (rng.integers(0, 4, size=GRID.shape).astype(np.uint8) for _ in range(n_frames))
    write_labels(
        path, "seq", GRID.key, states, {"grid": GRID.to_dict(), "label_config": {}, "stats": {}}
    )
    consolidate(path)


def run(dataset: Path, out: Path, frames: str) -> dict[str, float]:
    result = subprocess.run(
        [sys.executable, "-c", _CHILD, str(dataset), str(out), frames],
        capture_output=True,
        text=True,
        check=True,
    )
    data: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--points", type=int, default=2_000)
    parser.add_argument("--keep", type=Path, help="Write the dataset here and keep it.")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="bench-view-"))
    folder.mkdir(parents=True, exist_ok=True)
    dataset = folder / "long.zarr"
    if not dataset.exists():
        t0 = time.perf_counter()
        write_dataset(dataset, args.frames, args.points)
        print(f"dataset: {args.frames} frames written in {time.perf_counter() - t0:.1f} s")
    short = min(1_000, args.frames)
    for suffix in (".rrd", ".mcap"):
        base = run(dataset, folder / f"short{suffix}", f"0:{short}")
        full = run(dataset, folder / f"long{suffix}", f"0:{args.frames}")
        for name, r in (("short", base), ("long", full)):
            print(
                f"{suffix:5s} {name:5s} {int(r['frames']):6d} frames: peak RSS "
                f"{r['peak_rss_mb']:7.1f} MB, {r['seconds']:7.1f} s "
                f"({r['frames'] / r['seconds']:6.1f} frames/s), file {r['size_mb']:8.1f} MB"
            )
        print(
            f"{suffix:5s} long / short: frames x{full['frames'] / base['frames']:.1f}, "
            f"peak RSS x{full['peak_rss_mb'] / base['peak_rss_mb']:.2f}, "
            f"file x{full['size_mb'] / base['size_mb']:.1f}"
        )


if __name__ == "__main__":
    main()
