"""Names, shapes and codecs of dataset format 1.0 (``docs/FORMAT.md``).

Everything that fixes where a thing lives in a dataset, or how it is encoded, is defined
here once; the writer, reader and validator import it.

Chunking: per-frame tensors (radar cubes, label grids) are chunked one frame per chunk,
and points 262,144 per chunk.  Per-frame scalars (times, counters, offsets) are chunked
4,096 frames per chunk instead of one: with one-frame chunks zarr-python spends about
0.1 ms per chunk, so reading the 100,000 times of a long sequence took 12 s (measured,
zarr 3.1.6) against 0.01 s with 4,096-frame chunks.  Every array is sharded (shards
hold frames of one sequence only) and every chunk and every shard index carries a
crc32c checksum, so corruption is detected when the data is read.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from zarr.codecs import BloscCodec, BytesCodec, Crc32cCodec, ShardingCodec, ZstdCodec

from ..config import format_res
from ..errors import DatasetError, LabelError

__all__ = [
    "CUBE_DIMS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "INDEX_FILE",
    "LABEL_DIMS",
    "LIMITS",
    "SEQUENCE_ARRAYS",
    "SEQUENCES",
    "ArrayLayout",
    "Limits",
    "check_cube_shape",
    "parse_label_key",
    "parse_sequence_id",
    "sharding_codec",
    "temp_name",
]

FORMAT_NAME = "rdbev-dataset"
FORMAT_VERSION = "1.0"
SUPPORTED_MAJOR = 1

INDEX_FILE = "index.parquet"
SEQUENCES = "sequences"
LABELS = "labels"
EXTRA = "extra"
LABEL_STATE = "state"

# Ids start with a letter or digit, so ``.``/``..``, hidden names and the temporary
# names below (which start with ".") can never be sequence ids.
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_MAX_ID_LEN = 200
TEMP_PREFIX = ".tmp-"
OLD_PREFIX = ".old-"

CUBE_DIMS = ("frame", "chirp", "rx", "range", "doppler", "complex")
LABEL_DIMS = ("frame", "x", "y")
POINT_FIELDS = ("x", "y", "z", "intensity")

CUBE_FRAMES_PER_SHARD = 16
LABEL_FRAMES_PER_SHARD = 64
SCALAR_FRAMES_PER_CHUNK = 4096
SCALAR_CHUNKS_PER_SHARD = 16
POINTS_PER_CHUNK = 262_144
POINT_CHUNKS_PER_SHARD = 4


@dataclass(frozen=True)
class Limits:
    """Sizes beyond which a dataset is refused before anything is allocated
    (datasets come from other teams; a corrupt or hostile record must not make a
    reader allocate terabytes)."""

    points_per_frame: int = 10_000_000
    frames_per_sequence: int = 100_000_000
    chirps: int = 64
    rx: int = 1024
    range_bins: int = 65_536
    doppler_bins: int = 65_536
    cube_elements: int = 1 << 28
    grid_cells_per_axis: int = 20_000


LIMITS = Limits()


@dataclass(frozen=True)
class ArrayLayout:
    """One array of a sequence group.

    ``path`` is relative to the sequence group.  ``kind`` says how it is chunked:
    ``"tensor"`` one frame per chunk, ``"scalar"`` one value per frame, ``"points"``
    rows of all frames concatenated, ``"edges"`` n + 1 frame boundaries.
    """

    path: str
    dtype: str
    dims: tuple[str, ...]
    kind: str

    def chunks_and_shards(
        self, row_shape: tuple[int, ...]
    ) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(chunk shape, shard shape) for an array whose rows have ``row_shape``."""
        if self.kind == "tensor":
            per_shard = LABEL_FRAMES_PER_SHARD if self.dtype == "uint8" else CUBE_FRAMES_PER_SHARD
            return (1, *row_shape), (per_shard, *row_shape)
        if self.kind == "points":
            return (POINTS_PER_CHUNK, *row_shape), (
                POINTS_PER_CHUNK * POINT_CHUNKS_PER_SHARD,
                *row_shape,
            )
        return (SCALAR_FRAMES_PER_CHUNK,), (SCALAR_FRAMES_PER_CHUNK * SCALAR_CHUNKS_PER_SHARD,)

    def serializer(self, row_shape: tuple[int, ...]) -> ShardingCodec:
        """The sharding codec (:func:`sharding_codec`) with this array's compressor."""
        chunk_shape, _ = self.chunks_and_shards(row_shape)
        return sharding_codec(chunk_shape, _compressors(self))


def sharding_codec(chunk_shape: tuple[int, ...], compressors: Sequence[Any]) -> ShardingCodec:
    """The serializer of every array the toolkit writes (datasets, labels, predictions):
    chunks of ``chunk_shape`` inside each shard, encoded ``bytes -> compressors ->
    crc32c``, and the shard index at the shard's end with its own crc32c.  Pass it as
    ``create_array(..., chunks=<shard shape>, serializer=..., compressors=None)``."""
    return ShardingCodec(
        chunk_shape=chunk_shape,
        codecs=[BytesCodec(), *compressors, Crc32cCodec()],
        index_codecs=[BytesCodec(), Crc32cCodec()],
    )


def _compressors(layout: ArrayLayout) -> list[Any]:
    # Measured with benchmarks/bench_store.py on radar-like int16 cubes (complex noise of
    # std 16 / 256 counts plus point targets, 1.6 MB frames), CPU ms per frame written:
    # blosc lz4 + bitshuffle 3.9 / 4.0 and 0.56 / 0.76 of the raw size; zstd level 1
    # 6.3 / 4.6 at the same size; blosc lz4 + byte shuffle 5.4 / 5.8 at 0.75 / 0.82;
    # no compression 3.3 / 3.0.  So compression costs about 1 ms per frame, 2% of a core
    # at the radar's 18 Hz: the ingest is not bottlenecked by it.
    if layout.dtype == "int16":
        return [BloscCodec(cname="lz4", clevel=5, shuffle="bitshuffle", typesize=2)]
    if layout.dtype == "float32":
        return [BloscCodec(cname="lz4", clevel=5, shuffle="shuffle", typesize=4)]
    return [ZstdCodec(level=3)]


SEQUENCE_ARRAYS: dict[str, ArrayLayout] = {
    layout.path: layout
    for layout in (
        ArrayLayout("radar/cube", "int16", CUBE_DIMS, "tensor"),
        ArrayLayout("radar/time_ns", "int64", ("frame",), "scalar"),
        ArrayLayout("radar/sensor_time", "uint64", ("frame",), "scalar"),
        ArrayLayout("radar/frame_counter", "uint32", ("frame",), "scalar"),
        ArrayLayout("lidar/time_ns", "int64", ("frame",), "scalar"),
        ArrayLayout("lidar/points", "float32", ("point", "field"), "points"),
        ArrayLayout("lidar/offsets", "int64", ("frame_edge",), "edges"),
    )
}
LABEL_ARRAY = ArrayLayout(LABEL_STATE, "uint8", LABEL_DIMS, "tensor")
EXTRA_DTYPES = ("bool", "int64", "float64")


def extra_layout(name: str, dtype: str) -> ArrayLayout:
    return ArrayLayout(f"{EXTRA}/{name}", dtype, ("frame",), "scalar")


def parse_sequence_id(value: object) -> str:
    """``value`` if it is a valid sequence id, else :class:`DatasetError`.

    Ids become folder names, so anything that could leave ``sequences/`` (``..``,
    ``/``, ``\\``, absolute paths) or hide (leading ``.``) is refused.
    """
    if not isinstance(value, str) or not _ID_RE.match(value) or len(value) > _MAX_ID_LEN:
        raise DatasetError(
            f"invalid sequence id {value!r}: use letters, digits, '_', '.', '-' "
            f"(starting with a letter or digit, at most {_MAX_ID_LEN} characters)"
        )
    return value


def parse_label_key(value: object, *, strict: bool = False) -> str:
    """Canonical label key (``"0.35"``) of a resolution given as text or number.

    With ``strict`` (when writing), text must already be canonical ("0.35", not "0.350").
    """
    try:
        res_m = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise LabelError(
            f"invalid label resolution {value!r}: give metres as a number, like '0.35'"
        ) from None
    if not (0.0 < res_m < 1000.0):
        raise LabelError(f"invalid label resolution {value!r}: expected metres in (0, 1000)")
    key = format_res(res_m)
    if strict and isinstance(value, str) and value != key:
        raise LabelError(f"invalid label key {value!r}: write it as {key!r}")
    return key


def temp_name(name: str, token: int | str | None = None) -> str:
    """``.tmp-<name>-<token>``: the name a node (folder or file) ``name`` is written
    under beside its final place before it is renamed there (:func:`publish`).  The
    token defaults to this process's id, which tells leftovers of dead writers
    (:func:`remove_dead_leftovers`); give another (a random one) where one process may
    write the same node twice at once."""
    return f"{TEMP_PREFIX}{name}-{os.getpid() if token is None else token}"


def check_cube_shape(shape: tuple[int, ...], where: str) -> None:
    """Refuse absurd cube dimensions (see :class:`Limits`) with a :class:`DatasetError`."""
    limits = (LIMITS.chirps, LIMITS.rx, LIMITS.range_bins, LIMITS.doppler_bins, 2)
    if len(shape) != 5 or any(not 0 < d <= lim for d, lim in zip(shape, limits, strict=True)):
        raise DatasetError(
            f"{where}: cube shape {tuple(shape)!r} is not (chirp, rx, range, doppler, 2) "
            f"within the limits {limits!r}"
        )
    elements = 1
    for d in shape:
        elements *= d
    if elements > LIMITS.cube_elements:
        raise DatasetError(
            f"{where}: cube shape {tuple(shape)!r} has {elements} elements per frame, "
            f"more than the limit {LIMITS.cube_elements}"
        )
