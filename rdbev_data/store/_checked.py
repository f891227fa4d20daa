"""Reads that turn zarr's codec errors into :class:`DatasetCorruptError` naming the
array and the frame, so a flipped byte on disk reads as "corrupt frame 5 of
sequences/s0/radar/cube", not as a ``ValueError`` from deep inside zarr."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import zarr

from ..errors import DatasetError

__all__ = [
    "CheckedArray",
    "DatasetCorruptError",
    "attrs_of",
    "corrupt_error",
    "get_array",
]


class DatasetCorruptError(DatasetError):
    """Stored data fails its checksum or cannot be decoded."""


def get_array(group: zarr.Group, path: str, where: str) -> zarr.Array:
    """The array at ``path`` in ``group``; a missing node or a group is a DatasetError."""
    try:
        node = group[path]
    except KeyError:
        raise DatasetError(f"{where}: {path} is missing; run `rdbev validate`") from None
    if not isinstance(node, zarr.Array):
        raise DatasetError(f"{where}: {path} is a group, expected an array")
    return node


def attrs_of(node: zarr.Group | zarr.Array) -> dict[str, Any]:
    """The attributes of ``node`` as a plain dict."""
    return dict(node.attrs)


def corrupt_error(
    location: str, array_path: str, what: str, exc: BaseException
) -> DatasetCorruptError:
    reason = "crc32c checksum mismatch" if "checksum" in str(exc) else f"cannot decode ({exc})"
    return DatasetCorruptError(
        f"{location}: {array_path} {what} is corrupt: {reason}; re-download the dataset "
        "or rerun the stage that wrote it"
    )


class CheckedArray:
    """A read-only, numpy-like view of one zarr array (``shape``, ``dtype``, ``len``,
    slicing, ``np.asarray``); axis 0 is frames.  ``zarr_array`` is the array itself."""

    def __init__(self, array: zarr.Array, location: str, array_path: str) -> None:
        self.zarr_array = array
        self.location = location
        self.array_path = array_path

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.zarr_array.shape)

    @property
    def dtype(self) -> np.dtype[Any]:
        return np.dtype(self.zarr_array.dtype)

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    def __repr__(self) -> str:
        return f"CheckedArray({self.array_path!r}, shape={self.shape}, dtype={self.dtype})"

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(len(self)):
            yield self[i]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        data = self[...]
        return data if dtype is None else data.astype(dtype)

    def __getitem__(self, selection: Any) -> np.ndarray:
        try:
            return np.asarray(self.zarr_array[selection])
        except (ValueError, RuntimeError):
            located = self._locate(_frames_of(selection, len(self)))
            if located is None:
                raise  # not a stored-data problem (e.g. a bad selection)
            raise located from None

    def _locate(self, frames: range) -> DatasetCorruptError | None:
        """The error for the first unreadable frame of ``frames``, or None."""
        for i in frames:
            try:
                self.zarr_array[i]
            except (ValueError, RuntimeError) as exc:
                return corrupt_error(self.location, self.array_path, f"frame {i}", exc)
        return None


def _frames_of(selection: Any, n: int) -> range:
    first = selection[0] if isinstance(selection, tuple) and selection else selection
    if isinstance(first, int | np.integer):
        i = int(first) + (n if first < 0 else 0)
        return range(i, i + 1)
    if isinstance(first, slice):
        return range(*first.indices(n))
    return range(n)
