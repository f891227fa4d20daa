"""Helpers of the store tests: synthetic frames, labels and small datasets."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
from support.datasets import Frame
from support.datasets import write_dataset as build_dataset

from rdbev_data.config import GridSpec, RadarConfig, RigConfig

CUBE_SHAPE = (2, 8, 16, 8, 2)
SOURCES = [{"path": "logs/drive.mcap", "format": "mcap", "size_bytes": 1234, "sha256": "ab" * 32}]
GRID = GridSpec(res_m=5.0)  # 12 x 16 cells: small label grids


def small_rig_config() -> RigConfig:
    return RigConfig(radar=RadarConfig(n_range=CUBE_SHAPE[2], n_doppler=CUBE_SHAPE[3]))


def frame(seq: int, i: int) -> dict[str, Any]:
    """Frame ``i`` of sequence ``seq``: deterministic, distinct per frame."""
    rng = np.random.default_rng(1000 * seq + i)
    n_points = int(rng.integers(0, 60))
    return {
        "cube": rng.integers(-2000, 2000, CUBE_SHAPE).astype(np.int16),
        "radar_time_ns": 1_000_000_000 + seq * 10**10 + i * 55_555_555,
        "sensor_time": 2**40 + i,
        "frame_counter": (seq * 100 + i) % 2**32,
        "points": rng.normal(size=(n_points, 4)).astype(np.float32),
        "lidar_time_ns": 1_000_000_000 + seq * 10**10 + i * 55_555_555 - 1_000 * (i % 7),
    }


def label_state(seq: int, i: int, grid: GridSpec = GRID) -> np.ndarray:
    rng = np.random.default_rng(7000 + 100 * seq + i)
    return rng.integers(0, 4, grid.shape).astype(np.uint8)


def label_attrs(grid: GridSpec = GRID) -> dict[str, Any]:
    return {"grid": grid.to_dict(), "label_config": {"ground": "height"}, "stats": {"occupied": 1}}


SEQUENCES = {"drive-0000": (0, 20, "train"), "drive-0001": (1, 5, "val")}


def write_dataset(
    path: Path,
    rig: RigConfig,
    sequences: dict[str, tuple[int, int, str]] = SEQUENCES,
    labels: bool = True,
) -> Path:
    """``sequences``: id -> (seed of :func:`frame`, frames, split)."""
    seeds = {seq_id: seed for seq_id, (seed, _, _) in sequences.items()}
    return build_dataset(
        path,
        rig,
        {seq_id: (split, n) for seq_id, (_, n, split) in sequences.items()},
        lambda _, seq_id, i: Frame(**frame(seeds[seq_id], i), extra={"missing_fraction": 0.01 * i}),
        labels={GRID: lambda _, seq_id, i: label_state(seeds[seq_id], i)} if labels else None,
        attrs=lambda grid, _: label_attrs(grid),
        sources=SOURCES,
        stats={"frames_paired": 25},
    )


def flip_byte_in_chunk(shard: Path, chunk: int, chunks_per_shard: int) -> None:
    """Flip a byte inside inner chunk ``chunk`` of a shard (index at the end: offset,
    nbytes as little-endian uint64 per chunk, then a crc32c)."""
    data = bytearray(shard.read_bytes())
    index = data[-(16 * chunks_per_shard + 4) : -4]
    offset, nbytes = struct.unpack_from("<QQ", index, 16 * chunk)
    data[offset + nbytes // 2] ^= 0x5A
    shard.write_bytes(bytes(data))
