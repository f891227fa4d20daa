"""Beamform baseline speed: frames/s of read + beamform + BEV lookup on one core.

Builds a temporary dataset of reference-size cubes (2 x 8 x 200 x 128 x 2 int16, 1.6 MB
per frame; ``--frames`` frames, default 64, receiver noise plus a few strong returns,
as ``bench_loader.py`` makes them) through the store's writer, or reads the cubes of an
existing dataset (``--dataset PATH``, its first ``--frames`` frames).  Then, in one
process and one thread, frames/s of:

1. floor: a memcpy of each cube already in memory;
2. store read: ``SequenceReader.cube(i)`` (decompression + checksum);
3. range-energy: read + :func:`range_energy_frame` (the paper's baseline);
4. beamform kernel only: :func:`range_azimuth_power` over both chirps, cube in memory;
5. beamform: read + :func:`beamform_frame` (kernel + leakage cut and normalisation +
   bilinear BEV lookup at ``--res``), what ``rdbev baselines --method beamform`` does
   per frame before writing.

Each rate is the best of ``--repeats`` passes, as wall time and as this process's CPU
time (the CPU figure is the one-core cost when other jobs share the machine), with the
beamform row's ratio to range-energy and to the memcpy floor.  The load average is
printed first.

Run: ``python benchmarks/bench_beamform.py [--frames 64] [--repeats 3] [--res 0.5]
[--dataset PATH]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rdbev_data import beamform as bf
from rdbev_data.config import GridSpec, SplitConfig, SyncConfig, default_rig
from rdbev_data.eval import range_energy_frame
from rdbev_data.store import DatasetWriter, consolidate, open_dataset

SOURCE_PATH = "bench.mcap"
SOURCE = {"path": SOURCE_PATH, "format": "mcap", "size_bytes": 0, "sha256": "0" * 64}


def build(root: Path, n_frames: int) -> Path:
    """A one-sequence dataset of ``n_frames`` reference-size cubes."""
    rig = default_rig()
    rng = np.random.default_rng(0)
    shape = rig.radar.cube_shape
    path = root / "bench.zarr"
    writer = DatasetWriter(path, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=[SOURCE])
    with writer.sequence_writer("seq-0", SOURCE_PATH, expected_frames=n_frames) as seq:
        for j in range(n_frames):
            cube = rng.normal(0, 40, shape)
            cube[:, :, rng.integers(0, 200, 8), rng.integers(0, 128, 8), :] += 3000
            t = 10**9 + j * 10**8
            seq.append(cube.astype(np.int16), t, j, j, np.zeros((1, 4), np.float32), t)
    writer.finalize({"seq-0": "train"}, {})
    consolidate(path)
    return path


def best_rates(n_frames: int, repeats: int, run: Callable[[], None]) -> tuple[float, float]:
    """(wall, CPU) frames/s, each the best of ``repeats`` passes."""
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return n_frames / wall, n_frames / max(cpu, 1e-9)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--res", type=float, default=0.5)
    parser.add_argument("--dataset", help="read the cubes of this dataset instead")
    args = parser.parse_args()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average {load} on {os.cpu_count()} cores")
    root = Path(tempfile.mkdtemp(prefix="rdbev-bench-"))
    try:
        path = Path(args.dataset) if args.dataset else build(root, args.frames)
        ds = open_dataset(path)
        seq = ds.sequence(ds.sequences()[0].id)
        n = min(args.frames, seq.n_frames)
        radar = ds.rig.radar
        grid = GridSpec(res_m=args.res)
        cubes = [np.asarray(seq.cube(i)) for i in range(n)]
        plan = bf.beamform_plan(grid, radar, cubes[0].shape, tuple(range(radar.n_chirps)))
        bf.beamform_frame(cubes[0], plan)  # compile (or load the numba cache) first
        print(
            f"{n} frames of {cubes[0].shape} from {'the dataset' if args.dataset else 'a new'}"
            f" {path.name}; grid {grid.shape} at {args.res} m; {plan.azimuth_rad.size} angles"
        )

        def memcpy() -> None:
            for cube in cubes:
                cube.copy()

        def read() -> None:
            for i in range(n):
                seq.cube(i)

        def energy() -> None:
            for i in range(n):
                range_energy_frame(seq.cube(i), grid, radar)

        def kernel() -> None:
            for cube in cubes:
                bf.range_azimuth_power(cube, plan.steering, plan.chirps)

        def beamform() -> None:
            for i in range(n):
                bf.beamform_frame(seq.cube(i), plan)

        rows = [
            ("memcpy of the cube (floor)", best_rates(n, args.repeats, memcpy)),
            ("store read", best_rates(n, args.repeats, read)),
            ("range-energy: read + frame", best_rates(n, args.repeats, energy)),
            ("beamform kernel only", best_rates(n, args.repeats, kernel)),
            ("beamform: read + kernel + lookup", best_rates(n, args.repeats, beamform)),
        ]
        width = max(len(name) for name, _ in rows)
        print(f"  {'':<{width}}  {'wall':>10}  {'CPU':>10}  (frames/s)")
        for name, (wall, cpu) in rows:
            print(f"  {name:<{width}}  {wall:10.1f}  {cpu:10.1f}")
        floor, energy_rate, full = rows[0][1][1], rows[2][1][1], rows[4][1][1]
        print(
            f"beamform (CPU) = {full:.0f} frames/s: {full / energy_rate:.2f} x range-energy, "
            f"{full / floor:.3f} x the memcpy floor"
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
