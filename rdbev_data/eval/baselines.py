"""Baselines written as predictions stores: the paper's two and two more.

- **random-prior**: every cell of every frame gets the constant
  ``pos_frac_train = (occupied cells) / (M_sup cells)`` counted over all frames of the
  TRAIN split at the resolution (stored as the nearest float16).  Its AP on another
  split equals that split's pos_frac; its F1 threshold selects every cell.
- **range-energy**: for each frame, the mean RD magnitude
  ``E[r] = mean over chirp c, rx a, doppler d of sqrt(re^2 + im^2)`` gives a 1-D range
  profile (R,), min-max normalised per frame to [0, 1]
  (``(E - min E) / (max E - min E)``; all zeros when the profile is flat).  Each BEV
  cell takes ``E_norm[floor(range_m / range_gate_m)]`` with ``range_m`` the distance of
  its centre from the radar (:func:`~rdbev_data.eval.bands.cell_polar`); cells beyond
  the last range gate get 0.  This assumes azimuthal symmetry, as in the paper.

Two more, beyond the paper:

- **beamform**: delay-and-sum (Bartlett) beamforming of each frame over the rx antennas
  with the rig's ``rx_positions_m``, ``carrier_hz`` and optional rx calibration:
  ``P[r, theta] = sum over the chosen chirps c and every Doppler bin d of
  |a(theta)^H x[c, :, r, d]|^2``, TX-RX leakage gates (nearer than 1 m) excluded,
  ``log10`` and min-max normalised per frame, each BEV cell the bilinear lookup of that
  map at its own range and azimuth from the radar (:mod:`rdbev_data.beamform` gives the
  steering convention, the angle grid and the details).  ``chirps`` picks the chirp
  labels of the rig to sum (:func:`parse_chirps`; default all of them, A+B on the
  reference rig).
- **cell-prior**: every frame gets the same map, each cell's occupied frequency over
  the TRAIN split, ``occupied / (free + occupied)`` counted at that cell over all train
  frames; a cell that is never in M_sup in the train split gets ``pos_frac_train``, the
  random prior's constant.  It shows how much of an AP a fixed spatial prior explains.

:func:`run_baseline` writes one sequence per task through :mod:`rdbev_data.parallel`
(serial, ``workers`` local processes or the Dask cluster at ``scheduler``); the store's
root record is this process's.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .. import beamform as bf
from ..config import GridSpec, RadarConfig, parse_chirps
from ..errors import ConfigError, EvalError, LabelError
from .bands import cell_polar
from .evaluation import open_dataset_arg, parse_res, parse_split
from .predictions import PredictionWriter, SequenceTarget, write_sequence_group

__all__ = [
    "BASELINES",
    "CellPrior",
    "label_grid",
    "normalise_profile",
    "parse_chirps",
    "range_energy_frame",
    "range_gate_map",
    "range_profile",
    "run_baseline",
    "train_cell_prior",
    "train_pos_frac",
]

BASELINES = ("random-prior", "range-energy", "beamform", "cell-prior")
AZIMUTH_OVERSAMPLE = 4
LABEL_BLOCK_FRAMES = 64
CUBE_BLOCK_FRAMES = 16
_GRID_FIELDS = ("res_m", "x_min_m", "x_max_m", "y_min_m", "y_max_m")


def label_grid(dataset: Any, res_key: str) -> GridSpec:
    """The grid of the labels at ``res_key`` (from the label attributes; the default
    extent at that resolution when no sequence has labels or the attributes omit it)."""
    if res_key in dataset.label_resolutions():
        for info in dataset.sequences():
            try:
                attrs = dataset.sequence(info.id).label_attrs(res_key) or {}
            except LabelError:
                continue
            grid = attrs.get("grid")
            if isinstance(grid, dict) and all(k in grid for k in _GRID_FIELDS):
                return GridSpec(**{k: float(grid[k]) for k in _GRID_FIELDS})
            break
    return GridSpec(res_m=float(res_key))


def _train_label_blocks(dataset: Any, res_key: str, what: str) -> Iterator[np.ndarray]:
    """uint8 (k, H, W) label blocks of every TRAIN sequence at ``res_key``."""
    infos = dataset.sequences("train")
    if not infos:
        raise EvalError(
            f"{dataset.location}: no train sequences; the {what} is estimated on the "
            "train split labels"
        )
    for info in infos:
        try:
            labels = dataset.sequence(info.id).labels(res_key)
        except LabelError as exc:
            raise LabelError(
                f"{exc}; build them with `rdbev labels DATASET --res {res_key}`"
            ) from None
        for start in range(0, info.n_frames, LABEL_BLOCK_FRAMES):
            yield np.asarray(labels[start : start + LABEL_BLOCK_FRAMES])


def train_pos_frac(dataset: Any, res_key: str) -> tuple[float, int, int]:
    """(pos_frac, M_sup cells, frames) over the TRAIN split labels at ``res_key``."""
    positives = cells = frames = 0
    for states in _train_label_blocks(dataset, res_key, "random prior"):
        counts = np.bincount(states.reshape(-1), minlength=4)
        positives += int(counts[3])
        cells += int(counts[2] + counts[3])
        frames += states.shape[0]
    if cells == 0:
        raise EvalError(f"{dataset.location}: the train labels at {res_key} m hold no M_sup cell")
    return positives / cells, cells, frames


class CellPrior(NamedTuple):
    """The cell prior of a dataset's TRAIN split at one resolution: ``prior`` float64
    (H, W) ``occupied / (free + occupied)`` per cell (``pos_frac`` where ``support`` is
    0), ``support`` int64 (H, W) each cell's M_sup count, the ``frames`` counted and
    ``pos_frac`` the overall occupied fraction of M_sup (the random prior's)."""

    prior: np.ndarray
    support: np.ndarray
    frames: int
    pos_frac: float


def train_cell_prior(dataset: Any, res_key: str, grid: GridSpec) -> CellPrior:
    """The :class:`CellPrior` of the TRAIN split labels at ``res_key`` on ``grid``."""
    occupied = np.zeros(grid.shape, np.int64)
    support = np.zeros(grid.shape, np.int64)
    frames = 0
    for states in _train_label_blocks(dataset, res_key, "cell prior"):
        if states.shape[1:] != grid.shape:
            raise EvalError(
                f"{dataset.location}: train labels at {res_key} m have shape "
                f"{states.shape[1:]}, not the grid's {grid.shape}"
            )
        occupied += np.count_nonzero(states == 3, axis=0)
        support += np.count_nonzero(states >= 2, axis=0)
        frames += states.shape[0]
    total = int(support.sum())
    if total == 0:
        raise EvalError(f"{dataset.location}: the train labels at {res_key} m hold no M_sup cell")
    fallback = float(occupied.sum()) / total
    prior = np.full(grid.shape, fallback, np.float64)
    seen = support > 0
    prior[seen] = occupied[seen] / support[seen]
    return CellPrior(prior, support, frames, fallback)


def range_profile(cubes: np.ndarray) -> np.ndarray:
    """float32 (..., R) mean magnitude over chirp, rx and Doppler of int16 cubes
    (..., C, rx, R, D, 2) (last axis real, imaginary)."""
    values = np.asarray(cubes)
    if values.ndim < 5 or values.shape[-1] != 2:
        raise EvalError(f"cube shape {values.shape} is not (..., chirp, rx, range, doppler, 2)")
    x = values.astype(np.float32)
    magnitude = np.sqrt(x[..., 0] * x[..., 0] + x[..., 1] * x[..., 1])
    nd = magnitude.ndim
    return magnitude.mean(axis=(nd - 4, nd - 3, nd - 1), dtype=np.float32)


def normalise_profile(profile: np.ndarray) -> np.ndarray:
    """Min-max normalisation of (..., R) profiles to [0, 1] along the last axis; a flat
    profile becomes zeros."""
    lo = profile.min(axis=-1, keepdims=True)
    span = profile.max(axis=-1, keepdims=True) - lo
    safe = np.where(span > 0, span, 1)
    return np.clip(np.where(span > 0, (profile - lo) / safe, 0), 0, 1).astype(np.float32)


def range_gate_map(grid: GridSpec, radar: RadarConfig, n_range: int) -> np.ndarray:
    """int64 (H, W) range gate of each cell centre, -1 beyond the last of ``n_range`` gates."""
    range_m, _ = cell_polar(grid, radar)
    gates = np.floor(range_m / radar.range_gate_m).astype(np.int64)
    return np.where(gates < n_range, gates, -1)


def _project(profiles: np.ndarray, gates: np.ndarray) -> np.ndarray:
    """(k, R) normalised profiles -> (k, H, W) cell values by range gate."""
    padded = np.concatenate([profiles, np.zeros((profiles.shape[0], 1), np.float32)], axis=1)
    return padded[:, gates]


def range_energy_frame(cube: np.ndarray, grid: GridSpec, radar: RadarConfig) -> np.ndarray:
    """float32 (H, W) range-energy baseline of one int16 cube (C, rx, R, D, 2)."""
    profile = normalise_profile(range_profile(cube)[None])
    gates = range_gate_map(grid, radar, profile.shape[-1])
    return _project(profile, gates)[0]


class _TaskSpec(NamedTuple):
    """What a baseline task computes: a ``constant`` float16 (H, W) frame for every
    frame (priors), the beamformer's ``plan``, or range-energy when both are None."""

    constant: np.ndarray | None = None
    plan: bf.BeamformPlan | None = None


def run_baseline(
    location: Any,
    res: str | float,
    method: str,
    out: str | Path,
    split: str = "val",
    overwrite: bool = False,
    *,
    storage_options: dict[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    chirps: str | Sequence[str] | None = None,
) -> Path:
    """Write the ``method`` baseline's predictions for ``split`` ("val", "train" or "all")
    of the dataset at ``location`` to the predictions store ``out``; returns ``out``.

    ``chirps`` (beamform only) selects the chirp labels to sum (:func:`parse_chirps`;
    default every chirp of the rig).  One task per sequence, run by ``workers`` local
    processes or the Dask cluster at ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``);
    tasks in other processes open the dataset at its location, so an opened dataset
    passed as ``location`` must be one :func:`~rdbev_data.store.open_dataset` can
    reopen there.  ``progress`` gets the number of frames written so far after each
    sequence.  Everything is checked (the rig's geometry included) before the store
    is created.
    """
    from ..parallel import make_executor

    if method not in BASELINES:
        raise EvalError(f"baseline {method!r} is not one of {BASELINES}")
    if chirps is not None and method != "beamform":
        raise EvalError(f"chirps {chirps!r} apply to the beamform baseline only, not {method!r}")
    res_key = parse_res(res)
    wanted = parse_split(split)
    ds = open_dataset_arg(location, storage_options)
    infos = ds.sequences(wanted)
    if not infos:
        raise EvalError(f"{ds.location}: the dataset has no sequences in split {split!r}")
    grid = label_grid(ds, res_key)
    radar = ds.rig.radar
    spec, params = _prepare(ds, res_key, grid, method, infos[0].id, chirps)
    producer = {"kind": "baseline", "name": method, "params": params}
    out_path = Path(out)
    executor = make_executor(min(workers, len(infos)), scheduler)
    try:
        # This process works on the opened dataset; others reopen it at its location.
        source = ds if executor.name == "serial" else _task_location(ds.location)
        options = getattr(ds, "storage_options", None) or storage_options or None
        with PredictionWriter(
            out_path, ds, grid, producer, overwrite=overwrite, split=split
        ) as writer:
            targets = [writer.target(info.id) for info in infos]
            tasks = [(source, options, t, radar, spec) for t in targets]
            done = 0
            for target, n_frames in zip(
                targets, executor.map(_baseline_sequence, tasks), strict=True
            ):
                writer.mark_written(target.seq_id)
                done += n_frames
                if progress is not None:
                    progress(done)
    finally:
        executor.close()
    return out_path


def _prepare(
    ds: Any,
    res_key: str,
    grid: GridSpec,
    method: str,
    first_seq: str,
    chirps: str | Sequence[str] | None,
) -> tuple[_TaskSpec, dict[str, Any]]:
    """The task spec and the producer params of ``method`` (priors counted here)."""
    radar = ds.rig.radar
    if method == "random-prior":
        pos_frac, cells, frames = train_pos_frac(ds, res_key)
        prior = np.float16(pos_frac)
        return _TaskSpec(constant=np.full(grid.shape, prior, np.float16)), {
            "pos_frac_train": pos_frac,
            "value": float(prior),
            "train_cells": cells,
            "train_frames": frames,
        }
    if method == "cell-prior":
        counted = train_cell_prior(ds, res_key, grid)
        return _TaskSpec(constant=counted.prior.astype(np.float16)), {
            "prior": "occupied / (free + occupied) per cell over the train split",
            "train_frames": counted.frames,
            "train_cells": int(counted.support.sum()),
            "cells_without_support": int(np.count_nonzero(counted.support == 0)),
            "without_support": "pos_frac_train",
            "pos_frac_train": counted.pos_frac,
        }
    if method == "range-energy":
        return _TaskSpec(), {
            "magnitude": "mean over chirp, rx, doppler of sqrt(re^2 + im^2)",
            "normalisation": "min-max per frame",
            "range_gate_m": radar.range_gate_m,
            "range_from": "radar",
        }
    index = parse_chirps(chirps, radar.chirp_labels)
    cube_shape = np.asarray(ds.sequence(first_seq).cubes(0, 1)).shape[1:]
    try:
        plan = bf.beamform_plan(grid, radar, cube_shape, index, AZIMUTH_OVERSAMPLE)
    except ConfigError as exc:
        raise ConfigError(f"{ds.location} (dataset record rig): {exc}") from None
    step = float(plan.azimuth_rad[1] - plan.azimuth_rad[0])
    return _TaskSpec(plan=plan), {
        "chirps": [radar.chirp_labels[i] for i in index],
        "power": "sum over the chirps and every Doppler bin of |a(theta)^H x|^2 (Bartlett)",
        "steering": "a_n = g_n exp(+j 2 pi d_n sin(theta) / lambda)",
        "rx_positions_m": list(radar.rx_positions_m),
        "carrier_hz": radar.carrier_hz,
        "rx_calibration": bool(radar.rx_gain or radar.rx_phase_deg),
        "azimuth_oversample": AZIMUTH_OVERSAMPLE,
        "n_azimuth": int(plan.azimuth_rad.size),
        "azimuth_step_deg": float(np.degrees(step)),
        "leakage_range_m": bf.LEAKAGE_RANGE_M,
        "leakage_gates": plan.n_leakage,
        "normalisation": "log10(P + 1e-6 max P), min-max per frame",
        "interpolation": "bilinear in range gate and azimuth",
        "range_from": "radar",
    }


def _baseline_sequence(
    source: Any,
    storage_options: dict[str, Any] | None,
    target: SequenceTarget,
    radar: RadarConfig,
    spec: _TaskSpec,
) -> int:
    """Write one sequence's baseline predictions (a task: it owns that sequence's group)."""
    if spec.constant is not None:
        frames = _constant_frames(target.n_frames, spec.constant)
    else:
        seq = open_dataset_arg(source, storage_options).sequence(target.seq_id)
        if spec.plan is not None:
            frames = _beamform_frames(seq, spec.plan)
        else:
            frames = _range_energy_frames(seq, target.grid, radar)
    return write_sequence_group(target, frames)


def _task_location(location: str) -> str:
    """``location`` as another process opens it: URLs as they are, local paths absolute."""
    return location if "://" in location else os.path.abspath(location)


def _constant_frames(n_frames: int, frame: np.ndarray) -> Iterator[np.ndarray]:
    for _ in range(n_frames):
        yield frame


def _range_energy_frames(seq: Any, grid: GridSpec, radar: RadarConfig) -> Iterator[np.ndarray]:
    gates: np.ndarray | None = None
    for start in range(0, seq.n_frames, CUBE_BLOCK_FRAMES):
        stop = min(start + CUBE_BLOCK_FRAMES, seq.n_frames)
        profiles = normalise_profile(range_profile(np.asarray(seq.cubes(start, stop))))
        if gates is None:
            gates = range_gate_map(grid, radar, profiles.shape[-1])
        yield from _project(profiles, gates).astype(np.float16)


def _beamform_frames(seq: Any, plan: bf.BeamformPlan) -> Iterator[np.ndarray]:
    for i in range(seq.n_frames):
        yield bf.beamform_frame(np.asarray(seq.cube(i)), plan).astype(np.float16)
