"""Streaming appends to a zarr array along axis 0, one whole shard at a time.

Rows are buffered until a shard is full and then written in one call, so every shard
is written exactly once (no read-modify-write of a partial shard) and a writer never
holds more than one shard per array in memory.  Shards of local integer arrays with
zstd chunks (label states) are encoded here rather than through zarr-python, to the
same bytes (``_direct_write``).  An OS error while writing (a full disk) names the
array's folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import zarr

from ..errors import DatasetError
from ._direct_write import shard_writer
from ._fsops import names_path

__all__ = ["ShardAppender"]


class ShardAppender:
    """Appends rows to ``array`` (whose current length is capacity, not content)."""

    def __init__(self, array: zarr.Array, rows_per_shard: int) -> None:
        self.array = array
        self.rows_per_shard = rows_per_shard
        self.row_shape = tuple(array.shape[1:])
        self.dtype = np.dtype(array.dtype)
        self._buffer: np.ndarray | None = None
        self._fill = 0
        self.written = 0
        store = array.store_path.store
        root = getattr(store, "root", None)
        self._where = Path(root) / array.path if root is not None else Path(array.path)
        direct = shard_writer(array)
        self._direct = (
            direct if direct is not None and direct.rows_per_shard == rows_per_shard else None
        )

    @property
    def rows(self) -> int:
        """Rows appended so far (written or buffered)."""
        return self.written + self._fill

    def extend(self, rows: np.ndarray) -> None:
        if rows.shape[1:] != self.row_shape:
            raise DatasetError(
                f"{self.array.path}: rows of shape {rows.shape[1:]!r} do not fit "
                f"the array's row shape {self.row_shape!r}"
            )
        pos, n = 0, rows.shape[0]
        while pos < n:
            if self._fill == 0 and n - pos >= self.rows_per_shard:
                # A whole shard is already in hand: write it without copying.
                self._write(rows[pos : pos + self.rows_per_shard])
                pos += self.rows_per_shard
                continue
            if self._buffer is None:
                self._buffer = np.empty((self.rows_per_shard, *self.row_shape), self.dtype)
            take = min(self.rows_per_shard - self._fill, n - pos)
            self._buffer[self._fill : self._fill + take] = rows[pos : pos + take]
            self._fill += take
            pos += take
            if self._fill == self.rows_per_shard:
                self._write(self._buffer)
                self._fill = 0

    def close(self) -> int:
        """Write what is buffered and trim the array to the rows appended; returns them."""
        total = self.rows
        with names_path(self._where):
            if self.array.shape[0] != total:
                self.array.resize((total, *self.row_shape))
            if self._fill and self._buffer is not None:
                self._store(self._buffer[: self._fill])
                self._fill = 0
        self._buffer = None
        return total

    def _write(self, block: np.ndarray) -> None:
        end = self.written + block.shape[0]
        with names_path(self._where):
            if end > self.array.shape[0]:
                self.array.resize((end, *self.row_shape))
            self._store(block)

    def _store(self, block: np.ndarray) -> None:
        """Write ``block`` at row ``written`` (a shard boundary), within the array."""
        end = self.written + block.shape[0]
        if self._direct is not None:
            self._direct.write(self.written // self.rows_per_shard, block)
        else:
            self.array[self.written : end] = block
        self.written = end
