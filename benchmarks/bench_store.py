"""Write throughput of the dataset store against a plain ``np.save`` of the same cubes.

Cubes are the reference shape (2 chirps, 8 rx, 200 range, 128 Doppler, re/im) int16,
synthetic but radar-like: complex Gaussian noise (std --noise, in ADC counts) plus 10
point targets per frame with sinc sidelobes.  For the chosen codecs, two alternatives
and no compression it prints the store's streaming MB/s, ``np.save``'s MB/s of the same frames
(one .npy per frame) and their ratio, the stored size relative to raw, the read MB/s,
CPU ms per frame (all threads; steadier than wall time when the machine is shared),
and frames per second as a multiple of the radar's real-time rate (18 Hz).
Keep runs short: the team shares two cores.

    python benchmarks/bench_store.py --frames 64 --noise 16 256
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from zarr.codecs import BloscCodec, ZstdCodec

from rdbev_data.config import RigConfig, SplitConfig, SyncConfig
from rdbev_data.store import DatasetWriter, _layout, open_dataset

SOURCES = [{"path": "bench.mcap", "format": "mcap", "size_bytes": 0, "sha256": "0" * 64}]
NO_POINTS = np.zeros((0, 4), np.float32)


def radar_like_cubes(n: int, shape: tuple[int, ...], noise: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    chirps, rx, n_range, n_doppler, _ = shape
    z = rng.normal(0.0, noise, (n, *shape))
    r_axis, d_axis = np.arange(n_range)[:, None], np.arange(n_doppler)[None, :]
    for f in range(n):
        for _ in range(10):
            r, d = rng.integers(0, n_range), rng.integers(0, n_doppler)
            pattern = (
                rng.uniform(20, 200)
                * noise
                * np.sinc((r_axis - r) / 1.5)
                * np.sinc((d_axis - d) / 1.5)
            )
            phase = rng.uniform(0, 2 * np.pi, (chirps, rx))[..., None, None]
            z[f, ..., 0] += pattern * np.cos(phase)
            z[f, ..., 1] += pattern * np.sin(phase)
    return np.clip(np.round(z), -32767, 32767).astype(np.int16)


def write_store(path: Path, cubes: np.ndarray, rig: RigConfig) -> tuple[float, float]:
    """(wall, CPU) seconds spent streaming the frames into a sequence (open to rename
    into place); the once-per-dataset steps (creating, finalizing) are left out.  CPU
    time counts every thread of the process and is steadier than wall time on a
    loaded machine."""
    writer = DatasetWriter(path, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=SOURCES)
    start, cpu = time.perf_counter(), time.process_time()
    with writer.sequence_writer("bench", "bench.mcap") as seq:
        for i, cube in enumerate(cubes):
            seq.append(cube, i * 55_555_555, i, i, NO_POINTS, i * 55_555_555)
    seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu
    writer.finalize({"bench": "train"}, {})
    return seconds, cpu_seconds


def write_npy(folder: Path, cubes: np.ndarray) -> tuple[float, float]:
    folder.mkdir()
    start, cpu = time.perf_counter(), time.process_time()
    for i, cube in enumerate(cubes):
        np.save(folder / f"{i:06d}.npy", cube)
    return time.perf_counter() - start, time.process_time() - cpu


def read_store(path: Path, n: int) -> float:
    start = time.perf_counter()
    reader = open_dataset(path).sequence("bench")
    for i in range(0, n, 16):
        reader.cubes(i, min(i + 16, n))
    return time.perf_counter() - start


def best(repeats: int, run: Callable[[Path], tuple[float, float]]) -> tuple[float, float]:
    """Fastest wall and CPU time over ``repeats`` runs."""
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            times.append(run(Path(tmp)))
    return min(t[0] for t in times), min(t[1] for t in times)


def stored_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in (path / "sequences").rglob("*") if p.is_file())


def measure(label: str, cubes: np.ndarray, rig: RigConfig, repeats: int) -> str:
    """One line of results for the codecs currently in the layout."""
    mb = cubes.nbytes / 1e6
    n = cubes.shape[0]
    store_s, store_cpu = best(repeats, lambda tmp: write_store(tmp / "d.zarr", cubes, rig))
    npy_s, npy_cpu = best(repeats, lambda tmp: write_npy(tmp / "npy", cubes))
    with tempfile.TemporaryDirectory() as tmp:
        write_store(Path(tmp) / "d.zarr", cubes, rig)
        size = stored_bytes(Path(tmp) / "d.zarr")
        read_s = read_store(Path(tmp) / "d.zarr", n)
    return (
        f"  {label:28s} store {mb / store_s:5.0f} MB/s, {1000 * store_cpu / n:4.1f} CPU ms/frame | "
        f"np.save {mb / npy_s:5.0f} MB/s, {1000 * npy_cpu / n:4.1f} CPU ms/frame | "
        f"store/np.save {npy_s / store_s:4.2f} | stored/raw {size / cubes.nbytes:4.2f} | "
        f"read {mb / read_s:5.0f} MB/s | {n / store_s:4.0f} frames/s = "
        f"{n / store_s / rig.radar.frame_rate_hz:4.1f} x real time"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--noise", type=float, nargs="+", default=[16.0, 256.0])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    rig = RigConfig()
    chosen = _layout._compressors
    options: dict[str, Callable[[Any], list[Any]]] = {
        "chosen: blosc lz4 bitshuffle": chosen,
        "zstd level 1": lambda layout: (
            [ZstdCodec(level=1)] if layout.dtype == "int16" else chosen(layout)
        ),
        "blosc lz4 byte shuffle": lambda layout: (
            [BloscCodec(cname="lz4", clevel=5, shuffle="shuffle", typesize=2)]
            if layout.dtype == "int16"
            else chosen(layout)
        ),
        "no compression": lambda layout: [],
    }
    for noise in args.noise:
        cubes = radar_like_cubes(args.frames, rig.radar.cube_shape, noise)
        print(
            f"noise std {noise:g}: {args.frames} frames of {rig.radar.cube_shape}, {cubes.nbytes / 1e6:.0f} MB raw"
        )
        for label, compressors in options.items():
            _layout._compressors = compressors  # type: ignore[assignment]
            try:
                print(measure(label, cubes, rig, args.repeats))
            finally:
                _layout._compressors = chosen


if __name__ == "__main__":
    main()
