"""The evaluation metrics, each defined once, computed from score histograms.

Cells: the evaluation counts cells of every frame of the chosen split.  ``M_sup`` is the
set of cells with label state >= 2 (inside the radar HFOV and observed by the LiDAR);
positives are state 3 (occupied), negatives state 2 (free).  The unknown region is
state 1 (inside the HFOV, not observed).  State 0 (outside the HFOV) is never counted.

Scores are binned (:mod:`rdbev_data.eval.binning`) into ``pos[b]`` and ``neg[b]``, the
numbers of positive and negative M_sup cells whose score falls in bin b.  Bins are
visited from the highest score down; for the k-th non-empty bin (a distinct score, or a
group of tied scores) with lower edge t_k:

    TP_k = sum of pos over bins >= t_k,  FP_k = sum of neg over bins >= t_k,  P = TP_last

- **AP** (average precision, step-wise area under the PR curve, exactly scikit-learn's
  ``average_precision_score``; tied scores form one threshold)::

      AP = sum_k (R_k - R_{k-1}) P_k,  R_k = TP_k / P,  P_k = TP_k / (TP_k + FP_k),  R_0 = 0

  Undefined (None, null in JSON) when the cells hold no positive.
- **Threshold**: the lower edge t* of the bin maximising F1_k = 2 TP_k / (TP_k + FP_k + P)
  over all non-empty bins; the highest such score on a tie.  None when P = 0.  A cell is
  predicted occupied when ``prob >= t*``; the threshold is chosen once on the whole split
  and applied to every band.
- **IoU** of the occupied class at t*: IoU = TP / (TP + FP + FN) = TP* / (FP* + P), with
  TP*, FP* counted at t*.  None when the denominator is 0 (no positive and nothing
  predicted occupied) or t* is None.
- **UHR** (unknown-region hallucination rate) at t*: (unknown cells with prob >= t*) /
  (unknown cells).  None when there is no unknown cell or t* is None.
- **pos_frac** = P / |M_sup|; None for an empty region.

Bands use the same definitions restricted to their cells, with the global t*.

Exactness: with float16 scores every bin holds one distinct value and these equal the
metrics of the raw scores.  With float32 scores a bin may hold several distinct values
which the histogram ties; :func:`ap_error_bound` bounds the resulting AP error.
"""

from __future__ import annotations

import numpy as np

from .result import PRCurve

__all__ = [
    "ap_error_bound",
    "average_precision",
    "best_f1_bin",
    "fraction_at_or_above",
    "iou_at",
    "pos_frac",
    "pr_curve",
]


def _descending(pos: np.ndarray, neg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin indices of non-empty bins from the highest score down, TP_k, FP_k) as int64/float64."""
    idx = np.flatnonzero((pos + neg) > 0)[::-1]
    tps = np.cumsum(pos[idx], dtype=np.float64)
    fps = np.cumsum(neg[idx], dtype=np.float64)
    return idx, tps, fps


def average_precision(pos: np.ndarray, neg: np.ndarray) -> float | None:
    """AP = sum_k (R_k - R_{k-1}) P_k over non-empty bins (see the module docstring)."""
    _, tps, fps = _descending(pos, neg)
    if tps.size == 0 or tps[-1] == 0:
        return None
    delta_tp = np.diff(tps, prepend=0.0)
    precision = tps / (tps + fps)
    return float(np.sum(delta_tp * precision) / tps[-1])


def ap_error_bound(pos: np.ndarray, neg: np.ndarray, mixed: np.ndarray) -> float:
    """Upper bound on |AP(raw scores) - AP(binned scores)|.

    In a bin with tp positives and fp negatives below T0 positives and N0 cells of
    higher bins, any order of the raw scores gives each positive a precision in
    [(T0 + 1) / (N0 + fp + 1), (T0 + tp) / (N0 + tp)], and the tied value lies in the
    same interval; so the bin changes AP by at most tp / P times that width.  Bins whose
    scores were all identical (``mixed`` false) are exact and add nothing.
    """
    idx, tps, fps = _descending(pos, neg)
    if tps.size == 0 or tps[-1] == 0:
        return 0.0
    tp_b = pos[idx].astype(np.float64)
    fp_b = neg[idx].astype(np.float64)
    t0 = tps - tp_b
    n0 = tps + fps - tp_b - fp_b
    use = mixed[idx] & (tp_b > 0)
    hi = (t0 + tp_b) / np.maximum(n0 + tp_b, 1.0)
    lo = (t0 + 1.0) / (n0 + fp_b + 1.0)
    return float(np.sum(np.where(use, tp_b * (hi - lo), 0.0)) / tps[-1])


def best_f1_bin(pos: np.ndarray, neg: np.ndarray) -> int | None:
    """Bin index b* maximising F1_k = 2 TP_k / (TP_k + FP_k + P); highest score on a tie."""
    idx, tps, fps = _descending(pos, neg)
    if tps.size == 0 or tps[-1] == 0:
        return None
    f1 = 2.0 * tps / (tps + fps + tps[-1])
    return int(idx[int(np.argmax(f1))])


def iou_at(pos: np.ndarray, neg: np.ndarray, bin_index: int | None) -> float | None:
    """IoU = TP / (FP + P) with TP, FP the cells in bins >= ``bin_index``."""
    if bin_index is None:
        return None
    tp = float(pos[bin_index:].sum())
    fp = float(neg[bin_index:].sum())
    denom = fp + float(pos.sum())
    return tp / denom if denom > 0 else None


def fraction_at_or_above(hist: np.ndarray, bin_index: int | None) -> float | None:
    """Share of the cells counted in ``hist`` that lie in bins >= ``bin_index`` (UHR)."""
    total = float(hist.sum())
    if bin_index is None or total == 0:
        return None
    return float(hist[bin_index:].sum()) / total


def pos_frac(pos: np.ndarray, neg: np.ndarray) -> float | None:
    """P / |M_sup|."""
    cells = float(pos.sum() + neg.sum())
    return float(pos.sum()) / cells if cells > 0 else None


def pr_curve(
    pos: np.ndarray, neg: np.ndarray, thresholds: np.ndarray, max_points: int = 256
) -> PRCurve | None:
    """PR points (recall increasing) at each non-empty bin, at most ``max_points`` of them.

    Downsampling keeps the first and last points and, for evenly spaced recall levels,
    the first point reaching each level, so a plot keeps the curve's shape.
    """
    idx, tps, fps = _descending(pos, neg)
    if tps.size == 0 or tps[-1] == 0:
        return None
    recall = tps / tps[-1]
    precision = tps / (tps + fps)
    if recall.size > max_points:
        levels = np.linspace(0.0, 1.0, max(max_points - 2, 1))
        keep = np.searchsorted(recall, levels, side="left").clip(max=recall.size - 1)
        keep = np.unique(np.concatenate([[0, recall.size - 1], keep]))
    else:
        keep = np.arange(recall.size)
    return PRCurve(
        recall=recall[keep],
        precision=precision[keep],
        threshold=thresholds[idx[keep]],
    )
