"""Label generation speed per LiDAR frame, as ratios to baselines measured in the same run.

Two parts.  The kernels (default): one real VLS-128 scan (from ``$RDBEV_TEST_DATA``, see
the README's Development section; about 209,000 points), grid 0.35 m (172 x 218),
default label config (height ground, 0.05 deg bins), reference rig (64 deg HFOV):

1. memory floor: ``points.sum()``, reading the scan's bytes once;
2. ``FrameLabeler.label`` (what ``rdbev labels`` runs): ground removal, binning,
   marching, rasterising, HFOV; only the bins whose wedge can reach the HFOV are used
   (the states are identical to using all bins, which the tests check);
3. the same over all 7200 bins (``hfov_only=False``: the whole LiDAR observability);
4. the plain-numpy reference of the tests (tests/labels/reference.py), all bins;
5. a breakdown of (2) by kernel.

Everything runs on one core (numba kernels are serial; BLAS threads are pinned to 1).
Times are CPU time of the thread, best of several repeats (the machine is shared).  Run:
``python benchmarks/bench_labels.py`` (about 15 s).

End to end (``--end-to-end``): what ``rdbev labels --res 0.35`` costs per frame on a
simulated drive (``--frames`` simulated 128-beam scans, 200 by default: a 20 s drive)
written as a dataset (cubes all zero: only the points matter here).  Wall time per
frame of ``build_labels`` (read points, ground, ray casting, HFOV, write states and
stats), its start and end cancelled by subtracting a run on the first 4 frames, against
baselines in the same process: ``FrameLabeler.label`` on the same points held in
memory (the labelling alone), reading every frame's points (``SequenceReader.points``)
and decompressing the points' stored chunks (held in memory) once each into one buffer
(the floor for reading them); and, as before, the same reads and the whole run with
every read and write through zarr-python (the direct paths patched out).
``--workers 2`` also labels two such sequences with 2 processes against 1 (pool start
cancelled the same way).  Runs are interleaved, best of ``--repeat``; about 1 min.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import shutil  # noqa: E402
import sqlite3  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import timeit  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from unittest import mock  # noqa: E402

import numcodecs.blosc  # noqa: E402
import numpy as np  # noqa: E402

from rdbev_data.config import (  # noqa: E402
    GridSpec,
    LabelConfig,
    RadarConfig,
    SplitConfig,
    SyncConfig,
    default_rig,
)
from rdbev_data.labels import (  # noqa: E402
    FrameLabeler,
    build_labels,
    compose_states,
    ground_model,
    march_rays,
    ray_ends,
    scan_points,
)
from rdbev_data.lidar import decode_velodyne_scan  # noqa: E402
from rdbev_data.sim import SequenceSim  # noqa: E402
from rdbev_data.store import DatasetWriter, open_dataset  # noqa: E402
from rdbev_data.store import _appender as store_appender  # noqa: E402
from rdbev_data.store import _reader as store_reader  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # support.real_data
sys.path.insert(0, str(REPO))  # the kernels' numpy twin, tests/labels/reference.py
from support.real_data import VLS128_BAG, missing_reason, real_data_dir  # noqa: E402

from tests.labels.reference import ref_label_frame  # noqa: E402

BAG = real_data_dir() / VLS128_BAG


def best_s(fn, number: int, repeat: int = 7) -> float:
    """Best over ``repeat`` runs of the thread's CPU time per call: on the shared machine
    wall time also counts the time other processes hold the core."""
    return min(timeit.repeat(fn, number=number, repeat=repeat, timer=time.thread_time)) / number


def real_scan() -> np.ndarray:
    if not BAG.is_file():
        raise SystemExit(missing_reason(BAG))
    with sqlite3.connect(f"file:{BAG}?mode=ro", uri=True) as con:
        rows = con.execute("SELECT timestamp, data FROM messages ORDER BY timestamp").fetchall()
    t, data = rows[1]  # the first scan is partial; the second is a full revolution
    return decode_velodyne_scan(bytes(data), int(t)).points


def kernels() -> None:
    points = real_scan()
    grid = GridSpec(0.35)
    radar, config = RadarConfig(), LabelConfig()
    restricted = FrameLabeler(grid, radar, config)
    everything = FrameLabeler(grid, radar, config, hfov_only=False)
    want = restricted.label(points)
    assert np.array_equal(want, everything.label(points))
    ref = ref_label_frame(points, grid, restricted.hfov, config)
    assert np.array_equal(want, ref["states"]), "kernels and reference disagree"

    floor_s = best_s(lambda: points.sum(), 50)
    label_s = best_s(lambda: restricted.label(points), 50)
    full_s = best_s(lambda: everything.label(points), 20)
    ref_s = best_s(lambda: ref_label_frame(points, grid, restricted.hfov, config), 1, repeat=3)

    table = restricted.table
    ground = ground_model(points, config)
    h, w = grid.shape
    first, last = restricted.arc

    def scan() -> tuple:
        return scan_points(
            points, ground.plane, ground.threshold_m, table.boundary_cos, table.boundary_sin,
            first, last, grid.x_min_m, grid.y_min_m, grid.res_m, h, w,
        )  # fmt: skip

    occupied, bin_key, bin_cell, counts = scan()
    end_r2, end_cell = ray_ends(bin_key, bin_cell)

    def march() -> np.ndarray:
        return march_rays(
            end_r2, end_cell, table.centre_cos, table.centre_sin,
            grid.x_min_m, grid.y_min_m, grid.res_m, h, w,
        )  # fmt: skip

    observed = march()
    scan_s = best_s(scan, 50)
    march_s = best_s(march, 50)
    compose_s = best_s(lambda: compose_states(occupied, observed, restricted.hfov, False), 200)

    n = points.shape[0]
    rays = int((end_r2 >= 0).sum())
    print(f"one VLS-128 scan: {n} points ({points.nbytes / 1e6:.1f} MB), grid 0.35 m {h} x {w}")
    print(f"bins used: {first}..{last} ({rays} rays; {int(counts[3])} returns outside them)")
    print(f"  memory floor points.sum()   {floor_s * 1e3:8.3f} ms")
    print(f"  FrameLabeler.label          {label_s * 1e3:8.3f} ms   {1 / label_s:7.0f} frames/s")
    print(f"    scan_points               {scan_s * 1e3:8.3f} ms")
    print(f"    march_rays                {march_s * 1e3:8.3f} ms")
    print(f"    compose_states            {compose_s * 1e3:8.3f} ms")
    print(f"  all 7200 bins               {full_s * 1e3:8.3f} ms   {1 / full_s:7.0f} frames/s")
    print(f"  numpy reference (all bins)  {ref_s * 1e3:8.3f} ms   {1 / ref_s:7.1f} frames/s")
    print("ratios")
    print(f"  reference / FrameLabeler    {ref_s / label_s:8.1f} x")
    print(f"  reference / all bins        {ref_s / full_s:8.1f} x")
    print(f"  FrameLabeler / floor        {label_s / floor_s:8.1f} x")
    print(f"  all bins / floor            {full_s / floor_s:8.1f} x")


T0_NS = 1_700_000_000_000_000_000
RES_M = 0.35


def simulated_scans(n_frames: int, cache: Path | None) -> list[np.ndarray]:
    """``n_frames`` consecutive scans of one simulated drive (float32 (N, 4) each),
    from the ``cache`` .npz when it holds them, else simulated (and stored there)."""
    names = [f"scan_{j:05d}" for j in range(n_frames)]
    if cache is not None and cache.is_file():
        with np.load(cache, allow_pickle=False) as held:
            if all(name in held for name in names):
                return [held[name] for name in names]
    sim = SequenceSim(0, seconds=n_frames / 10, seed=0)
    scans = [sim.lidar_scan(j).scan.points() for j in range(n_frames)]
    if cache is not None:
        np.savez(cache, **dict(zip(names, scans, strict=True)))
    return scans


def write_dataset(path: Path, scans: list[np.ndarray], n_sequences: int) -> Path:
    """A dataset of ``n_sequences`` sequences holding ``scans`` (radar cubes all zero)."""
    rig = default_rig()
    writer = DatasetWriter(path, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=[])
    cube = np.zeros(rig.radar.cube_shape, np.int16)
    ids = [f"drive-{k:03d}" for k in range(n_sequences)]
    for seq_id in ids:
        with writer.sequence_writer(seq_id, source="sim", expected_frames=len(scans)) as seq:
            for i, points in enumerate(scans):
                t = T0_NS + i * 100_000_000
                seq.append(cube, t, i, i, points, t)
    writer.finalize(dict.fromkeys(ids, "train"), {})
    return path


def best_times(
    jobs: dict[str, Callable[[], object]], repeat: int
) -> dict[str, tuple[float, float]]:
    """Best wall and best CPU time (of this process, all its threads) of each job over
    ``repeat`` interleaved rounds: load changes on a shared machine then hit every job
    alike, and CPU time leaves out the time other processes held the core."""
    times = dict.fromkeys(jobs, (float("inf"), float("inf")))
    for _ in range(repeat):
        for name, job in jobs.items():
            t, c = time.perf_counter(), time.process_time()
            job()
            wall, cpu = time.perf_counter() - t, time.process_time() - c
            times[name] = (min(times[name][0], wall), min(times[name][1], cpu))
    return times


def point_chunks(path: Path) -> list[bytes]:
    """The stored (blosc) chunks of every sequence's points, less their crc32c."""
    chunks = []
    for shard in sorted(path.glob("sequences/*/lidar/points/c/*/*")):
        data = shard.read_bytes()
        n_chunks = 4
        index = np.frombuffer(data[-(16 * n_chunks + 4) : -4], "<u8").reshape(n_chunks, 2)
        chunks += [data[o : o + n - 4] for o, n in index.tolist() if o != 2**64 - 1]
    return chunks


def decompress(chunks: list[bytes], out: np.ndarray) -> None:
    """Decompress each chunk once into ``out``: the floor of reading the points."""
    for data in chunks:
        numcodecs.blosc.decompress(data, out)


def through_zarr(job: Callable[[], object]) -> object:
    """``job`` with points read and label shards written through zarr-python, as
    before the direct paths (``_direct.RowSource``, ``_direct_write.ShardWriter``)."""
    with (
        mock.patch.object(store_reader, "row_source", lambda array: None),
        mock.patch.object(store_appender, "shard_writer", lambda array: None),
    ):
        return job()


def read_points(path: Path) -> int:
    dataset = open_dataset(path)
    n = 0
    for info in dataset.sequences():
        reader = dataset.sequence(info.id)
        for i in range(reader.n_frames):
            n += reader.points(i).shape[0]
    return n


def loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def end_to_end(
    n_frames: int, workers: int, repeat: int, keep: Path | None, cache: Path | None
) -> None:
    load = loadavg()
    tmp = Path(tempfile.mkdtemp(prefix="bench-labels-"))
    try:
        t = time.perf_counter()
        scans = simulated_scans(n_frames, cache)
        sim_s = time.perf_counter() - t
        n_seq = 2 if workers > 1 else 1
        big = write_dataset(tmp / "drive.zarr", scans, n_seq)
        small = write_dataset(tmp / "start.zarr", scans[:4], n_seq)
        points_n = sum(p.shape[0] for p in scans)
        print(
            f"{n_frames} simulated 128-beam scans ({points_n / n_frames:,.0f} points each, "
            f"{sim_s:.0f} s to simulate or load), {n_seq} sequence(s); grid {RES_M} m; "
            f"load average {load}"
        )
        labeler = FrameLabeler(GridSpec(RES_M), default_rig().radar, default_rig().labels)
        chunks = point_chunks(big)
        chunk_out = np.empty(262_144 * 4, np.float32)
        build_labels(small, RES_M, overwrite=True)  # warm-up: numba kernels load

        def label_alone() -> None:
            for points in scans:
                labeler.label(points)

        jobs: dict[str, Callable[[], object]] = {
            "label": label_alone,
            "read": lambda: read_points(big),
            "decompress": lambda: decompress(chunks, chunk_out),
            "e2e": lambda: build_labels(big, RES_M, overwrite=True),
            "e2e-start": lambda: build_labels(small, RES_M, overwrite=True),
        }
        if workers > 1:
            jobs["e2e-2"] = lambda: build_labels(big, RES_M, overwrite=True, workers=workers)
            jobs["e2e-2-start"] = lambda: build_labels(
                small, RES_M, overwrite=True, workers=workers
            )
        # before: the same run with every read and write through zarr-python
        jobs["e2e-zarr"] = lambda: through_zarr(lambda: build_labels(big, RES_M, overwrite=True))
        jobs["e2e-zarr-start"] = lambda: through_zarr(
            lambda: build_labels(small, RES_M, overwrite=True)
        )
        jobs["read-zarr"] = lambda: through_zarr(lambda: read_points(big))
        times = best_times(jobs, repeat)
        frames = n_seq * n_frames

        def per_frame(name: str, n: int = frames) -> tuple[float, float]:
            wall, cpu = times[name]
            if name.startswith("e2e"):  # start and end cancelled out
                wall, cpu = wall - times[f"{name}-start"][0], cpu - times[f"{name}-start"][1]
            return wall / n * 1e3, cpu / n * 1e3

        label = per_frame("label", n_frames)
        read, floor = per_frame("read"), per_frame("decompress")
        e2e = per_frame("e2e", n_seq * (n_frames - 4))
        read_zarr = per_frame("read-zarr")
        e2e_zarr = per_frame("e2e-zarr", n_seq * (n_frames - 4))
        print("ms per frame                    wall     CPU   frames/s (wall)")
        rows = [
            ("labelling alone (in memory)", label),
            ("decompress point chunks", floor),
            ("SequenceReader.points", read),
            ("build_labels, 1 process", e2e),
            ("before: points via zarr", read_zarr),
            ("before: build_labels", e2e_zarr),
        ]
        for what, (wall, cpu) in rows:
            print(f"  {what:28s} {wall:7.3f} {cpu:7.3f}   {1e3 / wall:6.0f}")
        print(f"  (start + end of build_labels: {times['e2e-start'][0] * 1e3:.0f} ms)")
        print("ratios (wall, CPU)")
        print(
            f"  read / decompress            {read[0] / floor[0]:5.2f}  {read[1] / floor[1]:5.2f}"
        )
        print(f"  end to end / labelling alone {e2e[0] / label[0]:5.2f}  {e2e[1] / label[1]:5.2f}")
        print(
            f"  before / now, points read    {read_zarr[0] / read[0]:5.2f}  "
            f"{read_zarr[1] / read[1]:5.2f}"
        )
        print(
            f"  before / now, end to end     {e2e_zarr[0] / e2e[0]:5.2f}  "
            f"{e2e_zarr[1] / e2e[1]:5.2f}"
        )
        if workers > 1:
            e2e2 = per_frame("e2e-2", n_seq * (n_frames - 4))
            print(
                f"  build_labels, {workers} processes: {e2e2[0]:.3f} ms/frame wall, "
                f"{1e3 / e2e2[0]:.0f} frames/s (start + end {times['e2e-2-start'][0] * 1e3:.0f} ms); "
                f"speed-up over 1 process {e2e[0] / e2e2[0]:.2f}x"
            )
        print(f"load average after: {loadavg()}")
        if keep is not None:
            shutil.copytree(big, keep, dirs_exist_ok=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--end-to-end", action="store_true", help="build_labels on a dataset")
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--keep", type=Path, help="copy the labelled dataset here")
    parser.add_argument("--scans", type=Path, help="keep the simulated scans in this .npz")
    args = parser.parse_args()
    if args.end_to_end:
        end_to_end(args.frames, args.workers, args.repeat, args.keep, args.scans)
    else:
        kernels()


if __name__ == "__main__":
    main()
