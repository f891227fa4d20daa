"""Typed results of an evaluation; ``to_dict()`` gives the JSON form (None -> null)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["METRICS_VERSION", "BandResult", "EvalResult", "PRCurve"]

# Version of the metric definitions and band layout; bump it (and say why in CHANGELOG)
# when a number the evaluator reports would change for the same input.
METRICS_VERSION = "1.0"


@dataclass(frozen=True)
class PRCurve:
    """Precision-recall points, recall increasing; float64 arrays of equal length.

    ``threshold[i]`` is the score whose ``prob >= threshold`` rule gives point i.
    """

    recall: np.ndarray
    precision: np.ndarray
    threshold: np.ndarray

    def to_dict(self) -> dict[str, list[float]]:
        return {
            "recall": [float(v) for v in self.recall],
            "precision": [float(v) for v in self.precision],
            "threshold": [float(v) for v in self.threshold],
        }


@dataclass(frozen=True)
class BandResult:
    """Metrics inside one band (see :mod:`rdbev_data.eval.metrics`); IoU at the global
    threshold.  ``cells`` / ``positives`` count the band's M_sup cells."""

    name: str
    label: str
    ap: float | None
    iou: float | None
    pos_frac: float | None
    cells: int
    positives: int
    ap_error_bound: float
    definition: dict[str, Any]
    curve: PRCurve | None = None

    def to_dict(self, include_curves: bool = False) -> dict[str, Any]:
        return _as_dict(self, _BAND_KEYS, include_curves)


@dataclass(frozen=True)
class EvalResult:
    """The whole evaluation of one predictions store on one split.

    ``constant_scores`` is true when every M_sup cell got the same score bin (e.g. the
    random prior): the F1 threshold then selects all cells, so the paper's tables show
    IoU and UHR as "-"; the numbers are still given here.
    """

    method: str
    producer: dict[str, Any]
    dataset_id: str | None
    res: str
    split: str
    ap: float | None
    iou: float | None
    threshold: float | None
    uhr: float | None
    pos_frac: float | None
    cells: int
    positives: int
    unknown_cells: int
    frames: int
    sequences: int
    ap_error_bound: float
    constant_scores: bool
    score_binning: str
    bands: tuple[BandResult, ...] = ()
    curve: PRCurve | None = None
    metrics_version: str = METRICS_VERSION
    toolkit_version: str = field(default="")

    def band(self, name: str) -> BandResult:
        for band in self.bands:
            if band.name == name:
                return band
        raise KeyError(f"no band {name!r}; bands: {[b.name for b in self.bands]}")

    def to_dict(self, include_curves: bool = False) -> dict[str, Any]:
        out = _as_dict(self, _RESULT_KEYS, include_curves)
        out["bands"] = {b.name: b.to_dict(include_curves) for b in self.bands}
        return out


# The JSON keys of each result, in the order they are written ("bands" holds a dict of
# band name -> BandResult.to_dict()).
_BAND_KEYS = (
    "label",
    "ap",
    "iou",
    "pos_frac",
    "cells",
    "positives",
    "ap_error_bound",
    "definition",
)
_RESULT_KEYS = (
    "method",
    "ap",
    "iou",
    "threshold",
    "uhr",
    "pos_frac",
    "cells",
    "positives",
    "unknown_cells",
    "frames",
    "sequences",
    "bands",
    "ap_error_bound",
    "constant_scores",
    "score_binning",
    "split",
    "res",
    "dataset_id",
    "producer",
    "metrics_version",
    "toolkit_version",
)


def _as_dict(
    result: BandResult | EvalResult, keys: tuple[str, ...], include_curves: bool
) -> dict[str, Any]:
    out: dict[str, Any] = {key: getattr(result, key) for key in keys}
    if include_curves:
        out["curve"] = result.curve.to_dict() if result.curve is not None else None
    return out
