"""Whole-shard writes of local sharded arrays without zarr-python's per-call machinery.

Writing one shard of 64 label frames (2.4 MB of states) through zarr-python 3.1 cost
about 4.5x the zstd compression and crc32c of its chunks (0.93 against 0.20 ms per
frame, measured on the 2-core build machine at load 12): most of ``rdbev labels``'
time besides reading points and labelling.  For integer arrays laid out as this
package writes them (``_direct.shard_layout``) with zstd chunks, :class:`ShardWriter`
encodes a shard the way zarr does: chunks in order, each zstd-compressed at the
codec's level with its crc32c appended, chunks equal to the fill value left out, the
index of (offset, length) pairs with its crc32c at the end, no file when every chunk
is left out; the file is written under a temporary name and renamed, as zarr's local
store does.  The files are byte-identical to zarr's (tests/store/test_store_direct.py).
:func:`shard_writer` returns None for anything else (writes then go through zarr).
"""

from __future__ import annotations

import os
import struct

import crc32c
import numcodecs.zstd
import numpy as np
import zarr
from zarr.codecs import ShardingCodec, ZstdCodec
from zarr.core.metadata.v3 import ArrayV3Metadata

from ._direct import _EMPTY, ShardLayout, shard_layout

__all__ = ["ShardWriter", "shard_writer"]

_CRC = struct.Struct("<I")


class ShardWriter:
    """Writes whole shards of one local sharded integer array with zstd chunks."""

    def __init__(self, layout: ShardLayout, level: int, checksum: bool) -> None:
        self.layout = layout
        self.row_shape = layout.row_shape
        self.dtype = layout.dtype
        self.fill_value = layout.dtype.type(layout.fill_value)
        self.chunk_rows = layout.chunk_rows
        self.chunks_per_shard = layout.chunks_per_shard
        self.rows_per_shard = layout.chunk_rows * layout.chunks_per_shard
        self._level = level
        self._checksum = checksum

    def write(self, shard: int, rows: np.ndarray) -> None:
        """Write ``rows`` (at most a shard's rows, of the array's row shape and dtype)
        as shard ``shard``; rows the block does not reach (past the array's end) are
        chunks not stored, and a last chunk of fewer rows is padded with the fill value,
        as zarr writes the edge of an array."""
        if (
            rows.dtype != self.dtype
            or rows.shape[1:] != self.row_shape
            or not 0 < rows.shape[0] <= self.rows_per_shard
        ):
            raise ValueError(
                f"a shard takes 1..{self.rows_per_shard} rows of {self.dtype} "
                f"{self.row_shape!r}, got {rows.dtype} {rows.shape!r}"
            )
        index = np.full((self.chunks_per_shard, 2), _EMPTY, "<u8")
        parts: list[bytes] = []
        offset = 0
        c = self.chunk_rows
        for k in range(-(-rows.shape[0] // c)):
            chunk = rows[k * c : (k + 1) * c]
            if chunk.shape[0] < c:
                padded = np.full((c, *self.row_shape), self.fill_value, self.dtype)
                padded[: chunk.shape[0]] = chunk
                chunk = padded
            if (chunk == self.fill_value).all():
                continue  # zarr leaves out chunks equal to the fill value
            data = numcodecs.zstd.compress(np.ascontiguousarray(chunk), self._level, self._checksum)
            parts += (data, _CRC.pack(crc32c.crc32c(data)))
            index[k] = (offset, len(data) + _CRC.size)
            offset += len(data) + _CRC.size
        path = self.layout.shard_path(shard)
        if not parts:
            path.unlink(missing_ok=True)
            return
        index_bytes = index.tobytes()
        parts += (index_bytes, _CRC.pack(crc32c.crc32c(index_bytes)))
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.partial")
        try:
            with tmp.open("wb") as fh:
                fh.write(b"".join(parts))
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise


def shard_writer(array: zarr.Array) -> ShardWriter | None:
    """A :class:`ShardWriter` for ``array`` when it is local, of integers (or bools),
    zstd-compressed and laid out as this package writes it; None otherwise."""
    layout = shard_layout(array)
    if layout is None or layout.dtype.kind not in "biu":
        return None
    meta = array.metadata  # a v3 array sharded with inner codecs bytes, zstd, crc32c
    sharding = meta.codecs[0] if isinstance(meta, ArrayV3Metadata) else None
    codec = sharding.codecs[1] if isinstance(sharding, ShardingCodec) else None
    if not isinstance(codec, ZstdCodec):
        return None
    return ShardWriter(layout, codec.level, codec.checksum)
