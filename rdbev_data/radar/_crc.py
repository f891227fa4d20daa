"""CRC-16/CCITT-FALSE of SMS transport headers.

Poly 0x1021, init 0xFFFF, no reflection, xor-out 0 (check value of ``b"123456789"``:
0x29B1).  :func:`crc16_ccitt_false` does one buffer in plain Python (one datagram,
content detection, the encoder); :func:`crc16_batch` does the headers of a whole
datagram batch in one numba kernel.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["CRC16_TABLE", "crc16_batch", "crc16_ccitt_false"]

_POLY = 0x1021
_INIT = 0xFFFF


def _make_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint16)
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
        table[byte] = crc
    return table


CRC16_TABLE: np.ndarray = _make_table()
_TABLE_LIST: list[int] = [int(v) for v in CRC16_TABLE]


def crc16_ccitt_false(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (table driven, plain Python)."""
    crc = _INIT
    table = _TABLE_LIST
    for byte in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


@numba.njit(cache=True, nogil=True)
def _crc16_batch_kernel(
    data: np.ndarray, starts: np.ndarray, nbytes: np.ndarray, table: np.ndarray
) -> np.ndarray:
    n = starts.shape[0]
    out = np.empty(n, dtype=np.uint16)
    for i in range(n):
        crc = np.int64(0xFFFF)
        s = starts[i]
        for j in range(s, s + nbytes[i]):
            crc = ((crc << 8) & 0xFFFF) ^ np.int64(table[((crc >> 8) ^ np.int64(data[j])) & 0xFF])
        out[i] = crc
    return out


def crc16_batch(data: np.ndarray, starts: np.ndarray, nbytes: np.ndarray) -> np.ndarray:
    """CRC of ``data[starts[i]:starts[i] + nbytes[i]]`` for every i: uint16 (n,).

    ``data`` uint8 (m,); ``starts``, ``nbytes`` int64 (n,), every range inside ``data``
    (``nbytes[i] == 0`` gives 0xFFFF).
    """
    return _crc16_batch_kernel(
        np.ascontiguousarray(data, dtype=np.uint8),
        np.ascontiguousarray(starts, dtype=np.int64),
        np.ascontiguousarray(nbytes, dtype=np.int64),
        CRC16_TABLE,
    )
