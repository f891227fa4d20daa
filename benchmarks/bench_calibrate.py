"""Speed of ``rdbev calibrate`` on one core: seconds per 1,000 frames.

Pins itself to one CPU core (and one OpenMP / BLAS thread) before importing anything
heavy, then times, in the same process:

- baseline: reading every frame's cube, LiDAR points and label state (what any
  calibration must at least read);
- ``calibrate(DATASET)``, serially (one task after another), progress on stderr.

Both wall and process CPU time are printed with their ratio; on a shared machine trust
the CPU column more.  The dataset needs labels at 0.5 m, e.g.:

    rdbev simulate sim --sequences 10 --seconds 10 && \\
      rdbev ingest sim/*.mcap --rig sim/rig.toml -o sim.zarr && rdbev labels sim.zarr --res 0.5
    python benchmarks/bench_calibrate.py sim.zarr
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_name] = "1"
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from rdbev_data.calibrate import calibrate  # noqa: E402
from rdbev_data.store import open_dataset  # noqa: E402


def _read_all(location: str, res: str) -> int:
    dataset = open_dataset(location)
    frames = 0
    for info in dataset.sequences():
        reader = dataset.sequence(info.id)
        labels = reader.labels(res)
        for i in range(reader.n_frames):
            np.asarray(reader.cube(i)).sum()
            reader.points(i)
            np.asarray(labels[i])
            frames += 1
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--res", default="0.5")
    args = parser.parse_args()
    print(
        f"cores allowed: {sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else '?'}"
    )
    print(f"load average: {os.getloadavg()[0]:.1f}")

    wall, cpu = time.perf_counter(), time.process_time()
    frames = _read_all(args.dataset, args.res)
    base_wall, base_cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(
        f"baseline (read every cube, scan, label): {frames} frames, {base_wall:.1f} s wall, {base_cpu:.1f} s cpu"
    )

    def progress(seq_id: str, done: int, total: int) -> None:
        if done == total:
            print(f"  {seq_id}: {total} frames", file=sys.stderr, flush=True)

    wall, cpu = time.perf_counter(), time.process_time()
    report = calibrate(args.dataset, float(args.res), progress=progress)
    run_wall, run_cpu = time.perf_counter() - wall, time.process_time() - cpu
    per_1000 = 1000.0 / max(report.frames, 1)
    print(
        f"calibrate: {report.frames} frames, {run_wall:.1f} s wall, {run_cpu:.1f} s cpu "
        f"({run_wall * per_1000:.1f} s wall / {run_cpu * per_1000:.1f} s cpu per 1,000 frames; "
        f"{run_cpu / max(base_cpu, 1e-9):.1f} x the baseline's cpu)"
    )
    pooled = report.to_dict()
    for key in ("yaw_deg", "x_m", "y_m", "time_offset_ms"):
        q = pooled[key]
        print(f"  {key}: {q['estimate']} +- {q['uncertainty']} (rig {q['rig']}, {q['verdict']})")
    print(f"  azimuth_mirrored: {pooled['azimuth_mirrored']}")


if __name__ == "__main__":
    main()
