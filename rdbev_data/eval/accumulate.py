"""Streaming accumulation of score histograms over frames; memory independent of frames.

Memory is (3 + 2 n_bands) x n_bins int64 counters: 1.6 MB for float16 scores and the
five paper bands, 54 MB for float32 scores.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import __version__
from ..config import GridSpec, RadarConfig
from ..errors import EvalError
from . import metrics
from ._kernels import BAD_SCORE, ROW_NEG, ROW_POS, ROW_UNKNOWN, accumulate
from .bands import BANDS_VERSION, PAPER_BANDS, Band, band_bits, cell_polar
from .binning import FLOAT16, FLOAT32, ScoreBinning
from .result import BandResult, EvalResult

__all__ = ["EvalAccumulator"]


class EvalAccumulator:
    """Histograms of scores per region (free, occupied, unknown) and per band.

    ``shape`` is the grid (H, W); ``cell_bands`` a uint16 (H, W) membership mask
    (:func:`~rdbev_data.eval.bands.band_bits`) for ``bands``.  Feed frames with
    :meth:`update`, then read :meth:`result`.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        *,
        bands: Sequence[Band] = (),
        cell_bands: np.ndarray | None = None,
        binning: ScoreBinning = FLOAT16,
    ) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self.bands = tuple(bands)
        if cell_bands is None:
            if self.bands:
                raise EvalError("bands given without cell_bands; use EvalAccumulator.for_grid")
            cell_bands = np.zeros(self.shape, dtype=np.uint16)
        if cell_bands.shape != self.shape:
            raise EvalError(f"cell_bands shape {cell_bands.shape} != grid shape {self.shape}")
        self._cell_bands = np.ascontiguousarray(cell_bands, dtype=np.uint16).reshape(-1)
        self.binning = binning
        n_rows = 3 + 2 * len(self.bands)
        self.hist = np.zeros((n_rows, binning.n_bins), dtype=np.int64)
        self._low_seen = np.full(binning.n_bins, -1, dtype=np.int64)
        self.mixed = np.zeros(binning.n_bins, dtype=np.bool_)
        self.frames = 0

    @classmethod
    def for_grid(
        cls,
        grid: GridSpec,
        radar: RadarConfig,
        *,
        bands: Sequence[Band] = PAPER_BANDS,
        binning: ScoreBinning = FLOAT16,
    ) -> EvalAccumulator:
        """An accumulator with ``bands`` measured from ``radar`` on ``grid``."""
        range_m, azimuth_deg = cell_polar(grid, radar)
        return cls(
            grid.shape,
            bands=bands,
            cell_bands=band_bits(range_m, azimuth_deg, bands),
            binning=binning,
        )

    def update(
        self,
        probs: np.ndarray,
        states: np.ndarray,
        *,
        sequence: str | None = None,
        first_frame: int = 0,
    ) -> None:
        """Add frames: ``probs`` float (H, W) or (k, H, W) in [0, 1], ``states`` uint8 alike.

        ``sequence`` and ``first_frame`` only name the position in error messages.
        """
        probs = np.asarray(probs)
        states = np.asarray(states)
        where = f"sequence {sequence!r}" if sequence is not None else "input"
        if probs.ndim == 2:
            probs = probs[None]
        if states.ndim == 2:
            states = states[None]
        if probs.shape[1:] != self.shape or states.shape != probs.shape:
            raise EvalError(
                f"{where} frames {first_frame}..: predictions of shape {probs.shape[1:]} and "
                f"labels of shape {states.shape[1:]} do not match the grid {self.shape}"
            )
        self._check_dtypes(probs, states, where, first_frame)
        k = probs.shape[0]
        bits = self.binning.raw_bits(probs).reshape(k, -1)
        flat_states = np.ascontiguousarray(states, dtype=np.uint8).reshape(k, -1)
        bad, reason = accumulate(
            bits,
            flat_states,
            self._cell_bands,
            self.binning.shift,
            self.binning.max_bin,
            self.binning.neg_zero_bits,
            self.hist,
            self._low_seen,
            self.mixed,
        )
        if bad >= 0:
            self._raise_bad(int(bad), int(reason), probs, states, where, first_frame)
        self.frames += k

    def _check_dtypes(
        self, probs: np.ndarray, states: np.ndarray, where: str, first_frame: int
    ) -> None:
        if probs.dtype.kind != "f":
            raise EvalError(f"{where}: predictions must be float, got dtype {str(probs.dtype)!r}")
        if self.binning is FLOAT16 and probs.dtype != np.float16:
            raise EvalError(
                f"{where}: float16 binning got {str(probs.dtype)!r} predictions; rounding them "
                "to float16 would move scores across the threshold: use binning_for(dtype)"
            )
        if self.binning is FLOAT32 and probs.dtype.itemsize > 8:
            raise EvalError(f"{where}: dtype {str(probs.dtype)!r} is not supported")
        if states.dtype.kind not in "ui":
            raise EvalError(f"{where}: label states must be integers, got {str(states.dtype)!r}")
        if states.dtype != np.uint8 and states.size and (states.min() < 0 or states.max() > 3):
            # Checked before the cast to uint8, which would wrap 256 to 0.
            f, row, col = (int(v) for v in np.argwhere((states < 0) | (states > 3))[0])
            raise EvalError(
                f"{where} frame {first_frame + f} cell (row {row}, col {col}): label state "
                f"{states[f, row, col].item()!r} is not one of 0, 1, 2, 3"
            )

    def _raise_bad(
        self,
        flat: int,
        reason: int,
        probs: np.ndarray,
        states: np.ndarray,
        where: str,
        first_frame: int,
    ) -> None:
        # The kernel stopped half way through the block: this accumulator is now unusable.
        self.hist[:] = -1
        n_cells = self.shape[0] * self.shape[1]
        f, cell = divmod(flat, n_cells)
        row, col = divmod(cell, self.shape[1])
        pos = f"{where} frame {first_frame + f} cell (row {row}, col {col})"
        if reason == BAD_SCORE:
            value = probs[f, row, col].item()
            raise EvalError(f"{pos}: prediction {value!r} is not a probability in [0, 1]")
        value = states[f, row, col].item()
        raise EvalError(f"{pos}: label state {value!r} is not one of 0, 1, 2, 3")

    def result(
        self,
        *,
        method: str = "",
        producer: dict[str, Any] | None = None,
        dataset_id: str | None = None,
        res: str = "",
        split: str = "",
        sequences: int = 0,
        curve_points: int = 256,
    ) -> EvalResult:
        """The metrics of everything fed so far (definitions in :mod:`.metrics`)."""
        if self.hist[0, 0] < 0:
            raise EvalError("this accumulator saw bad input and cannot give a result")
        neg, pos, unknown = self.hist[ROW_NEG], self.hist[ROW_POS], self.hist[ROW_UNKNOWN]
        best = metrics.best_f1_bin(pos, neg)
        thresholds = self.binning.thresholds()
        bands = tuple(
            self._band_result(b, best, thresholds, curve_points) for b in range(len(self.bands))
        )
        return EvalResult(
            method=method,
            producer=dict(producer or {}),
            dataset_id=dataset_id,
            res=res,
            split=split,
            ap=metrics.average_precision(pos, neg),
            iou=metrics.iou_at(pos, neg, best),
            threshold=None if best is None else self.binning.threshold_of(best),
            uhr=metrics.fraction_at_or_above(unknown, best),
            pos_frac=metrics.pos_frac(pos, neg),
            cells=int(pos.sum() + neg.sum()),
            positives=int(pos.sum()),
            unknown_cells=int(unknown.sum()),
            frames=self.frames,
            sequences=sequences,
            ap_error_bound=metrics.ap_error_bound(pos, neg, self.mixed),
            constant_scores=int(np.count_nonzero(pos + neg)) == 1,
            score_binning=self.binning.name,
            bands=bands,
            curve=metrics.pr_curve(pos, neg, thresholds, curve_points),
            toolkit_version=__version__,
        )

    def _band_result(
        self, b: int, best: int | None, thresholds: np.ndarray, curve_points: int
    ) -> BandResult:
        band = self.bands[b]
        neg, pos = self.hist[3 + 2 * b], self.hist[4 + 2 * b]
        return BandResult(
            name=band.name,
            label=band.label,
            ap=metrics.average_precision(pos, neg),
            iou=metrics.iou_at(pos, neg, best),
            pos_frac=metrics.pos_frac(pos, neg),
            cells=int(pos.sum() + neg.sum()),
            positives=int(pos.sum()),
            ap_error_bound=metrics.ap_error_bound(pos, neg, self.mixed),
            definition={**band.to_dict(), "bands_version": BANDS_VERSION},
            curve=metrics.pr_curve(pos, neg, thresholds, curve_points),
        )
