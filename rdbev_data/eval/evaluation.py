"""Evaluate a predictions store against a dataset's labels, streamed block by block."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import GridSpec, format_res
from ..errors import EvalError, LabelError
from ..split import SPLITS as DATASET_SPLITS
from ..store import CheckedArray
from .accumulate import EvalAccumulator
from .bands import PAPER_BANDS, Band
from .binning import binning_for
from .predictions import PROB, SEQUENCES, Predictions, method_name, open_predictions
from .result import EvalResult

__all__ = ["SPLITS", "evaluate", "open_dataset_arg", "parse_res", "parse_split"]

# the dataset's splits, and "all": every sequence (what every --split of the CLI takes)
SPLITS = (*DATASET_SPLITS, "all")
_GRID_FIELDS = ("res_m", "x_min_m", "x_max_m", "y_min_m", "y_max_m")
BLOCK_FRAMES = 64


def parse_res(res: str | float) -> str:
    """Canonical resolution key ("0.5") of ``res`` given in metres as text or number."""
    try:
        res_m = float(res)
    except (TypeError, ValueError):
        raise EvalError(f"resolution {res!r} is not a number of metres, like 0.5") from None
    if not 0 < res_m < 1000:
        raise EvalError(f"resolution {res!r} must be in (0, 1000) metres")
    return format_res(res_m)


def parse_split(split: str) -> str | None:
    """``split`` checked against :data:`SPLITS`; "all" -> None (every sequence)."""
    if split not in SPLITS:
        raise EvalError(f"split {split!r} is not one of {SPLITS}")
    return None if split == "all" else split


def open_dataset_arg(dataset: Any, storage_options: dict[str, Any] | None = None) -> Any:
    """``dataset`` itself, or the dataset opened at ``dataset`` when it is a path or URL."""
    if isinstance(dataset, str | Path):
        from ..store import open_dataset

        return open_dataset(dataset, storage_options=storage_options)
    return dataset


def evaluate(
    dataset: Any,
    predictions: Predictions | str | Path,
    res: str | float,
    split: str = "val",
    *,
    bands: Sequence[Band] = PAPER_BANDS,
    storage_options: dict[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
) -> EvalResult:
    """AP, IoU, threshold, UHR and band metrics of ``predictions`` on ``split``.

    ``dataset`` is an opened dataset or its location; ``predictions`` a store or its
    location; ``res`` the label resolution in metres; ``split`` "train", "val" or "all".
    Labels and predictions are read ``BLOCK_FRAMES`` frames at a time, so memory does
    not grow with the number of frames.  ``progress`` is called with the number of
    frames done after each block.  Definitions: :mod:`rdbev_data.eval.metrics`.
    """
    ds = open_dataset_arg(dataset, storage_options)
    preds = predictions
    if not isinstance(preds, Predictions):
        preds = open_predictions(preds, storage_options)
    res_key = parse_res(res)
    wanted = parse_split(split)
    _check_store(ds, preds, res_key)
    infos = ds.sequences(wanted)
    if not infos:
        raise EvalError(f"{ds.location}: the dataset has no sequences in split {split!r}")
    accumulator = EvalAccumulator.for_grid(
        preds.grid, ds.rig.radar, bands=bands, binning=binning_for(preds.dtype)
    )
    done = 0
    for info in infos:
        seq = ds.sequence(info.id)
        labels = _labels(seq, res_key, preds.grid)
        probs = _probs(preds, info.id, info.n_frames, preds.grid)
        for start in range(0, info.n_frames, BLOCK_FRAMES):
            stop = min(start + BLOCK_FRAMES, info.n_frames)
            accumulator.update(
                np.asarray(probs[start:stop]),
                np.asarray(labels[start:stop]),
                sequence=info.id,
                first_frame=start,
            )
            done += stop - start
            if progress is not None:
                progress(done)
    return accumulator.result(
        method=method_name(preds.producer),
        producer=preds.producer,
        dataset_id=preds.dataset_id,
        res=res_key,
        split=split,
        sequences=len(infos),
    )


def _check_store(ds: Any, preds: Predictions, res_key: str) -> None:
    if preds.res != res_key:
        raise EvalError(
            f"{preds.location}: predictions are for resolution {preds.res} m, not {res_key} m; "
            f"evaluate with --res {preds.res} or write predictions at {res_key} m"
        )
    dataset_id = ds.record.get("dataset_id")
    if preds.dataset_id != dataset_id:
        raise EvalError(
            f"{preds.location}: predictions were made for dataset {preds.dataset_id!r}, "
            f"but {ds.location} is dataset {dataset_id!r}"
        )
    available = list(ds.label_resolutions())
    if res_key not in available:
        raise LabelError(
            f"{ds.location}: no labels at {res_key} m (it has {available!r}); "
            f"build them with `rdbev labels {ds.location} --res {res_key}`"
        )


def _labels(seq: Any, res_key: str, grid: GridSpec) -> Any:
    try:
        labels = seq.labels(res_key)
    except LabelError as exc:
        raise LabelError(f"{exc}; build them with `rdbev labels DATASET --res {res_key}`") from None
    want = (seq.n_frames, *grid.shape)
    if tuple(labels.shape) != want:
        raise EvalError(
            f"sequence {seq.id!r}: labels at {res_key} m have shape {tuple(labels.shape)}, "
            f"but the predictions grid needs {want}"
        )
    label_grid = (seq.label_attrs(res_key) or {}).get("grid")
    if isinstance(label_grid, dict):
        pred_grid = grid.to_dict()
        for key in _GRID_FIELDS:
            if key in label_grid and float(label_grid[key]) != float(pred_grid[key]):
                raise EvalError(
                    f"sequence {seq.id!r}: predictions grid has {key} = {pred_grid[key]!r}, "
                    f"the labels grid {label_grid[key]!r}; predictions were made for another grid"
                )
    return labels


def _probs(preds: Predictions, seq_id: str, n_frames: int, grid: GridSpec) -> CheckedArray:
    if seq_id not in preds.sequence_ids():
        raise EvalError(
            f"{preds.location}: no predictions for sequence {seq_id!r} (frames 0..{n_frames - 1}); "
            f"the store was written for split {preds.split!r}: predict every sequence of the "
            "split you evaluate"
        )
    probs = preds.probs(seq_id)
    if str(probs.dtype) != preds.dtype:
        raise EvalError(
            f"{preds.location}: sequence {seq_id!r} predictions are {str(probs.dtype)!r}, "
            f"the store record says {preds.dtype!r}; rewrite the store"
        )
    if tuple(probs.shape) != (n_frames, *grid.shape):
        have = probs.shape[0] if probs.ndim else 0
        if have < n_frames:
            missing = f"frames {have}..{n_frames - 1} are missing"
        elif have > n_frames:
            missing = f"{have - n_frames} frames too many"
        else:
            missing = "another grid"
        raise EvalError(
            f"{preds.location}: sequence {seq_id!r} predictions have shape {tuple(probs.shape)}, "
            f"the dataset needs {(n_frames, *grid.shape)} ({missing})"
        )
    return CheckedArray(probs, preds.location, f"{SEQUENCES}/{seq_id}/{PROB}")
