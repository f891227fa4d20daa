"""LiDAR decoding speed, as ratios to baselines measured in the same process.

1. decode_pointcloud2 on a 200k-point XYZIRT cloud (point_step 22) vs a plain
   ``numpy.frombuffer(...).copy()`` of the same message bytes (the cost of touching the
   data once), and vs the same cloud in a layout that needs per-field copies (float64
   x, y, z, uint16 intensity).
2. decode_velodyne_scan on the real VLS-128 bag (from ``$RDBEV_TEST_DATA``, see the
   README's Development section), per full scan, vs
   velodyne-decoder alone on packets already in memory (the part we do not own).
3. pair_frames on 100k LiDAR (10 Hz) and 180k radar (18 Hz) jittered timestamps vs a
   bare searchsorted nearest-neighbour lookup (which may use a radar frame twice).

Run: ``python benchmarks/bench_lidar.py`` (about 10 s on one core).
"""

from __future__ import annotations

import sqlite3
import sys
import timeit
from pathlib import Path

import numpy as np
import velodyne_decoder as vd
from rosbags.typesys import Stores, get_typestore

from rdbev_data.lidar import decode_pointcloud2, decode_velodyne_scan, encode_pointcloud2
from rdbev_data.lidar._velodyne import read_velodyne_packets
from rdbev_data.sync import pair_frames

N_POINTS = 200_000
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from support.real_data import VLS128_BAG, real_data_dir  # noqa: E402

BAG = real_data_dir() / VLS128_BAG


def best_s(fn, number: int, repeat: int = 5) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def bench_pointcloud2() -> None:
    rng = np.random.default_rng(0)
    cdr = encode_pointcloud2(
        rng.normal(0, 30, N_POINTS),
        rng.normal(0, 30, N_POINTS),
        rng.normal(0, 2, N_POINTS),
        rng.integers(0, 256, N_POINTS),
        rng.integers(0, 128, N_POINTS),
        rng.uniform(-0.1, 0, N_POINTS),
        stamp_ns=1,
    )
    copy_s = best_s(lambda: np.frombuffer(cdr, np.uint8).copy(), 50)
    decode_s = best_s(lambda: decode_pointcloud2(cdr, 0), 50)
    print(f"PointCloud2 XYZIRT, {N_POINTS} points, {len(cdr) / 1e6:.1f} MB")
    print(
        f"  numpy.frombuffer copy     {copy_s * 1e3:7.3f} ms   {N_POINTS / copy_s / 1e6:8.1f} Mpoints/s"
    )
    print(
        f"  decode_pointcloud2        {decode_s * 1e3:7.3f} ms   {N_POINTS / decode_s / 1e6:8.1f} Mpoints/s"
        f"   ratio {decode_s / copy_s:.2f}x the copy"
    )

    ts = get_typestore(Stores.ROS2_HUMBLE)
    pf = ts.types["sensor_msgs/msg/PointField"]
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "intensity"],
            "formats": ["<f8", "<f8", "<f8", "<u2"],
            "offsets": [0, 8, 16, 24],
            "itemsize": 32,
        }
    )
    cloud = np.zeros(N_POINTS, dtype)
    for name in ("x", "y", "z"):
        cloud[name] = rng.normal(0, 30, N_POINTS)
    msg = ts.types["sensor_msgs/msg/PointCloud2"](
        header=ts.types["std_msgs/msg/Header"](
            stamp=ts.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="l"
        ),
        height=1,
        width=N_POINTS,
        fields=[
            pf(name=n, offset=o, datatype=d, count=1)
            for n, o, d in [("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("intensity", 24, 4)]
        ],
        is_bigendian=False,
        point_step=32,
        row_step=32 * N_POINTS,
        data=np.frombuffer(cloud.tobytes(), np.uint8),
        is_dense=True,
    )
    mixed = bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
    mixed_copy_s = best_s(lambda: np.frombuffer(mixed, np.uint8).copy(), 50)
    mixed_s = best_s(lambda: decode_pointcloud2(mixed, 0), 20)
    print(
        f"  mixed layout (f8 xyz, u16 i, step 32)  {mixed_s * 1e3:7.3f} ms   "
        f"{N_POINTS / mixed_s / 1e6:8.1f} Mpoints/s   ratio {mixed_s / mixed_copy_s:.2f}x its copy"
    )


def bench_velodyne() -> None:
    if not BAG.is_file():
        print(f"VelodyneScan: skipped, {BAG} not found")
        return
    with sqlite3.connect(f"file:{BAG}?mode=ro", uri=True) as con:
        rows = con.execute("SELECT timestamp, data FROM messages ORDER BY timestamp").fetchall()
    t_ns, cdr = int(rows[1][0]), bytes(rows[1][1])
    _, packets = read_velodyne_packets(cdr)
    vector = vd.PacketVector()
    for stamp_ns, offset in packets:
        vector.append(vd.VelodynePacket(stamp_ns * 1e-9, cdr[offset : offset + vd.PACKET_SIZE]))
    lib_s = best_s(lambda: vd.ScanDecoder(vd.Config()).decode(vector), 10)
    ours_s = best_s(lambda: decode_velodyne_scan(cdr, t_ns), 10)
    n = decode_velodyne_scan(cdr, t_ns).points.shape[0]
    print(f"VelodyneScan VLS-128, {len(packets)} packets, {n} points (real bag, scan 2)")
    print(f"  velodyne-decoder alone    {lib_s * 1e3:7.2f} ms")
    print(
        f"  decode_velodyne_scan      {ours_s * 1e3:7.2f} ms   ratio {ours_s / lib_s:.2f}x   ({1 / ours_s:.0f} scans/s, sensor makes 10)"
    )


def bench_pairing() -> None:
    rng = np.random.default_rng(0)
    n_l, n_r = 100_000, 180_000
    lidar = (np.arange(n_l) * 100_000_000 + rng.normal(0, 2e6, n_l)).astype(np.int64)
    radar = (np.arange(n_r) * (1e9 / 18) + rng.normal(0, 1e6, n_r)).astype(np.int64)

    def nearest_only() -> np.ndarray:  # each LiDAR frame's nearest radar frame, no exclusivity
        r = np.sort(radar)
        right = np.clip(np.searchsorted(r, lidar), 1, r.size - 1)
        take_left = lidar - r[right - 1] <= r[right] - lidar
        return np.where(take_left, right - 1, right)

    nearest_s = best_s(nearest_only, 3, 3)
    pair_s = best_s(lambda: pair_frames(radar, lidar, 27_777_778), 3, 3)
    print(f"pair_frames, {n_l} LiDAR x {n_r} radar frames")
    print(
        f"  nearest neighbour lookup  {nearest_s * 1e3:7.2f} ms   (searchsorted, frames may repeat)"
    )
    print(f"  pair_frames               {pair_s * 1e3:7.2f} ms   ratio {pair_s / nearest_s:.1f}x")


if __name__ == "__main__":
    bench_pointcloud2()
    bench_velodyne()
    bench_pairing()
