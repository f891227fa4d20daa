"""Helpers of the label tests: run the kernels through the labeler, random clouds, and
the real VLS-128 scans."""

from __future__ import annotations

import sqlite3
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from support.datasets import Frame, write_dataset
from support.real_data import VLS128_BAG, real_file

from rdbev_data.config import GridSpec, LabelConfig, RadarConfig, RigConfig
from rdbev_data.labels import FrameLabeler, bin_table, ground_model
from rdbev_data.labels._frame import scan_frame


def kernel_scan(
    points: np.ndarray, grid: GridSpec, config: LabelConfig, arc: tuple[int, int] = (-1, -1)
):
    """:func:`scan_points` as the labeler calls it (``arc`` (-1, -1): every bin)."""
    return scan_frame(points, ground_model(points, config), bin_table(config.bin_deg), grid, arc)


def kernel_label(
    points: np.ndarray, grid: GridSpec, hfov: np.ndarray, config: LabelConfig
) -> dict[str, np.ndarray]:
    """The labeler's kernels over every bin, like the reference's ref_label_frame."""
    labeler = FrameLabeler(grid, RadarConfig(), config, hfov_mask=hfov, hfov_only=False)
    labels = labeler.label_detail(points)
    names = ("states", "occupied", "observed", "counts")
    return {name: getattr(labels, name) for name in names}


def random_cloud(rng: np.random.Generator, n: int, extent_m: float = 70.0) -> np.ndarray:
    """Returns all around the origin: ground at about -1.9 m, obstacles above, some
    exactly on cell and bin boundaries, some at the origin and some non-finite."""
    pts = np.empty((n, 4), np.float32)
    pts[:, 0] = rng.uniform(-extent_m, extent_m, n)
    pts[:, 1] = rng.uniform(-extent_m, extent_m, n)
    pts[:, 2] = np.where(rng.random(n) < 0.4, rng.normal(-1.9, 0.1, n), rng.uniform(-1.5, 2.0, n))
    pts[:, 3] = rng.uniform(0, 255, n)
    m = n // 20
    if m == 0:
        return pts
    pts[:m, 0] = np.round(pts[:m, 0] / 0.35) * 0.35  # on cell boundaries (as float32)
    pts[m : 2 * m, 1] = 0.0  # on the 0 and 180 deg bin boundaries
    pts[2 * m : 3 * m, 1] = pts[2 * m : 3 * m, 0]  # on the 45 / 225 deg boundaries
    pts[3 * m, :3] = 0.0  # at the origin: ignored
    pts[3 * m + 1, 2] = np.nan  # non-finite: ignored
    pts[3 * m + 2, 0] = np.inf
    return pts


@lru_cache(maxsize=1)
def _vls128_scans() -> tuple[np.ndarray, ...]:
    try:
        from rdbev_data.lidar import decode_velodyne_scan
    except ImportError:  # pragma: no cover - the lidar package is part of the tree
        decode_velodyne_scan = None
    with sqlite3.connect(f"file:{real_file(VLS128_BAG)}?mode=ro", uri=True) as con:
        rows = con.execute("SELECT timestamp, data FROM messages ORDER BY timestamp").fetchall()
    if decode_velodyne_scan is not None:
        return tuple(decode_velodyne_scan(bytes(data), int(t)).points for t, data in rows)
    return tuple(_decode_directly(bytes(data)) for _, data in rows)  # pragma: no cover


def _decode_directly(cdr: bytes) -> np.ndarray:  # pragma: no cover - fallback only
    import velodyne_decoder as vd
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(
        get_types_from_msg(
            "builtin_interfaces/Time stamp\nuint8[1206] data", "velodyne_msgs/msg/VelodynePacket"
        )
    )
    store.register(
        get_types_from_msg(
            "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets",
            "velodyne_msgs/msg/VelodyneScan",
        )
    )
    msg = store.deserialize_cdr(cdr, "velodyne_msgs/msg/VelodyneScan")
    vector = vd.PacketVector(
        [
            vd.VelodynePacket(p.stamp.sec + p.stamp.nanosec * 1e-9, bytes(p.data))
            for p in msg.packets
        ]
    )
    _, points = vd.ScanDecoder(vd.Config()).decode(vector)
    return np.ascontiguousarray(points[:, :4], dtype=np.float32)


def vls128_scans() -> tuple[np.ndarray, ...]:
    """The 4 real VLS-128 scans (float32 (N, 4)), or skip when the recording is absent."""
    real_file(VLS128_BAG)
    try:
        import velodyne_decoder  # noqa: F401
    except ImportError:
        pytest.skip("velodyne-decoder is not installed; it decodes the real VLS-128 scans")
    return _vls128_scans()


# A small dataset with synthetic LiDAR scenes (tests/labels/conftest.py copies it).

CUBE_SHAPE = (2, 8, 4, 4, 2)
SEQUENCES = {"seq-a": (6, "train"), "seq-b": (4, "train"), "seq-c": (3, "val")}
SOURCES = [{"path": "logs/drive.mcap", "format": "mcap", "size_bytes": 1, "sha256": "00" * 32}]


def scene(seq: int, i: int) -> np.ndarray:
    """A LiDAR frame: ground rings and three boxes that move from frame to frame."""
    rng = np.random.default_rng(100 * seq + i)
    azimuth = rng.uniform(-np.pi, np.pi, 4000)
    radius = rng.uniform(3, 50, 4000)
    ground = np.c_[radius * np.cos(azimuth), radius * np.sin(azimuth), rng.normal(-1.9, 0.05, 4000)]
    boxes = []
    for cx, cy in ((12.0 + i, -3.0 + seq), (25.0, 6.0 - i), (40.0 - 2 * seq, -12.0)):
        n = 300
        boxes.append(
            np.c_[
                rng.uniform(cx, cx + 2, n), rng.uniform(cy, cy + 1.5, n), rng.uniform(-1.5, 0.5, n)
            ]
        )
    xyz = np.concatenate([ground, *boxes])
    return np.c_[xyz, rng.uniform(0, 100, xyz.shape[0])].astype(np.float32)


def write_labels_dataset(path: Path) -> Path:
    rig = RigConfig(radar=RadarConfig(n_range=CUBE_SHAPE[2], n_doppler=CUBE_SHAPE[3]))

    def frame_of(seq: int, _: str, i: int) -> Frame:
        t = 10**9 + seq * 10**10 + i * 10**8
        points = scene(seq, i)
        cube = np.zeros(CUBE_SHAPE, np.int16)
        return Frame(cube, t, points, t, sensor_time=i, frame_counter=i)

    sequences = {seq_id: (split, n) for seq_id, (n, split) in SEQUENCES.items()}
    return write_dataset(path, rig, sequences, frame_of, sources=SOURCES)
