"""Speed of the simulator: time per radar frame and per LiDAR scan, and what the demo
default (3 sequences x 10 s: 540 radar frames, 300 LiDAR scans, MCAP) costs.

Baseline, measured in the same process: a plain 2-D FFT of a cube-sized array
(complex64, 16 channels x 200 range x 128 Doppler), the least a radar simulator that
synthesises in the time domain would spend per frame.  Times are wall clock and process
CPU (all threads) per item; on a shared machine trust the CPU column more.

    python benchmarks/bench_sim.py            # a few frames of each stage, projected
    python benchmarks/bench_sim.py --full     # also run the demo default end to end
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rdbev_data.radar import encode_frame_datagrams
from rdbev_data.sim import SequenceSim, simulate
from rdbev_data.sim._writer import datagram_times_ns, encode_scan
from rdbev_data.sources import LogWriter, encode_packet_cdr


def _clock(fn: Callable[[int], object], items: range) -> tuple[float, float]:
    """(wall, cpu) seconds per item of fn(i) over items (after one warm-up call)."""
    fn(items[0])
    wall, cpu = time.perf_counter(), time.process_time()
    for i in items:
        fn(i)
    n = len(items)
    return (time.perf_counter() - wall) / n, (time.process_time() - cpu) / n


def _row(name: str, t: tuple[float, float], base: float) -> None:
    print(
        f"  {name:<34} {1e3 * t[0]:8.1f} ms wall {1e3 * t[1]:8.1f} ms cpu  {t[1] / base:6.1f} x FFT"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=12, help="radar frames to time")
    parser.add_argument("--full", action="store_true", help="run the demo default end to end")
    parser.add_argument("--workers", type=int, default=1, help="processes for --full")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    cube = (rng.standard_normal((16, 200, 128)) + 1j * rng.standard_normal((16, 200, 128))).astype(
        np.complex64
    )
    base = _clock(lambda i: np.fft.fft2(cube), range(20))
    print(
        f"baseline: 2-D FFT of a (16, 200, 128) complex64 cube: {1e3 * base[0]:.2f} ms wall, "
        f"{1e3 * base[1]:.2f} ms cpu"
    )
    b = base[1]

    sim = SequenceSim(0, seconds=10.0, seed=0)
    step = max(sim.n_radar // args.frames, 1)
    radar_items = range(0, sim.n_radar, step)
    lidar_items = range(0, sim.n_lidar, max(sim.n_lidar // max(args.frames // 2, 1), 1))
    snaps = {k: sim.scene.snapshot(sim.radar_measure_s(k)) for k in radar_items}
    scats = {k: sim.scatterers.scatterers(snaps[k]) for k in radar_items}
    print(
        f"scene: {len(sim.scene.objects)} objects, ego "
        f"{sim.scene.ego.distance(sim.seconds) / sim.seconds:.1f} m/s on average; "
        f"{np.mean([len(s) for s in scats.values()]):.0f} scatterers per radar frame"
    )

    t_scat = _clock(lambda k: sim.scatterers.scatterers(snaps[k]), radar_items)
    t_synth = _clock(
        lambda k: sim.radar.synthesize(scats[k], np.random.default_rng(k)), radar_items
    )
    t_radar = _clock(sim.radar_frame, radar_items)
    t_lidar = _clock(lambda j: sim.lidar_scan(j), lidar_items)
    t_lidar_truth = _clock(lambda j: sim.lidar_scan(j, with_truth=True), lidar_items)

    frame = sim.radar_frame(0).frame
    scan = sim.lidar_scan(0).scan
    with (
        tempfile.TemporaryDirectory() as tmp,
        LogWriter(Path(tmp) / "bench.mcap", "mcap", compression="lz4") as writer,
    ):
        writer.add_stream("/radar/packets", "ethernet_msgs/msg/Packet")
        writer.add_stream("/lidar/points", "sensor_msgs/msg/PointCloud2")

        def write_radar(_: int) -> None:
            datagrams = encode_frame_datagrams(frame)
            times = datagram_times_ns(frame.time_ns, datagrams, 1e9).tolist()
            for t, dg in zip(times, datagrams, strict=True):
                writer.write("/radar/packets", t, encode_packet_cdr(dg, t, 55556, 55555))

        def write_lidar(_: int) -> None:
            writer.write("/lidar/points", scan.time_ns, encode_scan(scan))

        t_dgram = _clock(lambda i: encode_frame_datagrams(frame), range(5))
        t_wradar = _clock(write_radar, range(5))
        t_wlidar = _clock(write_lidar, range(5))

    print(f"per radar frame ({len(radar_items)} frames):")
    _row("scatterers (visibility, physics)", t_scat, b)
    _row("cube synthesis (kernel, noise)", t_synth, b)
    _row("radar frame total", t_radar, b)
    _row("SMS datagrams (encode only)", t_dgram, b)
    _row("datagrams -> Packet -> MCAP", t_wradar, b)
    print(f"per LiDAR scan ({len(lidar_items)} scans, {len(scan)} points):")
    _row("scan (230k rays)", t_lidar, b)
    _row("scan + truth grid", t_lidar_truth, b)
    _row("PointCloud2 -> MCAP", t_wlidar, b)
    for col, name in ((0, "wall"), (1, "cpu")):
        total = 540 * (t_radar[col] + t_wradar[col]) + 300 * (t_lidar_truth[col] + t_wlidar[col])
        print(f"projected demo default (540 radar, 300 LiDAR, MCAP), {name}: {total:.0f} s")

    if args.full:
        with tempfile.TemporaryDirectory() as tmp:
            wall, cpu = time.perf_counter(), time.process_time()
            report = simulate(Path(tmp) / "sim", sequences=3, seconds=10.0, workers=args.workers)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            size = sum(p.stat().st_size for p in (Path(tmp) / "sim").rglob("*") if p.is_file())
        totals = report.totals()
        print(
            f"demo default end to end ({args.workers} worker(s)): {wall:.1f} s wall, "
            f"{cpu:.1f} s cpu of this process, "
            f"{totals['radar_frames']} radar frames, {totals['lidar_scans']} scans, "
            f"{totals['datagrams']} datagrams, {size / 1e6:.0f} MB"
        )


if __name__ == "__main__":
    main()
