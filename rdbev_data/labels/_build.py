"""Label every sequence of a dataset at one resolution: :func:`build_labels`.

Each sequence is labelled frame by frame (points read, labelled and written one frame
at a time, so memory stays flat however long the dataset) into
``sequences/<id>/labels/<res>/state`` through the store's :func:`write_labels`, which
writes a temporary group and renames it only when complete: an interrupted run never
leaves labels that look complete.  The label record holds the full label
configuration, the grid, the radar extrinsics and HFOV used, the toolkit and label
algorithm versions, and the sequence's statistics (handed to the store after the last
frame, so they are published with the labels).

Reruns are idempotent: a sequence whose complete labels were built with the same
configuration is skipped; one built with another configuration is a
:class:`LabelError` unless ``overwrite``.  Several resolutions live side by side.
With ``workers > 1`` sequences are labelled in a process pool, or on the Dask cluster
at ``scheduler`` (:mod:`rdbev_data.parallel`), each task owning one sequence's label
group; the result is identical to a serial run.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..config import GridSpec, LabelConfig, RadarConfig
from ..errors import ConfigError, LabelError
from ._frame import FrameLabeler, LabelCounters
from ._kernels import bin_table

__all__ = ["LABEL_ALGORITHM", "LabelsReport", "SequenceLabelStats", "build_labels"]

# Names the label definitions (binning, ties, traversal, states) of ``_kernels``; a change
# that alters any label changes this name, so old labels are not taken for current ones.
LABEL_ALGORITHM = "rdbev-visibility-1"

ProgressFn = Callable[[str, int, int], None]
"""``progress(seq_id, frames_done, n_frames)``: after each frame (serial) or sequence."""

_STATE_NAMES = ("outside", "unknown", "free", "occupied")
# The labeler's counters a label record holds (``frames`` is the record's own).
_POINT_COUNTS = ("points", "ground_points", "ignored_points", "plane_fallbacks")


@dataclass
class SequenceLabelStats:
    """Statistics of one sequence's labels.  ``cells`` sums each state over all frames;
    fractions are of the HFOV cells (M_sup = free + occupied); ``counters`` are the
    labeler's point counts (its ``frames`` is not recorded: ``n_frames`` is)."""

    seq_id: str
    n_frames: int
    status: str = "labelled"
    cells: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_STATE_NAMES, 0))
    counters: LabelCounters = field(default_factory=LabelCounters)
    seconds: float = 0.0

    @property
    def pos_frac(self) -> float:
        """Occupied fraction of M_sup (occupied / (free + occupied)); NaN when empty."""
        sup = self.cells["free"] + self.cells["occupied"]
        return self.cells["occupied"] / sup if sup else float("nan")

    @property
    def observable_frac(self) -> float:
        hfov = self.cells["unknown"] + self.cells["free"] + self.cells["occupied"]
        return (self.cells["free"] + self.cells["occupied"]) / hfov if hfov else float("nan")

    @property
    def unknown_frac(self) -> float:
        hfov = self.cells["unknown"] + self.cells["free"] + self.cells["occupied"]
        return self.cells["unknown"] / hfov if hfov else float("nan")

    def record(self) -> dict[str, Any]:
        """The ``stats`` entry of the label record (JSON: NaN written as null)."""
        return {
            "frames": self.n_frames,
            "cells": dict(self.cells),
            "pos_frac": _json_float(self.pos_frac),
            "observable_frac": _json_float(self.observable_frac),
            "unknown_frac": _json_float(self.unknown_frac),
            **{name: getattr(self.counters, name) for name in _POINT_COUNTS},
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.seq_id,
            "status": self.status,
            **self.record(),
            "seconds": round(self.seconds, 3),
        }

    @classmethod
    def from_record(cls, seq_id: str, stats: dict[str, Any], status: str) -> SequenceLabelStats:
        cells = stats.get("cells", {})
        return cls(
            seq_id=seq_id,
            n_frames=int(stats.get("frames", 0)),
            status=status,
            cells={name: int(cells.get(name, 0)) for name in _STATE_NAMES},
            counters=LabelCounters(**{name: int(stats.get(name, 0)) for name in _POINT_COUNTS}),
        )


@dataclass
class LabelsReport:
    """What :func:`build_labels` did: per sequence and overall statistics."""

    location: str
    res_key: str
    grid: dict[str, Any]
    label_config: dict[str, Any]
    workers: int
    sequences: list[SequenceLabelStats]
    seconds: float

    @property
    def overall(self) -> SequenceLabelStats:
        total = SequenceLabelStats("all", sum(s.n_frames for s in self.sequences), status="total")
        for s in self.sequences:
            for name in _STATE_NAMES:
                total.cells[name] += s.cells[name]
            total.counters.add(s.counters)
            total.seconds += s.seconds
        return total

    @property
    def labelled(self) -> int:
        return sum(s.status == "labelled" for s in self.sequences)

    @property
    def skipped(self) -> int:
        return sum(s.status == "skipped" for s in self.sequences)

    def to_dict(self) -> dict[str, Any]:
        overall = self.overall.to_dict()
        overall.pop("id")
        overall.pop("status")
        return {
            "location": self.location,
            "res": self.res_key,
            "grid": self.grid,
            "label_config": self.label_config,
            "workers": self.workers,
            "sequences_labelled": self.labelled,
            "sequences_skipped": self.skipped,
            "overall": overall,
            "sequences": [s.to_dict() for s in self.sequences],
            "seconds": round(self.seconds, 3),
        }


def _json_float(value: float) -> float | None:
    return None if value != value else round(value, 6)


def _radar_record(radar: RadarConfig) -> dict[str, Any]:
    keys = ("model", "x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg", "hfov_deg")
    return {key: getattr(radar, key) for key in keys}


def label_record(grid: GridSpec, config: LabelConfig, radar: RadarConfig) -> dict[str, Any]:
    """The configuration part of a label record (what decides every label)."""
    return {
        "algorithm": LABEL_ALGORITHM,
        "grid": grid.to_dict(),
        "label_config": dataclasses.asdict(config),
        "radar": _radar_record(radar),
    }


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    out = []
    for section, value in new.items():
        before = old.get(section)
        if isinstance(value, dict) and isinstance(before, dict):
            out += [
                f"{section}.{key}: {before.get(key)!r} -> {value[key]!r}"
                for key in value
                if before.get(key) != value[key]
            ]
        elif before != value:
            out.append(f"{section}: {before!r} -> {value!r}")
    return out


def build_labels(
    location: str | Path,
    res_m: float,
    *,
    label_cfg: LabelConfig | None = None,
    config_overrides: dict[str, Any] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: ProgressFn | None = None,
) -> LabelsReport:
    """Label every sequence of the dataset at ``location`` on the grid of ``res_m`` metres.

    ``label_cfg`` defaults to the dataset rig's ``[labels]`` section;
    ``config_overrides`` replaces single fields of it (``{"ground": "plane"}``).  The
    radar extrinsics and HFOV come from the dataset's rig.  Sequences are labelled by
    ``workers`` local processes or the Dask cluster at ``scheduler`` (or
    ``DASK_SCHEDULER_ADDRESS``), one task each.  Raises
    :class:`~rdbev_data.errors.DatasetNotFoundError` when there is no dataset,
    :class:`LabelError` when it has no frames or holds labels at this resolution built
    with another configuration (unless ``overwrite``).
    """
    from ..parallel import map_sequences
    from ..store import consolidate, consolidated_nodes, is_url, open_dataset

    started = time.perf_counter()
    dataset = open_dataset(location)
    grid = GridSpec(res_m=float(res_m))
    config = label_cfg if label_cfg is not None else dataset.rig.labels
    if config_overrides:
        try:
            config = dataclasses.replace(config, **config_overrides)
        except TypeError as exc:
            raise ConfigError(
                f"label option override {config_overrides!r} is invalid: {exc}"
            ) from None
    bin_table(config.bin_deg)  # a bad bin size fails here, before any work
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers {workers!r} must be an integer >= 1")
    radar = dataset.rig.radar
    sequences = [info for info in dataset.sequences() if info.n_frames > 0]
    if not sequences:
        raise LabelError(
            f"{dataset.location}: the dataset has no frames to label; ingest some logs first"
        )
    wanted = label_record(grid, config, radar)
    key = grid.key
    local = str(location)
    if "://" not in local:  # tasks in other processes (Dask workers) have another cwd
        local = os.path.abspath(local)
    todo: list[str] = []
    done: list[SequenceLabelStats] = []
    restated = False
    for info in sequences:
        reader = dataset.sequence(info.id)
        if key in reader.label_resolutions() and not overwrite:
            attrs = reader.label_attrs(key)
            changed = _differences({k: attrs.get(k) for k in wanted}, wanted)
            if changed:
                raise LabelError(
                    f"{dataset.location}: sequence {info.id!r} already has labels at {key!r} m built "
                    f"with another configuration ({'; '.join(changed[:3])}); pass --overwrite "
                    "(build_labels(..., overwrite=True)) to rebuild them"
                )
            if isinstance(attrs.get("stats"), dict):
                done.append(SequenceLabelStats.from_record(info.id, attrs["stats"], "skipped"))
            else:
                done.append(_restat(local, info.id, key))
                restated = True
            if progress is not None:
                progress(info.id, info.n_frames, info.n_frames)
        else:
            todo.append(info.id)
    tasks = [(local, seq_id, grid, config, radar, overwrite) for seq_id in todo]
    results = map_sequences(
        _label_sequence, tasks, workers, scheduler, progress, lambda s: s.n_frames
    )
    # A run killed after its last label set was published but before it consolidated
    # leaves nothing to label and stale consolidated metadata: the rerun consolidates then.
    unlisted = False
    if done and not is_url(local):
        listed = consolidated_nodes(local)
        unlisted = any(f"sequences/{s.seq_id}/labels/{key}" not in listed for s in done)
    if todo or restated or unlisted:
        consolidate(local)
    by_id = {s.seq_id: s for s in done + results}
    return LabelsReport(
        location=dataset.location,
        res_key=key,
        grid=grid.to_dict(),
        label_config=dataclasses.asdict(config),
        workers=workers,
        sequences=[by_id[info.id] for info in sequences],
        seconds=time.perf_counter() - started,
    )


def _label_sequence(
    location: str,
    seq_id: str,
    grid: GridSpec,
    config: LabelConfig,
    radar: RadarConfig,
    overwrite: bool,
    progress: ProgressFn | None = None,
) -> SequenceLabelStats:
    """Label one sequence (a process-pool task: it owns that sequence's label group)."""
    from ..store import open_dataset, write_labels

    started = time.perf_counter()
    reader = open_dataset(location).sequence(seq_id)
    labeler = FrameLabeler(grid, radar, config)
    stats = SequenceLabelStats(seq_id, reader.n_frames)
    totals = np.zeros(4, np.int64)

    def states() -> Iterator[np.ndarray]:
        for i in range(reader.n_frames):
            state = labeler.label(reader.points(i))
            # 5x faster than np.bincount, which converts the uint8 states to intp first
            counts = [int(np.count_nonzero(state == value)) for value in (1, 2, 3)]
            totals[:] += np.array([state.size - sum(counts), *counts], np.int64)
            yield state
            if progress is not None:
                progress(seq_id, i + 1, reader.n_frames)

    def finish() -> dict[str, Any]:
        stats.cells = dict(zip(_STATE_NAMES, (int(v) for v in totals), strict=True))
        stats.counters = labeler.counters
        return {"stats": stats.record()}

    record = {**label_record(grid, config, radar), "toolkit_version": __version__}
    write_labels(location, seq_id, grid.key, states(), record, overwrite, finish=finish)
    stats.seconds = time.perf_counter() - started
    return stats


def _restat(location: str, seq_id: str, key: str) -> SequenceLabelStats:
    """Statistics of stored labels that lack them (written by ``write_labels`` without
    ``stats``): counted from the states, point counts unknown."""
    from ..store import open_dataset

    reader = open_dataset(location).sequence(seq_id)
    labels = reader.labels(key)
    totals = np.zeros(4, np.int64)
    for i in range(reader.n_frames):
        totals += np.bincount(np.asarray(labels[i]).ravel(), minlength=4)
    stats = SequenceLabelStats(seq_id, reader.n_frames, status="skipped")
    stats.cells = dict(zip(_STATE_NAMES, (int(v) for v in totals), strict=True))
    _attach_stats(location, seq_id, key, stats.record())
    return stats


def _attach_stats(location: str, seq_id: str, key: str, stats: dict[str, Any]) -> None:
    """Add ``stats`` to the record of a complete label group that has none (one
    attribute write of its ``zarr.json``, which zarr makes atomic)."""
    import zarr

    group = zarr.open_group(
        Path(location) / "sequences" / seq_id / "labels" / key, mode="r+", zarr_format=3
    )
    group.update_attributes({"stats": stats})
