"""Helpers of the export tests: a small dataset written with the store's public API."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import zarr
from support.datasets import Frame, StatesOf
from support.datasets import write_dataset as write_labelled

from rdbev_data.config import GridSpec, RadarConfig, RigConfig

CUBE_SHAPE = (2, 8, 8, 4, 2)
SOURCES = [{"path": "logs/drive.mcap", "format": "mcap", "size_bytes": 99, "sha256": "cd" * 32}]
GRID_5 = GridSpec(res_m=5.0)  # 12 x 16
GRID_4 = GridSpec(res_m=4.0)  # 15 x 19
# id -> (seed, frames, split, label grids).  "a" spans two cube shards (16 frames each)
# and has a frame without points; "c" lacks the 4.0 m labels.
SEQUENCES: dict[str, tuple[int, int, str, tuple[GridSpec, ...]]] = {
    "a": (0, 21, "train", (GRID_5, GRID_4)),
    "b": (1, 4, "val", (GRID_5, GRID_4)),
    "c": (2, 3, "train", (GRID_5,)),
}


def rig() -> RigConfig:
    return RigConfig(
        radar=RadarConfig(n_rx=CUBE_SHAPE[1], n_range=CUBE_SHAPE[2], n_doppler=CUBE_SHAPE[3])
    )


def frame(seed: int, i: int) -> dict[str, Any]:
    rng = np.random.default_rng(100 * seed + i)
    n_points = 0 if i == 3 else int(rng.integers(1, 40))
    t = 5_000_000_000 + seed * 10**11 + i * 50_000_000
    return {
        "cube": rng.integers(-30000, 30000, CUBE_SHAPE).astype(np.int16),
        "radar_time_ns": t,
        "sensor_time": 2**63 + 17 * i,  # above int64: uint64 must survive the copy
        "frame_counter": 2**32 - 3 + i if i < 3 else i,
        "points": rng.normal(size=(n_points, 4)).astype(np.float32),
        "lidar_time_ns": t - 700 * i,
    }


def state(seed: int, i: int, grid: GridSpec) -> np.ndarray:
    rng = np.random.default_rng(9000 + 100 * seed + i + int(grid.res_m * 10))
    return rng.integers(0, 4, grid.shape).astype(np.uint8)


def write_dataset(path: Path) -> Path:
    seeds = {seq_id: seed for seq_id, (seed, *_) in SEQUENCES.items()}

    def frame_of(_: int, seq_id: str, i: int) -> Frame:
        extra = {"missing_fraction": 0.5 * i, "partial": i % 2 == 0}
        return Frame(**frame(seeds[seq_id], i), extra=extra)

    def states_of(grid: GridSpec) -> StatesOf:
        return lambda _, seq_id, i: state(seeds[seq_id], i, grid)

    return write_labelled(
        path,
        rig(),
        {seq_id: (split, n) for seq_id, (_, n, split, _) in SEQUENCES.items()},
        frame_of,
        labels={grid: states_of(grid) for grid in (GRID_5, GRID_4)},
        labelled=lambda seq_id, grid: grid in SEQUENCES[seq_id][3],
        attrs=lambda grid, seq_id: {
            "grid": grid.to_dict(),
            "label_config": {"ground": "height"},
            "stats": {"seq": seq_id},
        },
        sources=SOURCES,
        stats={"frames_paired": 28},
    )


def open_copy(path: Path, zarr_format: int = 2) -> zarr.Group:
    """The export at ``path`` opened with plain zarr, no rdbev code involved."""
    return zarr.open_group(path, mode="r", zarr_format=2 if zarr_format == 2 else 3)


def node_array(group: zarr.Group, path: str) -> zarr.Array:
    node = group[path]
    assert isinstance(node, zarr.Array), f"{path} is not an array"
    return node


def node_group(group: zarr.Group, path: str) -> zarr.Group:
    node = group[path]
    assert isinstance(node, zarr.Group), f"{path} is not a group"
    return node


def read(group: zarr.Group, path: str) -> np.ndarray:
    return np.asarray(node_array(group, path)[...])


def children(group: zarr.Group, path: str) -> list[str]:
    return sorted(name for name, _ in node_group(group, path).members())


def root_record(group: zarr.Group) -> dict[str, Any]:
    record = group.attrs.asdict()["rdbev"]
    assert isinstance(record, dict)
    return dict(record)


def dims(array: zarr.Array) -> list[str]:
    return [str(d) for d in getattr(array.metadata, "dimension_names", None) or ()]
