"""Score binning: how probabilities become histogram bins for the streaming metrics.

For a non-negative IEEE float the bit pattern, read as an unsigned integer, is
monotonic in the value, so the bit pattern (or its top bits) is an order-preserving
bin index and ``prob >= threshold(b)`` holds exactly when ``bin(prob) >= b``.

- ``float16`` (the predictions store default): the bin is the whole 16-bit pattern.
  [0, 1] holds 15361 float16 values (0x0000..0x3C00), one bin each, so every distinct
  score has its own bin and the metrics are exactly those of the sorted scores.
- ``float32`` (float64 inputs are cast to float32 first): the bin is the pattern
  shifted right by 11 bits, i.e. the value truncated to 12 mantissa bits: 520193 bins
  over [0, 1], each spanning a relative width of at most 2**-12 (about 2.4e-4) of its
  lower edge, at every magnitude down to the smallest float32.  Distinct scores inside
  one bin are treated as tied; the AP error this can cause is bounded by
  :func:`rdbev_data.eval.metrics.ap_error_bound`, which the evaluator reports
  (``ap_error_bound``, 0 when every bin held one distinct score).  On logistic scores
  of realistic shape the observed error is about 1e-5.

-0.0 counts as 0.0.  Any other pattern beyond that of 1.0 (negative, > 1, inf, NaN) is
invalid input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import EvalError

__all__ = ["FLOAT16", "FLOAT32", "ScoreBinning", "binning_for"]


@dataclass(frozen=True)
class ScoreBinning:
    """One binning scheme; ``bits_dtype`` is the unsigned view of ``dtype``."""

    name: str
    dtype: np.dtype
    bits_dtype: np.dtype
    shift: int
    one_bits: int
    neg_zero_bits: int

    @property
    def n_bins(self) -> int:
        return (self.one_bits >> self.shift) + 1

    @property
    def max_bin(self) -> int:
        return self.n_bins - 1

    def raw_bits(self, probs: np.ndarray) -> np.ndarray:
        """The unsigned bit patterns of ``probs`` cast to ``dtype`` (C-contiguous)."""
        values = np.ascontiguousarray(probs, dtype=self.dtype)
        return values.view(self.bits_dtype)

    def bins_of(self, probs: np.ndarray) -> np.ndarray:
        """int64 bin index of each value (plain numpy; -0.0 -> 0, invalid -> > max_bin)."""
        bits = self.raw_bits(probs).astype(np.int64)
        bits[bits == self.neg_zero_bits] = 0
        return bits >> self.shift

    def threshold_of(self, bin_index: int) -> float:
        """The smallest score in bin ``bin_index``: ``prob >= threshold_of(b)`` iff bin >= b."""
        if not 0 <= bin_index <= self.max_bin:
            raise EvalError(f"bin {bin_index!r} outside 0..{self.max_bin}")
        bits = np.array([bin_index << self.shift], dtype=self.bits_dtype)
        return float(bits.view(self.dtype)[0])

    def thresholds(self) -> np.ndarray:
        """float64 (n_bins,) lower edge of every bin."""
        bits = (np.arange(self.n_bins, dtype=np.int64) << self.shift).astype(self.bits_dtype)
        return bits.view(self.dtype).astype(np.float64)


FLOAT16 = ScoreBinning(
    name="float16-exact",
    dtype=np.dtype(np.float16),
    bits_dtype=np.dtype(np.uint16),
    shift=0,
    one_bits=0x3C00,
    neg_zero_bits=0x8000,
)
FLOAT32 = ScoreBinning(
    name="float32-mantissa12",
    dtype=np.dtype(np.float32),
    bits_dtype=np.dtype(np.uint32),
    shift=11,
    one_bits=0x3F800000,
    neg_zero_bits=0x80000000,
)


def binning_for(dtype: np.dtype | type | str) -> ScoreBinning:
    """The scheme for predictions of ``dtype``: float16 exact, float32/float64 truncated."""
    kind = np.dtype(dtype)
    if kind == np.float16:
        return FLOAT16
    if kind in (np.float32, np.float64):
        return FLOAT32
    raise EvalError(f"predictions must be float16, float32 or float64, got dtype {str(kind)!r}")
