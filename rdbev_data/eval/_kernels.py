"""Numba kernel of the streaming evaluator: score histograms per region and band.

The plain-numpy reference (np.bincount per mask) is in ``tests/eval``; the kernel must
match it exactly.  A loop is used instead of np.bincount because bincount allocates and
zeroes an output of n_bins per call, which for frame-sized pieces costs more than the
counting itself.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["BAD_NONE", "BAD_SCORE", "BAD_STATE", "ROW_NEG", "ROW_POS", "ROW_UNKNOWN", "accumulate"]

# Histogram rows: overall free (state 2), overall occupied (state 3), unknown (state 1),
# then for band b: 3 + 2 b (free) and 4 + 2 b (occupied).
ROW_NEG = 0
ROW_POS = 1
ROW_UNKNOWN = 2

BAD_NONE = 0
BAD_SCORE = 1
BAD_STATE = 2


@numba.njit(cache=True, nogil=True)
def accumulate(bits, states, cell_bands, shift, max_bin, neg_zero, hist, low_seen, mixed):  # type: ignore[no-untyped-def]
    """Add one block of frames to the histograms.

    bits: (k, n) uint16|uint32 raw score bit patterns; states: (k, n) uint8 label states;
    cell_bands: (n,) uint16 band membership bits per cell; hist: (3 + 2 n_bands, n_bins)
    int64; low_seen: (n_bins,) int64, -1 until a M_sup score lands in the bin, then the
    score's low (truncated) bits; mixed: (n_bins,) bool, set when a bin has seen two
    distinct M_sup scores.  Returns (flat index of the first bad cell, reason) or
    (-1, BAD_NONE); on a bad cell the histograms are left partially updated.
    """
    k, n = bits.shape
    low_mask = (np.int64(1) << shift) - 1
    for f in range(k):
        for c in range(n):
            raw = np.int64(bits[f, c])
            if raw == neg_zero:
                raw = 0
            b = raw >> shift
            if b > max_bin:
                return f * n + c, BAD_SCORE
            s = states[f, c]
            if s > 3:
                return f * n + c, BAD_STATE
            if s == 0:
                continue
            if s == 1:
                hist[ROW_UNKNOWN, b] += 1
                continue
            cls = np.int64(s) - 2
            hist[cls, b] += 1
            low = raw & low_mask
            seen = low_seen[b]
            if seen < 0:
                low_seen[b] = low
            elif seen != low:
                mixed[b] = True
            m = np.int64(cell_bands[c])
            row = 3 + cls
            while m:
                if m & 1:
                    hist[row, b] += 1
                m >>= 1
                row += 2
    return -1, BAD_NONE
