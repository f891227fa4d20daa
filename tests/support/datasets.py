"""The one dataset builder of the tests: a small dataset on disk, written through the
store's own writer (``DatasetWriter``, ``write_labels``, ``consolidate``).

A test describes what it needs by a frame function and, for labels, a state function
per grid; :func:`write_dataset` does the writing in one fixed order (the frames of each
sequence in turn, then the labels of each grid and sequence), so a function that draws
from one shared random generator gets the same numbers every run.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rdbev_data.config import GridSpec, RigConfig, SplitConfig, SyncConfig
from rdbev_data.store import DatasetWriter, consolidate, write_labels

__all__ = ["SOURCE", "Frame", "label_attrs", "write_dataset"]

SOURCE: dict[str, Any] = {
    "path": "logs/drive.mcap",
    "format": "mcap",
    "size_bytes": 1,
    "sha256": "00" * 32,
}


@dataclass(frozen=True)
class Frame:
    """One paired frame, as ``SequenceWriter.append`` takes it."""

    cube: np.ndarray
    radar_time_ns: int
    points: np.ndarray
    lidar_time_ns: int
    sensor_time: int = 0
    frame_counter: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


# (sequence number, sequence id, frame index) -> the frame, or its label states
FrameOf = Callable[[int, str, int], Frame]
StatesOf = Callable[[int, str, int], np.ndarray]


def label_attrs(grid: GridSpec, seq_id: str = "") -> dict[str, Any]:
    """The label record of ``grid`` with empty label settings and statistics."""
    return {"grid": grid.to_dict(), "label_config": {}, "stats": {}}


def write_dataset(
    path: Path,
    rig: RigConfig,
    sequences: Mapping[str, tuple[str, int]],
    frame: FrameOf,
    *,
    labels: Mapping[GridSpec, StatesOf] | None = None,
    labelled: Callable[[str, GridSpec], bool] | None = None,
    attrs: Callable[[GridSpec, str], dict[str, Any]] = label_attrs,
    sources: Sequence[dict[str, Any]] = (SOURCE,),
    stats: dict[str, Any] | None = None,
    expected_frames: bool = False,
) -> Path:
    """Write a dataset at ``path``; ``sequences`` maps id -> (split, n_frames), numbered
    0, 1, ... in that order; ``frame`` gives each frame.  ``labels`` maps each grid to
    the states of a frame; they are written with the record ``attrs(grid, seq_id)`` for
    the sequences where ``labelled(seq_id, grid)`` (default all), and the dataset is
    then consolidated.  ``expected_frames`` announces each sequence's length to the writer;
    ``stats`` goes to the root record's statistics."""
    sources = [dict(s) for s in sources]
    writer = DatasetWriter(path, rig=rig, sync=SyncConfig(), split=SplitConfig(), sources=sources)
    for number, (seq_id, (_, n_frames)) in enumerate(sequences.items()):
        expected = n_frames if expected_frames else None
        with writer.sequence_writer(seq_id, sources[0]["path"], expected_frames=expected) as seq:
            for i in range(n_frames):
                f = frame(number, seq_id, i)
                times = (f.radar_time_ns, f.sensor_time, f.frame_counter)
                seq.append(f.cube, *times, f.points, f.lidar_time_ns, f.extra or None)
    writer.finalize({s: split for s, (split, _) in sequences.items()}, stats or {})
    if labels:
        for grid, states_of in labels.items():
            for number, (seq_id, (_, n_frames)) in enumerate(sequences.items()):
                if labelled is None or labelled(seq_id, grid):
                    states = (states_of(number, seq_id, i) for i in range(n_frames))
                    write_labels(path, seq_id, grid.key, states, attrs(grid, seq_id))
        consolidate(path)
    return path
