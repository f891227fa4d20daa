"""Numba kernels of the assembler: small pure functions over arrays.

Each has a plain-numpy reference in ``tests/radar`` that it must match exactly.
"""

from __future__ import annotations

import sys

import numba
import numpy as np

__all__ = ["decode_pieces", "fill_ranges", "next_wire_row", "scatter_copy", "wire_position"]

_HOST_LITTLE = sys.byteorder == "little"
# uint32 constants keep the word arithmetic in 32 bits (int literals widen it to 64)
_U8, _U24 = np.uint32(8), np.uint32(24)
_M1, _M2 = np.uint32(0xFF00), np.uint32(0xFF0000)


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
    (int16 (n_elements, 2): real, imag, C-contiguous).  ``real_offset`` /
    ``imag_offset``: byte offsets of the two int16 (0 and 2, in either order) inside
    an element.

    An output element (two int16, each its two bytes in the host's order) is a fixed
    permutation of its 4 wire bytes, so each element is one 32-bit word moved with
    shifts, along runs of the innermost wire axis: about 4x faster than assembling
    the int16 values byte by byte, as the compiler vectorises the contiguous runs.
    """
    n_total = out.shape[0]
    n3, s3 = dims[3], out_strides[3]
    hi = 0 if big_endian else 1  # wire byte of an int16's high byte
    lo = 1 - hi
    if _HOST_LITTLE:  # output bytes: real low, real high, imag low, imag high
        b0, b1, b2, b3 = real_offset + lo, real_offset + hi, imag_offset + lo, imag_offset + hi
    else:  # output bytes: real high, real low, imag high, imag low
        b0, b1, b2, b3 = real_offset + hi, real_offset + lo, imag_offset + hi, imag_offset + lo
    # bit position of byte k of a word in host order
    p0, p1, p2, p3 = _bit(0), _bit(1), _bit(2), _bit(3)
    t0, t1, t2, t3 = _bit(b0), _bit(b1), _bit(b2), _bit(b3)
    swap = t0 == p3 and t1 == p2 and t2 == p1 and t3 == p0  # a byte swap of the word
    words = out.reshape(-1).view(np.uint32)
    for i in range(src_start.shape[0]):
        e = dst_start[i] // 4
        count = min(length[i] // 4, n_total - e)
        if count <= 0:
            continue
        c1, c2, c3, o = wire_position(e, dims, out_strides)
        p = src_start[i]
        while count > 0:
            run = min(count, n3 - c3)
            wire = src[p : p + 4 * run].view(np.uint32)  # unaligned loads are fine
            if s3 == 1 and swap:  # the radar's own layout on a little-endian host
                for k in range(run):
                    x = wire[k]
                    words[o + k] = (
                        (x >> _U24) | ((x >> _U8) & _M1) | ((x << _U8) & _M2) | (x << _U24)
                    )
            else:
                for k in range(run):
                    x = wire[k]
                    words[o + k * s3] = (
                        (((x >> t0) & 0xFF) << p0)
                        | (((x >> t1) & 0xFF) << p1)
                        | (((x >> t2) & 0xFF) << p2)
                        | (((x >> t3) & 0xFF) << p3)
                    )
            p += 4 * run
            o += run * s3
            count -= run
            c3 += run
            if c3 == n3:
                c1, c2, c3, o = next_wire_row(c1, c2, o, dims, out_strides)


@numba.njit(cache=True, nogil=True, inline="always")
def wire_position(e: int, dims: np.ndarray, out_strides: np.ndarray) -> tuple[int, int, int, int]:
    """Wire element ``e`` of a dense layout: its coordinates ``(c1, c2, c3)`` in the
    mixed radix ``dims`` (the outermost, ``c0``, needs no counter) and the output element
    ``o = sum(coord * out_strides)`` it lands at (see :func:`decode_pieces`)."""
    n1, n2, n3 = dims[1], dims[2], dims[3]
    c3 = e % n3
    t = e // n3
    c2 = t % n2
    t = t // n2
    c1 = t % n1
    c0 = t // n1
    o = c0 * out_strides[0] + c1 * out_strides[1] + c2 * out_strides[2] + c3 * out_strides[3]
    return c1, c2, c3, o


@numba.njit(cache=True, nogil=True, inline="always")
def next_wire_row(
    c1: int, c2: int, o: int, dims: np.ndarray, out_strides: np.ndarray
) -> tuple[int, int, int, int]:
    """:func:`wire_position` of the element after the last of an innermost row: from
    the row's ``c1, c2`` and the output element ``o`` one stride past its end, the next
    ``(c1, c2, c3 = 0, o)``, carrying into the outer counters."""
    n1, n2, n3 = dims[1], dims[2], dims[3]
    s0, s1, s2, s3 = out_strides[0], out_strides[1], out_strides[2], out_strides[3]
    o += s2 - n3 * s3
    c2 += 1
    if c2 == n2:
        c2 = 0
        o += s1 - n2 * s2
        c1 += 1
        if c1 == n1:
            c1 = 0
            o += s0 - n1 * s1
    return c1, c2, 0, o


@numba.njit(cache=True, nogil=True, inline="always")
def _bit(k: int) -> np.uint32:
    """Bit position of byte ``k`` (0..3) of a 32-bit word in the host's byte order."""
    return np.uint32(8 * k if _HOST_LITTLE else 24 - 8 * k)
