"""Plain-Python twins of the radar's numba kernels (``rdbev_data/radar/_crc.py``,
``_kernels.py``): the textbook CRC-16 and the copies the kernels must match exactly."""

from __future__ import annotations


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, bit by bit: the textbook definition."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def scatter_copy_reference(src, src_start, length, dst, dst_start) -> int:
    written = 0
    for s, n, d in zip(src_start.tolist(), length.tolist(), dst_start.tolist(), strict=True):
        n = min(n, dst.size - d)
        if d < 0 or n <= 0:
            continue
        dst[d : d + n] = src[s : s + n]
        written += n
    return written


def fill_ranges_reference(mask, start, length, value) -> None:
    for a, n in zip(start.tolist(), length.tolist(), strict=True):
        lo, hi = max(a, 0), min(a + n, mask.size)
        if hi > lo:
            mask[lo:hi] = value
