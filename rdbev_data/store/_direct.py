"""Whole-frame reads of local sharded arrays without zarr-python's per-call machinery.

Reading one radar cube through zarr-python 3.1 cost 2.5-4 ms, of which blosc decoding
is 0.8 ms and its crc32c 0.03 ms (1.6 MB cube, measured on the 2-core build machine);
a 18 KB label frame cost 1 ms, nearly all per-call overhead (event loop hop, codec
pipeline, buffers).  That overhead was most of the model loader's time per frame.

For arrays laid out as this package writes them (``_layout``: one frame per chunk,
shards along the frame axis, shard index at the end with crc32c, inner codecs
``bytes -> [blosc | zstd] -> crc32c``) in a local store, :class:`FrameSource` reads
the shard index and one chunk with ``pread``, checks both crc32c checksums and decodes
straight into the output array.  :class:`RowSource` does the same for arrays of many
rows per chunk (the LiDAR points), keeping the last decoded chunks so that reading
frame after frame decodes each chunk once.  :func:`frame_source` and
:func:`row_source` return None for anything else (remote or wrapped stores, other
codecs, chunkings or byte orders), and reads then go through zarr as before.  Results
are byte-identical to zarr's, missing chunks and shards included
(tests/store/test_store_direct.py).
"""

from __future__ import annotations

import os
import struct
import sys
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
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

__all__ = [
    "CorruptChunkError",
    "FrameArray",
    "FrameSource",
    "RowSource",
    "ShardLayout",
    "frame_source",
    "row_source",
    "shard_layout",
]

_EMPTY = 2**64 - 1  # offset and length of a chunk the shard does not hold
_CRC_BYTES = 4
_INDEX_CACHE_SHARDS = 64
_CHUNK_CACHE = 1  # decoded chunks a RowSource keeps (4 MB for points)
_MAX_CHUNK_BYTES = 1 << 26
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


def _checked_payload(data: bytes | memoryview, what: str) -> memoryview:
    """``data`` less its trailing crc32c, which must match."""
    view = memoryview(data)
    if len(view) < _CRC_BYTES:
        raise CorruptChunkError(f"{what} of {len(view)} bytes is shorter than its checksum")
    payload = view[:-_CRC_BYTES]
    (stored,) = struct.unpack_from("<I", view, len(payload))
    if crc32c.crc32c(payload) != stored:
        raise CorruptChunkError(f"{what}: crc32c checksum mismatch")
    return payload


@dataclass(frozen=True)
class ShardLayout:
    """How one local array sharded and chunked along axis 0 only lies on disk (made by
    :func:`shard_layout`).

    ``folder`` holds the array's shard files; ``shape`` and ``dtype`` are the array's,
    ``fill_value`` stands for chunks not stored; each chunk holds ``chunk_rows`` rows
    and each shard ``chunks_per_shard`` chunks; ``key_encoding`` names the shard files;
    ``decoder`` decodes one chunk's payload (its crc32c removed).
    """

    folder: Path
    shape: tuple[int, ...]
    dtype: np.dtype[Any]
    fill_value: Any
    chunk_rows: int
    chunks_per_shard: int
    key_encoding: ChunkKeyEncoding
    decoder: Decoder

    @property
    def row_shape(self) -> tuple[int, ...]:
        return tuple(self.shape[1:])

    def shard_path(self, shard: int) -> Path:
        coords = (shard,) + (0,) * len(self.row_shape)
        return self.folder / self.key_encoding.encode_chunk_key(coords)


class _ShardedSource:
    """The shard files of one local sharded array chunked along axis 0 only.

    Parsed shard indexes are kept per source (the last ``_INDEX_CACHE_SHARDS``), each
    with the file's identity (device, inode, size, mtime), so a shard rewritten since
    is read afresh.  Holds no open file: safe to use after ``fork``.
    """

    def __init__(self, layout: ShardLayout) -> None:
        self.layout = layout
        self.folder = layout.folder
        self.n_rows = layout.shape[0]
        self.row_shape = layout.row_shape
        self.dtype = layout.dtype
        self.fill_value = layout.fill_value
        self.chunk_rows = layout.chunk_rows
        self.chunks_per_shard = layout.chunks_per_shard
        self._decoder = layout.decoder
        self._indexes: OrderedDict[int, tuple[tuple[int, ...], list[tuple[int, int]]]] = (
            OrderedDict()
        )

    def shard_path(self, shard: int) -> Path:
        return self.layout.shard_path(shard)

    def _read_chunk(self, chunk: int, out: np.ndarray) -> tuple[int, ...] | None:
        """Decode ``chunk`` into ``out`` (C-contiguous, of the chunk's shape); returns the
        identity of its shard file, or None when the chunk is not stored (``out`` is
        then the fill value).  Raises :class:`CorruptChunkError` for bad bytes."""
        shard, k = divmod(chunk, self.chunks_per_shard)
        try:
            fd = os.open(self.shard_path(shard), os.O_RDONLY)
        except FileNotFoundError:
            out.fill(self.fill_value)
            return None
        try:
            identity, index = self._index(fd, shard)
            offset, nbytes = index[k]
            if offset == _EMPTY:
                out.fill(self.fill_value)
                return identity
            data = self._fetch(fd, nbytes, offset)
        finally:
            os.close(fd)
        if len(data) != nbytes:
            raise CorruptChunkError(f"shard {shard} was cut while being read")
        self._decoder(_checked_payload(data, f"chunk {chunk}"), out.reshape(-1).view(np.uint8))
        return identity

    def _fetch(self, fd: int, nbytes: int, offset: int) -> bytes | memoryview:
        """``nbytes`` of the file ``fd`` from ``offset`` (fewer where the file ends)."""
        return os.pread(fd, nbytes, offset)

    def _index(self, fd: int, shard: int) -> tuple[tuple[int, ...], list[tuple[int, int]]]:
        """The identity of the shard open as ``fd`` and its (offset, nbytes) per chunk,
        checked."""
        st = os.fstat(fd)
        identity = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
        cached = self._indexes.get(shard)
        if cached is not None and cached[0] == identity:
            self._indexes.move_to_end(shard)
            return cached
        n = self.chunks_per_shard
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
        return identity, entries


class FrameSource(_ShardedSource):
    """Reads frame ``i`` (one whole chunk) of one local sharded array."""

    def __init__(self, layout: ShardLayout) -> None:
        super().__init__(layout)
        self.n_frames = self.n_rows
        self.frame_shape = self.row_shape
        self.frames_per_shard = layout.chunks_per_shard

    def __repr__(self) -> str:
        return f"FrameSource({str(self.folder)!r}, n_frames={self.n_frames})"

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
        self._read_chunk(i, out)
        return out


class RowSource(_ShardedSource):
    """Reads rows ``start:stop`` of one local sharded array of many rows per chunk
    (the LiDAR points of all frames of a sequence, one frame a run of rows).

    Through zarr-python every read decoded each chunk it touched, so reading a
    sequence frame by frame decoded the chunk a frame boundary falls in twice, and the
    per-call overhead came on top (``benchmarks/bench_labels.py --end-to-end``).  Here
    the last ``_CHUNK_CACHE`` decoded chunks are kept (with their shard's identity, so
    a rewritten shard is decoded afresh): read in order, each chunk is decoded once.
    """

    def __init__(self, layout: ShardLayout) -> None:
        super().__init__(layout)
        self._chunks: OrderedDict[int, tuple[tuple[int, ...] | None, np.ndarray]] = OrderedDict()
        self._raw = bytearray()
        self._lock = threading.Lock()  # the cache and buffers are reused across reads

    def __repr__(self) -> str:
        return f"RowSource({str(self.folder)!r}, n_rows={self.n_rows})"

    def read(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start:stop`` (0 <= start <= stop <= n_rows) as a new array.  Raises
        :class:`CorruptChunkError` for bad bytes."""
        if not 0 <= start <= stop <= self.n_rows:
            raise IndexError(f"rows {start}..{stop} out of range for {self.n_rows} rows")
        out = np.empty((stop - start, *self.row_shape), self.dtype)
        c = self.chunk_rows
        with self._lock:
            for chunk in range(start // c, -(-stop // c)):
                first, last = max(start, chunk * c), min(stop, (chunk + 1) * c)
                decoded = self._decoded(chunk)
                out[first - start : last - start] = decoded[first - chunk * c : last - chunk * c]
        return out

    def _fetch(self, fd: int, nbytes: int, offset: int) -> memoryview:
        # Into one reused buffer (read under the lock): no fresh buffer per chunk.
        if len(self._raw) < nbytes:
            self._raw = bytearray(nbytes)
        data = memoryview(self._raw)[:nbytes]
        return data[: os.preadv(fd, [data], offset)]

    def _decoded(self, chunk: int) -> np.ndarray:
        cached = self._chunks.get(chunk)
        if cached is not None and cached[0] == self._identity(chunk):
            self._chunks.move_to_end(chunk)
            return cached[1]
        # Decoding into the buffer of the chunk it replaces spares a fresh 4 MB
        # allocation (and its page faults) per chunk: most of the cost beyond decoding.
        buffer = None
        if chunk in self._chunks:
            buffer = self._chunks.pop(chunk)[1]
        elif len(self._chunks) >= _CHUNK_CACHE:
            buffer = self._chunks.popitem(last=False)[1][1]
        if buffer is None:
            buffer = np.empty((self.chunk_rows, *self.row_shape), self.dtype)
        self._chunks[chunk] = (self._read_chunk(chunk, buffer), buffer)
        return buffer

    def _identity(self, chunk: int) -> tuple[int, ...] | None:
        try:
            st = os.stat(self.shard_path(chunk // self.chunks_per_shard))
        except FileNotFoundError:
            return None
        return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _endian_ok(codec: BytesCodec, dtype: np.dtype[Any]) -> bool:
    return codec.endian == Endian.little or (codec.endian is None and dtype.itemsize == 1)


def shard_layout(array: zarr.Array) -> ShardLayout | None:
    """The :class:`ShardLayout` of ``array`` when it is local, sharded and chunked along
    axis 0 only, with the codecs this package writes; None for anything else."""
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
    chunk_rows = int(sharding.chunk_shape[0])
    if (
        tuple(sharding.chunk_shape[1:]) != shape[1:]
        or chunk_rows < 1
        or grid.chunk_shape[0] % chunk_rows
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
    return ShardLayout(
        folder=Path(store.root) / array.store_path.path,
        shape=shape,
        dtype=dtype,
        fill_value=meta.fill_value,
        chunk_rows=chunk_rows,
        chunks_per_shard=int(grid.chunk_shape[0]) // chunk_rows,
        key_encoding=meta.chunk_key_encoding,
        decoder=decoder,
    )


def frame_source(array: zarr.Array) -> FrameSource | None:
    """A :class:`FrameSource` for ``array`` when it is local, one frame per chunk and
    laid out as this package writes it; None otherwise (read it through zarr)."""
    layout = shard_layout(array)
    if layout is None or layout.chunk_rows != 1:
        return None
    return FrameSource(layout)


def row_source(array: zarr.Array) -> RowSource | None:
    """A :class:`RowSource` for ``array`` when it is local, 2-D and laid out as this
    package writes it; None otherwise (read it through zarr)."""
    layout = shard_layout(array)
    if layout is None or len(layout.shape) != 2:
        return None
    if layout.chunk_rows * layout.shape[1] * layout.dtype.itemsize > _MAX_CHUNK_BYTES:
        return None  # a hostile chunk size must not make the cache allocate it
    return RowSource(layout)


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
