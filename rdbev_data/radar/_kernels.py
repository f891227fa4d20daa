"""Numba kernels of the assembler: small pure functions over arrays.

Each has a plain-numpy reference in ``tests/radar`` that it must match exactly.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["fill_ranges", "scatter_copy"]


@numba.njit(cache=True, nogil=True)
def scatter_copy(
    src: np.ndarray,
    src_start: np.ndarray,
    length: np.ndarray,
    dst: np.ndarray,
    dst_start: np.ndarray,
) -> int:
    """``dst[dst_start[i]:][:length[i]] = src[src_start[i]:][:length[i]]`` for every i,
    clipped to the end of ``dst`` (bytes past it are ignored).  Returns bytes written.

    ``src``, ``dst`` uint8 (m,), (v,); the index arrays int64 (n,), ranges inside ``src``.
    """
    written = 0
    limit = dst.shape[0]
    for i in range(src_start.shape[0]):
        d = dst_start[i]
        n = min(length[i], limit - d)
        if d < 0 or n <= 0:
            continue
        s = src_start[i]
        dst[d : d + n] = src[s : s + n]
        written += n
    return written


@numba.njit(cache=True, nogil=True)
def fill_ranges(mask: np.ndarray, start: np.ndarray, length: np.ndarray, value: np.uint8) -> None:
    """``mask[start[i]:start[i] + length[i]] = value`` for every i, clipped to ``mask``."""
    limit = mask.shape[0]
    for i in range(start.shape[0]):
        a = max(start[i], 0)
        b = min(start[i] + length[i], limit)
        if b > a:
            mask[a:b] = value
