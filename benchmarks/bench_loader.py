"""Loader speed: frames/s of the model's DataLoader against raw memory-mapped reads.

Builds a temporary dataset with the reference cube shape (2 x 8 x 200 x 128 x 2 int16,
1.6 MB per frame; ``--frames`` frames, default 64, in two sequences, labels at 0.5 m)
through the store's writer, and the same cubes as one ``.npy`` file.  Then, in one
process, frames/s of:

1. floor: ``np.load(mmap_mode="r")`` and a copy of each frame (page cache warm);
2. floor + conversion: the same plus :func:`cube_to_input` (int16 -> float32 reorder);
3. store: ``SequenceReader.cube(i)`` per frame (decompression + checksum; local
   datasets are read past zarr-python, ``rdbev_data.store._direct``);
4. the model's loader (:func:`batch_loader` over ``RdBevFrames``: batch 4, with labels,
   each batch read straight into its shared-memory buffers) with 0, 1 and 2 workers;
   the first pass (with worker start-up) and the best later pass (persistent workers);
5. the same with torch's default per-item fetch + ``default_collate`` (a copy more).

Each number is the best of ``--repeats`` passes over all frames, with its ratio to the
memory-mapped floor (1).  The load average is printed first: other work on the
machine slows the worker rows most.

Run: ``python benchmarks/bench_loader.py [--frames 64] [--repeats 3] [--keep DIR]``.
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
import torch

from rdbev_data.config import GridSpec, SplitConfig, SyncConfig, default_rig
from rdbev_data.model import RdBevFrames, batch_loader, cube_to_input
from rdbev_data.store import DatasetWriter, consolidate, open_dataset, write_labels

SOURCE_PATH = "bench.mcap"
SOURCE = {"path": SOURCE_PATH, "format": "mcap", "size_bytes": 0, "sha256": "0" * 64}


def build(root: Path, n_frames: int) -> tuple[Path, Path]:
    """(dataset path, .npy path) holding the same cubes."""
    rig = default_rig()
    rng = np.random.default_rng(0)
    shape = rig.radar.cube_shape
    shutil.rmtree(root / "bench.zarr", ignore_errors=True)  # --keep: rebuild from scratch
    cubes = np.lib.format.open_memmap(
        root / "cubes.npy", mode="w+", dtype=np.int16, shape=(n_frames, *shape)
    )
    for i in range(n_frames):  # receiver noise plus a few strong returns, like real cubes
        cube = rng.normal(0, 40, shape)
        cube[:, :, rng.integers(0, 200, 8), rng.integers(0, 128, 8), :] += 3000
        cubes[i] = cube.astype(np.int16)
    cubes.flush()
    path = root / "bench.zarr"
    writer = DatasetWriter(path, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=[SOURCE])
    half = n_frames // 2
    seqs = {"seq-0": range(0, half), "seq-1": range(half, n_frames)}
    for seq_id, frames in seqs.items():
        with writer.sequence_writer(seq_id, SOURCE_PATH, expected_frames=len(frames)) as seq:
            for j, i in enumerate(frames):
                t = 10**9 + j * 10**8
                seq.append(cubes[i], t, j, j, np.zeros((1, 4), np.float32), t)
    writer.finalize({s: "train" for s in seqs}, {})
    grid = GridSpec(res_m=0.5)
    for seq_id, frames in seqs.items():
        states = (np.full(grid.shape, 2, np.uint8) for _ in frames)
        write_labels(path, seq_id, grid.key, states, {"grid": grid.to_dict(), "stats": {}})
    consolidate(path)
    return path, root / "cubes.npy"


def best_rate(n_frames: int, repeats: int, run: Callable[[], None]) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return n_frames / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads in the main process")
    parser.add_argument("--keep", help="build the data in this folder and keep it")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average {load} on {os.cpu_count()} cores")
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="rdbev-bench-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        ds_path, npy = build(root, args.frames)
        size_mb = sum(p.stat().st_size for p in ds_path.rglob("*") if p.is_file()) / 1e6
        print(
            f"built {args.frames} frames in {time.perf_counter() - t0:.1f} s; dataset "
            f"{size_mb:.0f} MB on disk, raw {npy.stat().st_size / 1e6:.0f} MB"
        )
        n = args.frames
        mm = np.load(npy, mmap_mode="r")
        ds = open_dataset(ds_path)
        readers = [ds.sequence(s.id) for s in ds.sequences()]

        def raw() -> None:
            for i in range(n):
                np.array(mm[i])

        def raw_convert() -> None:
            for i in range(n):
                cube_to_input(np.array(mm[i]))

        def store() -> None:
            for reader in readers:
                for i in range(reader.n_frames):
                    reader.cube(i)

        floor = best_rate(n, args.repeats, raw)
        rows = [
            ("memmap read (floor)", floor),
            ("memmap read + cube_to_input", best_rate(n, args.repeats, raw_convert)),
            ("store SequenceReader.cube", best_rate(n, args.repeats, store)),
        ]
        frames = RdBevFrames(ds_path, "train", 0.5)
        for workers in (0, 1, 2):
            loader = batch_loader(frames, 4, loader_workers=workers)
            t0 = time.perf_counter()
            for _ in loader:
                pass
            first = n / (time.perf_counter() - t0)

            def run(loader: torch.utils.data.DataLoader = loader) -> None:
                for _ in loader:
                    pass

            rows.append((f"batch_loader {workers} workers, first pass", first))
            rows.append((f"batch_loader {workers} workers", best_rate(n, args.repeats, run)))
            del loader
        for workers in (0, 2):
            per_item = torch.utils.data.DataLoader(
                frames, batch_size=4, num_workers=workers, persistent_workers=workers > 0
            )
            run(per_item)

            def run_items(loader: torch.utils.data.DataLoader = per_item) -> None:
                for _ in loader:
                    pass

            rate = best_rate(n, args.repeats, run_items)
            rows.append((f"per-item DataLoader {workers} workers", rate))
            del per_item
        width = max(len(name) for name, _ in rows)
        for name, rate in rows:
            print(f"  {name:<{width}}  {rate:8.1f} frames/s  {rate / floor:6.3f} x floor")
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
