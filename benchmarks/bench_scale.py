"""Ingest speed-up with local workers: the same simulated logs ingested with
``workers=1`` and ``workers=2`` (one task per recording, ``rdbev_data.parallel``).

    python benchmarks/bench_scale.py [--sequences 4] [--seconds 4] [--repeats 2]

Simulates the logs once (MCAP, reference rig), ingests them ``--repeats`` times with
each worker count (alternating, best time kept), checks that both datasets hold the
same arrays, and prints the times, the speed-up 1 worker / 2 workers, the start cost
of a 2-process pool and the load average before and after (the speed-up is bounded by
the cores other jobs leave free).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from rdbev_data.config import load_rig
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.parallel import make_executor
from rdbev_data.sim import simulate
from rdbev_data.store import open_dataset

WORKER_COUNTS = (1, 2)


def recordings(out_dir: Path, report) -> list[Path]:  # type: ignore[no-untyped-def]
    """One RAW argument per simulated drive (a log file, or its folder for pcap)."""
    paths = []
    for seq in report.sequences:
        files = [out_dir / p for p in seq.paths]
        paths.append(files[0] if len(files) == 1 else files[0].parent)
    return paths


def _import_ingest() -> int:
    import rdbev_data.ingest._pipeline  # noqa: F401 - what a worker imports first

    return os.getpid()


def pool_start_s(workers: int) -> float:
    """Seconds for a pool of spawned processes to start and import the ingest stack:
    the fixed cost that the work per recording has to outweigh."""
    t = time.perf_counter()
    executor = make_executor(workers)
    try:
        list(executor.map(_import_ingest, [()] * workers))
    finally:
        executor.close()
    return time.perf_counter() - t


def assert_same_arrays(a: Path, b: Path) -> int:
    """Both datasets hold the same index and arrays; returns the frame count."""
    da, db = open_dataset(a), open_dataset(b)
    assert da.index().equals(db.index()), "index.parquet differs"
    ids = [s.id for s in da.sequences()]
    assert ids == [s.id for s in db.sequences()], "sequences differ"
    frames = 0
    for seq_id in ids:
        sa, sb = da.sequence(seq_id), db.sequence(seq_id)
        assert sa.n_frames == sb.n_frames, seq_id
        np.testing.assert_array_equal(sa.cubes(0, sa.n_frames), sb.cubes(0, sb.n_frames))
        for i in range(sa.n_frames):
            np.testing.assert_array_equal(sa.points(i), sb.points(i))
        frames += sa.n_frames
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sequences", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        sim_dir = Path(tmp) / "sim"
        t = time.perf_counter()
        report = simulate(sim_dir, sequences=args.sequences, seconds=args.seconds, workers=2)
        sim_s = time.perf_counter() - t
        logs = recordings(sim_dir, report)
        rig = load_rig(sim_dir / report.rig_path)
        size_mb = sum(f.stat().st_size for f in sim_dir.rglob("*") if f.is_file()) / 1e6

        best = {n: float("inf") for n in WORKER_COUNTS}
        for repeat in range(args.repeats):
            for n in WORKER_COUNTS:
                out = Path(tmp) / f"w{n}.zarr"
                if out.exists():
                    shutil.rmtree(out)
                t = time.perf_counter()
                result = ingest(logs, out, IngestOptions(rig=rig, workers=n))
                seconds = time.perf_counter() - t
                best[n] = min(best[n], seconds)
                print(
                    f"repeat {repeat + 1}: {n} worker(s) {seconds:6.2f} s, {result.frames} frames"
                )
        frames = assert_same_arrays(Path(tmp) / "w1.zarr", Path(tmp) / "w2.zarr")
    start_s = pool_start_s(2)
    load_after = os.getloadavg()

    print(
        f"logs: {len(logs)} recordings of {args.seconds:g} s, {size_mb:.0f} MB, {frames} "
        f"pairs (simulated in {sim_s:.0f} s); both datasets hold the same arrays"
    )
    for n in WORKER_COUNTS:
        print(f"ingest, {n} worker(s)  {best[n]:7.2f} s  ({frames / best[n]:5.1f} frames/s)")
    print(f"start of 2 spawned workers (imports) {start_s:5.2f} s")
    print(f"speed-up 1 -> 2 workers = {best[1] / best[2]:.2f}  (cores: {os.cpu_count()})")
    print(
        "load average before "
        + " ".join(f"{x:.2f}" for x in load_before)
        + ", after "
        + " ".join(f"{x:.2f}" for x in load_after)
    )


if __name__ == "__main__":
    main()
