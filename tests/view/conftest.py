"""Fixtures of the view tests: a tiny dataset (two sequences, labels on one) and two
predictions stores."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.datasets import Frame, write_dataset

from rdbev_data.config import GridSpec, RadarConfig, RigConfig
from rdbev_data.eval import PredictionWriter
from rdbev_data.store import open_dataset
from rdbev_data.view import ViewReport, write_view

GRID = GridSpec(res_m=2.0)
RIG = RigConfig(
    radar=RadarConfig(
        n_rx=3,
        n_range=24,
        n_doppler=16,
        rx_positions_m=(0.0, 0.002, 0.004),
        x_m=1.5,
        y_m=0.4,
        yaw_deg=10.0,
        pitch_deg=2.0,
        roll_deg=-1.0,
    )
)
SOURCE = {"path": "fake.mcap", "format": "mcap", "size_bytes": 1, "sha256": "0" * 64}
FRAMES = {"seq-a": 7, "seq-b": 3}
START_NS = 1_700_000_000_000_000_000
RADAR_PERIOD_NS = 55_555_555


def _times(seq: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    first = START_NS + (0 if seq == "seq-a" else 10**10)
    radar = first + np.arange(n, dtype=np.int64) * 2 * RADAR_PERIOD_NS
    lidar = radar + np.array([(-1) ** i * (1_000_000 + 250_000 * i) for i in range(n)], np.int64)
    return radar, lidar


@pytest.fixture(scope="session")
def view_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``seq-a`` (val, 7 frames, labels at 2.0 m) and ``seq-b`` (train, 3 frames, no
    labels); radar and LiDAR times differ frame by frame."""
    path = tmp_path_factory.mktemp("view") / "drive.zarr"
    rng = np.random.default_rng(7)
    times = {seq_id: _times(seq_id, n) for seq_id, n in FRAMES.items()}

    def frame_of(_: int, seq_id: str, i: int) -> Frame:
        radar, lidar = times[seq_id]
        cube = rng.integers(-900, 900, size=RIG.radar.cube_shape, dtype=np.int16)
        pts = np.column_stack(
            [
                rng.uniform(-5, 65, 40 + i),
                rng.uniform(-40, 40, 40 + i),
                rng.uniform(-2, 2, 40 + i),
                rng.uniform(0, 1, 40 + i),
            ]
        ).astype(np.float32)
        return Frame(cube, int(radar[i]), pts, int(lidar[i]), sensor_time=i, frame_counter=i)

    return write_dataset(
        path,
        RIG,
        {"seq-a": ("val", FRAMES["seq-a"]), "seq-b": ("train", FRAMES["seq-b"])},
        frame_of,
        labels={GRID: lambda *_: rng.integers(0, 4, size=GRID.shape).astype(np.uint8)},
        labelled=lambda seq_id, _: seq_id == "seq-a",
        sources=[SOURCE],
    )


def _write_preds(dataset: Path, out: Path, name: str, seed: int) -> Path:
    ds = open_dataset(dataset)
    rng = np.random.default_rng(seed)
    producer = {"kind": "baseline", "name": name, "params": {}}
    with PredictionWriter(out, ds, GRID, producer, dtype="float32") as writer:
        for seq_id, n in FRAMES.items():
            writer.write_sequence(seq_id, [rng.random(GRID.shape, np.float32) for _ in range(n)])
    return out


@pytest.fixture(scope="session")
def view_preds(view_dataset: Path) -> tuple[Path, Path]:
    """Two predictions stores of ``view_dataset`` at 2.0 m (float32, random values)."""
    folder = view_dataset.parent
    return (
        _write_preds(view_dataset, folder / "energy.zarr", "range-energy", 1),
        _write_preds(view_dataset, folder / "model.zarr", "my-model", 2),
    )


def write_recording(
    dataset: Path,
    preds: tuple[Path, Path],
    tmp_path_factory: pytest.TempPathFactory,
    suffix: str,
    frames: str,
) -> tuple[Path, ViewReport]:
    """Frames ``frames`` of ``seq-a`` with both predictions stores, written to a
    ``suffix`` recording in a fresh folder; the file and the report."""
    out = tmp_path_factory.mktemp(suffix.lstrip(".")) / f"seq-a{suffix}"
    return out, write_view(dataset, "seq-a", out, frames=frames, res=2.0, preds=preds)
