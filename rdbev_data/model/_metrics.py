"""Streaming average precision for validation during training (numpy only).

AP is the evaluator's (:func:`rdbev_data.eval.metrics.average_precision`): the step-wise
area under the precision-recall curve, as scikit-learn's ``average_precision_score``,
``AP = sum_n (R_n - R_{n-1}) P_n`` over the distinct scores in decreasing order.  Scores
are rounded to float16 (as the predictions store keeps them) and counted per float16
value, so the result is exact for those rounded scores, equals what ``rdbev eval`` gives
for the stored predictions, and memory stays at two arrays of 65,536 counts for any
number of frames.
"""

from __future__ import annotations

import numpy as np

__all__ = ["StreamingAP"]

_N_BINS = 1 << 16


class StreamingAP:
    """Accumulate (score, target) pairs over the cells of a mask; ``compute()`` gives AP.

    Scores must lie in [0, 1] (probabilities); for non-negative float16 values the uint16
    bit pattern is ordered like the value, so it serves as the bin index.
    """

    def __init__(self) -> None:
        self.pos = np.zeros(_N_BINS, dtype=np.int64)
        self.neg = np.zeros(_N_BINS, dtype=np.int64)

    def update(self, probs: np.ndarray, target: np.ndarray, mask: np.ndarray) -> None:
        """``probs`` float in [0, 1], ``target`` bool/0-1, ``mask`` bool; one shape."""
        m = np.asarray(mask, dtype=bool)
        bits = np.asarray(probs, dtype=np.float16)[m].view(np.uint16)
        t = np.asarray(target, dtype=bool)[m]
        self.pos += np.bincount(bits[t], minlength=_N_BINS)
        self.neg += np.bincount(bits[~t], minlength=_N_BINS)

    @property
    def n_cells(self) -> int:
        return int(self.pos.sum() + self.neg.sum())

    def compute(self) -> float | None:
        """AP over everything seen; None when no positive cell was seen."""
        from ..eval.metrics import average_precision

        return average_precision(self.pos, self.neg)
