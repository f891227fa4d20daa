"""Whole-frame reads of local sharded arrays without zarr-python's per-call machinery.

Reading one radar cube through zarr-python 3.1 cost 2.5-4 ms, of which blosc decoding
is 0.8 ms and its crc32c 0.03 ms (1.6 MB cube, measured on the 2-core build machine);
a 18 KB label frame cost 1 ms, nearly all per-call overhead (event loop hop, codec
pipeline, buffers).  That overhead was most of the model loader's time per frame.

For arrays laid out as this package writes them (``_layout``: one frame per chunk,
shards along the frame axis, shard index at the end with crc32c, inner codecs
``bytes -> [blosc | zstd] -> crc32c``) in a local store, :class:`FrameSource` reads
the shard index and one chunk with ``pread``, checks both crc32c checksums and decodes
straight into the output array.  :func:`frame_source` returns None for anything else
(remote or wrapped stores, other codecs, chunkings or byte orders), and
:class:`FrameArray` then reads through zarr as before.  Results are byte-identical to
zarr's, missing chunks and shards included (tests/store/test_store_direct.py).
"""

from __future__ import annotations

import os
import struct
import sys
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import crc32c
import numcodecs.blosc
import numcodecs.zstd
import numpy as np
import zarr
import zstandard
from zarr.codecs import BloscCodec, BytesCodec, Crc32cCodec, ShardingCodec, ZstdCodec
from zarr.codecs.bytes import Endian
from zarr.codecs.sharding import ShardingCodecIndexLocation
from zarr.core.chunk_grids import RegularChunkGrid
from zarr.core.chunk_key_encodings import ChunkKeyEncoding
from zarr.core.metadata.v3 import ArrayV3Metadata
from zarr.storage import LocalStore

from ._checked import CheckedArray, corrupt_error

__all__ = ["CorruptChunkError", "FrameArray", "FrameSource", "frame_source"]

_EMPTY = 2**64 - 1  # offset and length of a chunk the shard does not hold
_CRC_BYTES = 4
_INDEX_CACHE_SHARDS = 64
_BLOSC_HEADER = struct.Struct(
    "<4BIII"
)  # version, versionlz, flags, typesize, nbytes, blocksize, cbytes


class CorruptChunkError(ValueError):
    """Stored bytes of a chunk or shard index fail their checksum or cannot be decoded."""


Decoder = Callable[[memoryview, np.ndarray], None]


def _copy_into(data: memoryview, out: np.ndarray) -> None:
    if len(data) != out.nbytes:
        raise CorruptChunkError(f"chunk holds {len(data)} bytes, expected {out.nbytes}")
    out[:] = np.frombuffer(data, np.uint8)


def _blosc_into(data: memoryview, out: np.ndarray) -> None:
    # The header's sizes are checked first so that blosc never reads past the chunk
    # or leaves part of ``out`` unwritten.
    if len(data) < _BLOSC_HEADER.size:
        raise CorruptChunkError(f"blosc chunk of {len(data)} bytes is shorter than its header")
    *_, nbytes, _, cbytes = _BLOSC_HEADER.unpack_from(data)
    if nbytes != out.nbytes or cbytes != len(data):
        raise CorruptChunkError(
            f"blosc header says {nbytes} bytes from {cbytes}, expected {out.nbytes} from "
            f"{len(data)}"
        )
    try:
        numcodecs.blosc.decompress(data, out)
    except (RuntimeError, ValueError) as exc:
        raise CorruptChunkError(str(exc)) from None


def _zstd_into(data: memoryview, out: np.ndarray) -> None:
    # numcodecs checks the decoded length against the frame's content size; the
    # content size is checked here against the chunk's.
    try:
        size = zstandard.frame_content_size(data)
        if size != out.nbytes:
            raise CorruptChunkError(f"zstd frame holds {size} bytes, expected {out.nbytes}")
        numcodecs.zstd.decompress(data, out)
    except (RuntimeError, ValueError, zstandard.ZstdError) as exc:
        raise CorruptChunkError(str(exc)) from None


DECODERS: dict[type, Decoder] = {BloscCodec: _blosc_into, ZstdCodec: _zstd_into}
"""Compressor codec type -> decoder of one chunk into a flat uint8 view of the output."""


def _checked_payload(data: bytes, what: str) -> memoryview:
    """``data`` less its trailing crc32c, which must match."""
    view = memoryview(data)
    if len(view) < _CRC_BYTES:
        raise CorruptChunkError(f"{what} of {len(view)} bytes is shorter than its checksum")
    payload = view[:-_CRC_BYTES]
    (stored,) = struct.unpack_from("<I", view, len(payload))
    if crc32c.crc32c(payload) != stored:
        raise CorruptChunkError(f"{what}: crc32c checksum mismatch")
    return payload


class FrameSource:
    """Reads frame ``i`` (one whole chunk) of one local sharded array.

    Parsed shard indexes are kept per source (the last ``_INDEX_CACHE_SHARDS``), each
    with the file's identity (device, inode, size, mtime), so a shard rewritten since
    is read afresh.  Holds no open file: safe to use after ``fork``.
    """

    def __init__(
        self,
        folder: Path,
        shape: tuple[int, ...],
        dtype: np.dtype[Any],
        fill_value: Any,
        frames_per_shard: int,
        key_encoding: ChunkKeyEncoding,
        decoder: Decoder,
    ) -> None:
        self.folder = folder
        self.n_frames = shape[0]
        self.frame_shape = tuple(shape[1:])
        self.dtype = dtype
        self.fill_value = fill_value
        self.frames_per_shard = frames_per_shard
        self._key_encoding = key_encoding
        self._decoder = decoder
        self._indexes: OrderedDict[int, tuple[tuple[int, ...], list[tuple[int, int]]]] = (
            OrderedDict()
        )

    def __repr__(self) -> str:
        return f"FrameSource({str(self.folder)!r}, n_frames={self.n_frames})"

    def shard_path(self, shard: int) -> Path:
        coords = (shard,) + (0,) * len(self.frame_shape)
        return self.folder / self._key_encoding.encode_chunk_key(coords)

    def read(self, i: int, out: np.ndarray | None = None) -> np.ndarray:
        """Frame ``i`` (0 <= i < n_frames), into ``out`` (C-contiguous, of the frame's
        shape and dtype) when given.  Raises :class:`CorruptChunkError` for bad bytes."""
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i} out of range for {self.n_frames} frames")
        if out is None:
            out = np.empty(self.frame_shape, self.dtype)
        elif (
            out.shape != self.frame_shape
            or out.dtype != self.dtype
            or not out.flags.c_contiguous
            or not out.flags.writeable
        ):
            raise ValueError(
                f"out must be a writable C-contiguous {self.dtype} array of shape "
                f"{self.frame_shape!r}, got {out.dtype} {out.shape!r}"
            )
        shard, k = divmod(i, self.frames_per_shard)
        try:
            fd = os.open(self.shard_path(shard), os.O_RDONLY)
        except FileNotFoundError:
            out.fill(self.fill_value)
            return out
        try:
            offset, nbytes = self._index(fd, shard)[k]
            if offset == _EMPTY:
                out.fill(self.fill_value)
                return out
            data = os.pread(fd, nbytes, offset)
        finally:
            os.close(fd)
        if len(data) != nbytes:
            raise CorruptChunkError(f"shard {shard} was cut while being read")
        self._decoder(_checked_payload(data, f"chunk {i}"), out.reshape(-1).view(np.uint8))
        return out

    def _index(self, fd: int, shard: int) -> list[tuple[int, int]]:
        """(offset, nbytes) per chunk of the shard open as ``fd``, checked."""
        st = os.fstat(fd)
        identity = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
        cached = self._indexes.get(shard)
        if cached is not None and cached[0] == identity:
            self._indexes.move_to_end(shard)
            return cached[1]
        n = self.frames_per_shard
        index_bytes = 16 * n + _CRC_BYTES
        data_end = st.st_size - index_bytes
        if data_end < 0:
            raise CorruptChunkError(
                f"shard {shard} of {st.st_size} bytes is shorter than its index"
            )
        raw = os.pread(fd, index_bytes, data_end)
        if len(raw) != index_bytes:
            raise CorruptChunkError(f"shard {shard} was cut while being read")
        table = np.frombuffer(_checked_payload(raw, f"shard {shard} index"), "<u8").reshape(n, 2)
        entries = [(int(offset), int(nbytes)) for offset, nbytes in table]
        for offset, nbytes in entries:
            empty = offset == _EMPTY and nbytes == _EMPTY
            if not empty and (nbytes < _CRC_BYTES or offset + nbytes > data_end):
                raise CorruptChunkError(
                    f"shard {shard} index points outside the shard ({offset}, {nbytes})"
                )
        self._indexes[shard] = (identity, entries)
        while len(self._indexes) > _INDEX_CACHE_SHARDS:
            self._indexes.popitem(last=False)
        return entries


def _endian_ok(codec: BytesCodec, dtype: np.dtype[Any]) -> bool:
    return codec.endian == Endian.little or (codec.endian is None and dtype.itemsize == 1)


def frame_source(array: zarr.Array) -> FrameSource | None:
    """A :class:`FrameSource` for ``array`` when it is local and laid out as this
    package writes it; None otherwise (read it through zarr)."""
    store = array.store_path.store
    meta = array.metadata
    if type(store) is not LocalStore or not isinstance(meta, ArrayV3Metadata):
        return None
    dtype = np.dtype(array.dtype)
    shape = tuple(meta.shape)
    grid = meta.chunk_grid
    if (
        sys.byteorder != "little"
        or dtype.kind not in "biuf"
        or len(shape) < 2
        or meta.storage_transformers
        or not isinstance(grid, RegularChunkGrid)
        or tuple(grid.chunk_shape[1:]) != shape[1:]
        or len(meta.codecs) != 1
        or not isinstance(meta.codecs[0], ShardingCodec)
    ):
        return None
    sharding = meta.codecs[0]
    index_codecs, inner = sharding.index_codecs, sharding.codecs
    if (
        tuple(sharding.chunk_shape) != (1, *shape[1:])
        or sharding.index_location != ShardingCodecIndexLocation.end
        or len(index_codecs) != 2
        or not isinstance(index_codecs[0], BytesCodec)
        or index_codecs[0].endian != Endian.little
        or type(index_codecs[1]) is not Crc32cCodec
        or len(inner) not in (2, 3)
        or not isinstance(inner[0], BytesCodec)
        or not _endian_ok(inner[0], dtype)
        or type(inner[-1]) is not Crc32cCodec
    ):
        return None
    decoder = _copy_into if len(inner) == 2 else DECODERS.get(type(inner[1]))
    if decoder is None:
        return None
    return FrameSource(
        Path(store.root) / array.store_path.path,
        shape,
        dtype,
        meta.fill_value,
        int(grid.chunk_shape[0]),
        meta.chunk_key_encoding,
        decoder,
    )


class FrameArray(CheckedArray):
    """A :class:`CheckedArray` whose single-frame reads (``a[i]``, :meth:`frame`) go
    through ``source`` when there is one; every other selection goes through zarr."""

    def __init__(
        self, array: zarr.Array, location: str, array_path: str, source: FrameSource | None
    ) -> None:
        super().__init__(array, location, array_path)
        self.source = source

    def __getitem__(self, selection: Any) -> np.ndarray:
        if (
            self.source is not None
            and isinstance(selection, int | np.integer)
            and not isinstance(selection, bool)
        ):
            return self.frame(int(selection))
        return super().__getitem__(selection)

    def frame(self, i: int, out: np.ndarray | None = None) -> np.ndarray:
        """Frame ``i`` (negative counts from the end), into ``out`` when given (direct
        reads only: through zarr the result is copied into it)."""
        n = len(self)
        j = i + n if i < 0 else i
        if not 0 <= j < n:
            raise IndexError(f"frame {i} out of range for {n} frames of {self.array_path}")
        if self.source is None:
            data = super().__getitem__(j)
            if out is None:
                return data
            out[...] = data
            return out
        try:
            return self.source.read(j, out)
        except CorruptChunkError as exc:
            raise corrupt_error(self.location, self.array_path, f"frame {j}", exc) from None
