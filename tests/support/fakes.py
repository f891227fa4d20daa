"""An in-memory dataset with the store's reader API, for the evaluator tests."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rdbev_data.config import GridSpec, RigConfig, default_rig
from rdbev_data.errors import LabelError


@dataclass(frozen=True)
class Info:
    id: str
    split: str
    n_frames: int
    source: str = "fake"


@dataclass
class FakeSequence:
    id: str
    split: str
    n_frames: int
    labels_by_res: dict[str, np.ndarray]
    cube_array: np.ndarray | None = None
    attrs_by_res: dict[str, dict[str, Any]] = field(default_factory=dict)

    def labels(self, res: str | float) -> np.ndarray:
        key = str(res)
        if key not in self.labels_by_res:
            raise LabelError(f"sequence {self.id!r} has no labels at {key} m")
        return self.labels_by_res[key]

    def label_attrs(self, res: str | float) -> dict[str, Any]:
        return self.attrs_by_res.get(str(res), {})

    def cube(self, i: int) -> np.ndarray:
        assert self.cube_array is not None
        return self.cube_array[i]

    def cubes(self, start: int, stop: int) -> np.ndarray:
        assert self.cube_array is not None
        return self.cube_array[start:stop]


@dataclass
class FakeDataset:
    """The subset of rdbev_data.store.Dataset the evaluator uses."""

    seqs: list[FakeSequence]
    rig: RigConfig = field(default_factory=default_rig)
    location: str = "fake.zarr"
    dataset_id: str = "00000000-0000-0000-0000-000000000001"

    @property
    def record(self) -> dict[str, Any]:
        return {"dataset_id": self.dataset_id}

    def sequences(self, split: str | None = None) -> list[Info]:
        return [Info(s.id, s.split, s.n_frames) for s in self.seqs if split in (None, s.split)]

    def sequence(self, seq_id: str) -> FakeSequence:
        return next(s for s in self.seqs if s.id == seq_id)

    def label_resolutions(self) -> list[str]:
        return sorted({k for s in self.seqs for k in s.labels_by_res})


def synthetic_states(
    rng: np.random.Generator, n: int, grid: GridSpec, pos: float = 0.06
) -> np.ndarray:
    """uint8 (n, H, W) states: 0 outside a wedge, else unknown / free / occupied at random."""
    h, w = grid.shape
    states = rng.choice(
        np.array([1, 2, 3], dtype=np.uint8), size=(n, h, w), p=[0.3, 0.7 - pos, pos]
    )
    cols = np.arange(w)[None, :]
    rows = np.arange(h)[:, None]
    inside = np.abs(cols - w / 2) <= rows * 0.62 + 1
    return np.where(inside[None], states, 0).astype(np.uint8)


def fake_dataset(
    rng: np.random.Generator,
    grid: GridSpec,
    splits: dict[str, str],
    n_frames: int = 6,
    cubes: bool = False,
    cube_shape: tuple[int, ...] = (2, 2, 40, 8, 2),
) -> FakeDataset:
    seqs = []
    for seq_id, split in splits.items():
        states = synthetic_states(rng, n_frames, grid)
        cube = (
            rng.integers(-200, 200, size=(n_frames, *cube_shape), dtype=np.int16) if cubes else None
        )
        seqs.append(
            FakeSequence(
                seq_id,
                split,
                n_frames,
                {grid.key: states},
                cube,
                {grid.key: {"grid": grid.to_dict()}},
            )
        )
    return FakeDataset(seqs)
