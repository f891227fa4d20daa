"""A tiny rdbev dataset for the model tests, written with the store's own writer.

Small cubes (2 x 8 x R x D, R = 32, D = 16 by default) so that the tiny model trains in
seconds.  Each frame has one point target: a coherent return at range bin r with an
inter-antenna phase step set by its azimuth, and its label marks the matching BEV cells
occupied, so a model can learn the mapping.  Labels: outside a +-32 deg sector 0, a few
far cells unknown (1), the rest free (2) or occupied (3).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from support.datasets import Frame, StatesOf, write_dataset

from rdbev_data.config import GridSpec, RadarConfig, RigConfig

SOURCE = {"path": "synthetic.mcap", "format": "mcap", "size_bytes": 0, "sha256": "0" * 64}


def small_rig(n_range: int = 32, n_doppler: int = 16) -> RigConfig:
    radar = replace(
        RadarConfig(), n_range=n_range, n_doppler=n_doppler, range_gate_m=60.0 / n_range
    )
    return RigConfig(radar=radar)


def _frame(rng: np.random.Generator, rig: RigConfig, k: int) -> tuple[np.ndarray, float, float]:
    radar = rig.radar
    cube = rng.normal(0, 20, radar.cube_shape)
    r_bin = 4 + (7 * k) % (radar.n_range - 8)
    az = math.radians(-25 + (17 * k) % 50)
    phase = np.pi * math.sin(az) * np.arange(radar.n_rx)
    for c in range(radar.n_chirps):
        cube[c, :, r_bin, 3, 0] += 2000 * np.cos(phase)
        cube[c, :, r_bin, 3, 1] += 2000 * np.sin(phase)
    return cube.astype(np.int16), (r_bin + 0.5) * radar.range_gate_m, az


def _states(grid: GridSpec, range_m: float, az: float) -> np.ndarray:
    x = grid.x_min_m + (np.arange(grid.height) + 0.5) * grid.res_m
    y = grid.y_min_m + (np.arange(grid.width) + 0.5) * grid.res_m
    xx, yy = np.meshgrid(x, y, indexing="ij")
    rr, aa = np.hypot(xx, yy), np.arctan2(yy, xx)
    states = np.zeros(grid.shape, np.uint8)
    states[np.abs(aa) <= math.radians(32)] = 2
    states[(states == 2) & (rr > 55)] = 1
    tx, ty = range_m * math.cos(az), range_m * math.sin(az)
    states[(states == 2) & (np.hypot(xx - tx, yy - ty) < 2.5)] = 3
    return states


def make_dataset(
    path: Path,
    *,
    sequences: dict[str, tuple[str, int]] | None = None,
    resolutions: tuple[float, ...] = (0.5,),
    rig: RigConfig | None = None,
    seed: int = 0,
) -> Path:
    """Write a dataset at ``path``: ``sequences`` maps id -> (split, n_frames)."""
    rig = rig or small_rig()
    sequences = sequences or {"seq-a": ("train", 6), "seq-b": ("train", 4), "seq-c": ("val", 4)}
    rng = np.random.default_rng(seed)
    targets: dict[str, list[tuple[float, float]]] = {s: [] for s in sequences}

    def frame_of(_: int, seq_id: str, i: int) -> Frame:
        cube, range_m, az = _frame(rng, rig, sum(len(v) for v in targets.values()))
        targets[seq_id].append((range_m, az))
        t = 1_000_000_000 + i * 100_000_000
        return Frame(cube, t, np.zeros((3, 4), np.float32), t, sensor_time=i, frame_counter=i)

    def states_of(grid: GridSpec) -> StatesOf:
        return lambda _, seq_id, i: _states(grid, *targets[seq_id][i])

    grids = [GridSpec(res_m=res) for res in resolutions]
    return write_dataset(
        path,
        rig,
        sequences,
        frame_of,
        labels={grid: states_of(grid) for grid in grids},
        attrs=lambda grid, _: {"grid": grid.to_dict(), "stats": {}},
        sources=[SOURCE],
        expected_frames=True,
    )
