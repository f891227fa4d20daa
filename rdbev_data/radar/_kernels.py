"""Numba kernels of the assembler: small pure functions over arrays.

Each has a plain-numpy reference in ``tests/radar`` that it must match exactly.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["decode_pieces", "fill_ranges", "scatter_copy"]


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


@numba.njit(cache=True, nogil=True)
def decode_pieces(
    src: np.ndarray,
    src_start: np.ndarray,
    length: np.ndarray,
    dst_start: np.ndarray,
    out: np.ndarray,
    dims: np.ndarray,
    out_strides: np.ndarray,
    real_offset: int,
    imag_offset: int,
    big_endian: bool,
) -> None:
    """Decode pieces of wire bytes straight into the cube, without a frame buffer.

    Piece i holds wire bytes ``[dst_start[i], dst_start[i] + length[i])`` at
    ``src[src_start[i]:]``; every ``dst_start`` is a multiple of 4 and every piece
    holds whole 4-byte elements (bytes past the volume are ignored).  Wire element e
    of a dense layout has coordinates e in the mixed radix ``dims`` (wire axis order,
    outermost first); it lands at element ``sum(coord * out_strides)`` of ``out``
    (int16 (n_elements, 2): real, imag).  ``real_offset`` / ``imag_offset``: byte
    offsets of the two int16 inside an element.
    """
    n_total = out.shape[0]
    n1, n2, n3 = dims[1], dims[2], dims[3]
    s0, s1, s2, s3 = out_strides[0], out_strides[1], out_strides[2], out_strides[3]
    for i in range(src_start.shape[0]):
        e = dst_start[i] // 4
        count = min(length[i] // 4, n_total - e)
        if count <= 0:
            continue
        c3 = e % n3
        t = e // n3
        c2 = t % n2
        t = t // n2
        c1 = t % n1
        c0 = t // n1
        o = c0 * s0 + c1 * s1 + c2 * s2 + c3 * s3
        p = src_start[i]
        for _ in range(count):
            a = p + real_offset
            b = p + imag_offset
            if big_endian:
                vr = (np.int32(src[a]) << 8) | np.int32(src[a + 1])
                vi = (np.int32(src[b]) << 8) | np.int32(src[b + 1])
            else:
                vr = (np.int32(src[a + 1]) << 8) | np.int32(src[a])
                vi = (np.int32(src[b + 1]) << 8) | np.int32(src[b])
            out[o, 0] = vr - ((vr & 0x8000) << 1)
            out[o, 1] = vi - ((vi & 0x8000) << 1)
            p += 4
            c3 += 1
            o += s3
            if c3 == n3:
                c3 = 0
                o += s2 - n3 * s3
                c2 += 1
                if c2 == n2:
                    c2 = 0
                    o += s1 - n2 * s2
                    c1 += 1
                    if c1 == n1:  # the outermost axis needs no counter
                        c1 = 0
                        o += s0 - n1 * s1
