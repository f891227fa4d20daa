"""Memory and speed of ``rdbev view`` against the sequence length.

Writes one small-rig dataset (2 chirps x 2 rx x 32 range x 16 Doppler cubes, 2,000
LiDAR points a scan, labels at 2.0 m) with one sequence of ``--frames`` frames (default
10,000), then, each in a fresh process, writes all of them as ``.rrd`` and as ``.mcap``
and prints the RSS after ``--warmup`` frames (default 1,000) and after the last frame,
their ratio, the peak RSS, the CPU time (user + system, all threads) and frames per CPU
second.  Streaming means the RSS at the end stays at the warmed-up one (ratio near 1)
while the file grows with the frames.  The load average is printed with the results:
on a shared machine compare CPU times, not wall times.

Run: ``python benchmarks/bench_view.py [--frames 10000] [--warmup 1000] [--points 2000]
[--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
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
import json, os, resource, sys
from rdbev_data.view import write_view
warmup = int(sys.argv[4])
rss_mb = {}
def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
def progress(done, total):
    if done in (warmup, total):
        rss_mb[done] = rss()
report = write_view(sys.argv[1], "seq", sys.argv[2], frames=sys.argv[3], res=2.0,
                    progress=progress)
usage = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"frames": report.frames, "cpu_s": usage.ru_utime + usage.ru_stime,
                  "rss_warm_mb": rss_mb[warmup], "rss_end_mb": rss_mb[report.frames],
                  "peak_rss_mb": usage.ru_maxrss / 1024.0, "size_mb": report.size_bytes / 1e6}))
"""


def write_dataset(path: Path, n_frames: int, n_points: int) -> None:
    rng = np.random.default_rng(0)
    writer = DatasetWriter(path, rig=RIG, sync=SyncConfig(), split=SplitConfig(), sources=[SOURCE])
    period = 55_555_555
    with writer.sequence_writer("seq", str(SOURCE["path"])) as seq:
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


def run(dataset: Path, out: Path, frames: int, warmup: int) -> dict[str, float]:
    result = subprocess.run(
        [sys.executable, "-c", _CHILD, str(dataset), str(out), f"0:{frames}", str(warmup)],
        capture_output=True,
        text=True,
        check=True,
    )
    data: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--warmup", type=int, default=1_000)
    parser.add_argument("--points", type=int, default=2_000)
    parser.add_argument("--keep", type=Path, help="Write the dataset here and keep it.")
    args = parser.parse_args()
    if not 0 < args.warmup < args.frames:
        parser.error("--warmup must be between 0 and --frames")
    folder = args.keep or Path(tempfile.mkdtemp(prefix="bench-view-"))
    folder.mkdir(parents=True, exist_ok=True)
    dataset = folder / "long.zarr"
    if not dataset.exists():
        t0 = time.perf_counter()
        write_dataset(dataset, args.frames, args.points)
        print(f"dataset: {args.frames} frames written in {time.perf_counter() - t0:.1f} s")
    for suffix in (".rrd", ".mcap"):
        r = run(dataset, folder / f"long{suffix}", args.frames, args.warmup)
        print(
            f"{suffix:5s} {int(r['frames'])} frames: RSS {r['rss_warm_mb']:.1f} MiB after "
            f"{args.warmup}, {r['rss_end_mb']:.1f} MiB at the end "
            f"(x{r['rss_end_mb'] / r['rss_warm_mb']:.3f}), peak {r['peak_rss_mb']:.1f} MiB; "
            f"CPU {r['cpu_s']:.1f} s ({r['frames'] / r['cpu_s']:.0f} frames/CPU s); "
            f"file {r['size_mb']:.1f} MB; load average {os.getloadavg()[0]:.1f}"
        )


if __name__ == "__main__":
    main()
