"""Direct frame reads (_direct): the same bytes as zarr, the same errors, zarr otherwise."""

from __future__ import annotations

import shutil
import struct
from collections.abc import Callable
from pathlib import Path

import crc32c
import numcodecs.blosc
import numpy as np
import pytest
import zarr
import zstandard
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.store import flip_byte_in_chunk
from zarr.codecs import BytesCodec, Crc32cCodec, GzipCodec, ShardingCodec
from zarr.storage import LocalStore, MemoryStore

from rdbev_data.store import DatasetCorruptError, open_dataset
from rdbev_data.store._appender import ShardAppender
from rdbev_data.store._direct import (
    CorruptChunkError,
    FrameArray,
    FrameSource,
    RowSource,
    frame_source,
    row_source,
)
from rdbev_data.store._direct_write import ShardWriter, shard_writer
from rdbev_data.store._layout import LABEL_ARRAY, SEQUENCE_ARRAYS, ArrayLayout
from rdbev_data.store._writer import create_array

CUBE = SEQUENCE_ARRAYS["radar/cube"]  # int16, blosc lz4 bitshuffle, 16 frames per shard
CUBE_ROW = (2, 3, 5, 4, 2)
LABEL_ROW = (6, 7)  # uint8, zstd, 64 frames per shard
SEQ0 = "sequences/drive-0000"


def write_array(
    folder: Path, layout: ArrayLayout, frames: np.ndarray, fill_value: int = 0
) -> zarr.Array:
    """``frames`` as an array of ``layout`` (frames equal to the fill value are not
    stored: zarr leaves out empty chunks, and shards with no chunk)."""
    _, shards = layout.chunks_and_shards(frames.shape[1:])
    array = zarr.create_array(
        LocalStore(folder),
        shape=frames.shape,
        dtype=layout.dtype,
        chunks=shards,
        serializer=layout.serializer(frames.shape[1:]),
        compressors=None,
        filters=None,
        fill_value=fill_value,
    )
    array[:] = frames
    return zarr.open_array(LocalStore(folder, read_only=True), mode="r")


def random_frames(
    rng: np.random.Generator,
    layout: ArrayLayout,
    row: tuple[int, ...],
    empty: list[bool],
    fill: int,
) -> np.ndarray:
    if layout.dtype == "int16":
        frames = rng.integers(-(2**15), 2**15, (len(empty), *row)).astype(np.int16)
    else:
        frames = rng.integers(0, 4, (len(empty), *row)).astype(np.uint8)
    frames[np.asarray(empty, bool)] = fill
    return frames


def assert_same_as_zarr(array: zarr.Array) -> None:
    source = frame_source(array)
    assert source is not None
    for i in range(array.shape[0]):
        got, want = source.read(i), array[i]
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes(), f"frame {i}"


@pytest.mark.parametrize(
    ("layout", "row", "n"),
    [(CUBE, CUBE_ROW, 16 * 3 + 5), (LABEL_ARRAY, LABEL_ROW, 64 * 2 + 9), (CUBE, CUBE_ROW, 7)],
)
def test_frames_equal_zarr_over_shards_partial_last_and_missing(
    tmp_path: Path, layout: ArrayLayout, row: tuple[int, ...], n: int
) -> None:
    rng = np.random.default_rng(n)
    empty = list(rng.random(n) < 0.2)
    per_shard = layout.chunks_and_shards(row)[1][0]
    if n > per_shard:
        empty[per_shard : 2 * per_shard] = [True] * per_shard  # a whole shard not written
    array = write_array(tmp_path / "a.zarr", layout, random_frames(rng, layout, row, empty, 0))
    if n > per_shard:
        assert not frame_source(array).shard_path(1).exists()  # type: ignore[union-attr]
    assert_same_as_zarr(array)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    empty=st.lists(st.booleans(), min_size=1, max_size=40),
    labels=st.booleans(),
    fill=st.integers(0, 3),
    seed=st.integers(0, 2**16),
)
def test_frames_equal_zarr_property(
    tmp_path: Path, empty: list[bool], labels: bool, fill: int, seed: int
) -> None:
    layout, row = (LABEL_ARRAY, LABEL_ROW) if labels else (CUBE, CUBE_ROW)
    folder = tmp_path / f"p{seed}-{len(empty)}-{fill}-{labels}.zarr"
    shutil.rmtree(folder, ignore_errors=True)
    frames = random_frames(np.random.default_rng(seed), layout, row, empty, fill)
    assert_same_as_zarr(write_array(folder, layout, frames, fill_value=fill))


def test_read_into_out_and_bad_out(tmp_path: Path) -> None:
    frames = random_frames(np.random.default_rng(1), CUBE, CUBE_ROW, [False] * 3, 0)
    source = frame_source(write_array(tmp_path / "a.zarr", CUBE, frames))
    assert source is not None
    out = np.empty(CUBE_ROW, np.int16)
    assert source.read(2, out) is out and np.array_equal(out, frames[2])
    with pytest.raises(ValueError, match="out must be a writable C-contiguous int16"):
        source.read(0, np.empty(CUBE_ROW, np.int32))
    with pytest.raises(IndexError, match="frame 3 out of range for 3 frames"):
        source.read(3)


def test_frame_array_indexing(tmp_path: Path) -> None:
    frames = random_frames(np.random.default_rng(2), CUBE, CUBE_ROW, [False] * 20, 0)
    zarr_array = write_array(tmp_path / "a.zarr", CUBE, frames)
    array = FrameArray(zarr_array, "loc", "x/radar/cube", frame_source(zarr_array))
    assert np.array_equal(array[-1], frames[-1]) and np.array_equal(array[np.int64(3)], frames[3])
    assert np.array_equal(array[2:18], frames[2:18])  # slices read through zarr
    assert np.array_equal(array[5, 1], frames[5, 1])
    with pytest.raises(IndexError, match="frame 20 out of range for 20 frames of x/radar/cube"):
        array[20]
    via_zarr = FrameArray(zarr_array, "loc", "x/radar/cube", None)
    out = np.empty(CUBE_ROW, np.int16)
    assert via_zarr.frame(4, out) is out and np.array_equal(out, frames[4])


def _layout_variant(tmp_path: Path, name: str, **overrides: object) -> zarr.Array:
    row = (3, 4)
    options: dict[str, object] = {
        "shape": (10, *row),
        "dtype": "uint8",
        "chunks": (4, *row),
        "serializer": ShardingCodec(
            chunk_shape=(1, *row),
            codecs=[BytesCodec(), Crc32cCodec()],
            index_codecs=[BytesCodec(), Crc32cCodec()],
        ),
        "compressors": None,
        "filters": None,
    }
    options.update(overrides)
    array = zarr.create_array(LocalStore(tmp_path / name), **options)  # type: ignore[arg-type]
    array[:] = np.arange(120, dtype=np.uint8).reshape(10, *row)
    return zarr.open_array(LocalStore(tmp_path / name, read_only=True), mode="r")


def test_uncompressed_chunks_are_read_directly(tmp_path: Path) -> None:
    assert_same_as_zarr(_layout_variant(tmp_path, "plain.zarr"))


def test_other_layouts_and_stores_fall_back_to_zarr(tmp_path: Path) -> None:
    row = (3, 4)
    index = [BytesCodec(), Crc32cCodec()]
    variants = {
        "no sharding": {"serializer": BytesCodec(), "chunks": (1, *row)},
        "gzip": {
            "serializer": ShardingCodec(
                chunk_shape=(1, *row),
                codecs=[BytesCodec(), GzipCodec(), Crc32cCodec()],
                index_codecs=index,
            )
        },
        "no checksum": {
            "serializer": ShardingCodec(chunk_shape=(1, *row), index_codecs=index),
        },
        "index at the start": {
            "serializer": ShardingCodec(
                chunk_shape=(1, *row),
                codecs=[BytesCodec(), Crc32cCodec()],
                index_codecs=index,
                index_location="start",
            )
        },
        "two frames per chunk": {
            "serializer": ShardingCodec(
                chunk_shape=(2, *row), codecs=[BytesCodec(), Crc32cCodec()], index_codecs=index
            )
        },
        "big-endian": {
            "dtype": ">i2",
            "serializer": ShardingCodec(
                chunk_shape=(1, *row),
                codecs=[BytesCodec(endian="big"), Crc32cCodec()],
                index_codecs=index,
            ),
        },
    }
    for k, (name, overrides) in enumerate(variants.items()):
        array = _layout_variant(tmp_path, f"v{k}.zarr", **overrides)
        assert frame_source(array) is None, name
    memory = zarr.create_array(
        MemoryStore(), shape=(4, 6, 7), dtype="uint8", chunks=(64, 6, 7),
        serializer=LABEL_ARRAY.serializer((6, 7)), compressors=None, filters=None,
    )  # fmt: skip
    assert frame_source(memory) is None
    points = np.zeros((10, 4), np.float32)
    assert (
        frame_source(write_array(tmp_path / "p.zarr", SEQUENCE_ARRAYS["lidar/points"], points))
        is None
    )


# -- row ranges (points) -------------------------------------------------------------------------

POINT_CODECS = SEQUENCE_ARRAYS["lidar/points"].serializer((4,)).codecs  # bytes, blosc, crc32c


def write_rows(
    folder: Path, rows: np.ndarray, chunk_rows: int = 5, per_shard: int = 4
) -> zarr.Array:
    """``rows`` float32 (n, 4) with the points' codecs, in chunks of ``chunk_rows`` rows
    (small, so that a test crosses chunk and shard boundaries); chunks equal to the
    fill value (0) are not stored."""
    array = zarr.create_array(
        LocalStore(folder),
        shape=rows.shape,
        dtype="float32",
        chunks=(chunk_rows * per_shard, 4),
        serializer=ShardingCodec(
            chunk_shape=(chunk_rows, 4),
            codecs=POINT_CODECS,
            index_codecs=[BytesCodec(), Crc32cCodec()],
        ),
        compressors=None,
        filters=None,
        fill_value=0,
    )
    array[:] = rows
    return zarr.open_array(LocalStore(folder, read_only=True), mode="r")


def random_rows(rng: np.random.Generator, n: int, zero_chunks: list[int], chunk_rows: int = 5):
    rows = rng.normal(size=(n, 4)).astype(np.float32)
    for c in zero_chunks:
        rows[c * chunk_rows : (c + 1) * chunk_rows] = 0
    return rows


def test_the_points_layout_is_read_directly(tmp_path: Path) -> None:
    rows = random_rows(np.random.default_rng(4), 300, zero_chunks=[])
    array = write_array(tmp_path / "p.zarr", SEQUENCE_ARRAYS["lidar/points"], rows)
    source = row_source(array)
    assert isinstance(source, RowSource) and source.chunk_rows == 262_144
    assert source.read(17, 290).tobytes() == rows[17:290].tobytes()


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n=st.integers(1, 90),
    cuts=st.lists(st.integers(0, 90), max_size=12),
    zero_chunks=st.lists(st.integers(0, 17), max_size=5),
    seed=st.integers(0, 2**16),
)
def test_row_ranges_equal_zarr_property(
    tmp_path: Path, n: int, cuts: list[int], zero_chunks: list[int], seed: int
) -> None:
    folder = tmp_path / f"r{seed}-{n}-{len(cuts)}.zarr"
    shutil.rmtree(folder, ignore_errors=True)
    rows = random_rows(np.random.default_rng(seed), n, zero_chunks)
    array = write_rows(folder, rows)
    source = row_source(array)
    assert isinstance(source, RowSource)
    edges = sorted({0, n, *(min(c, n) for c in cuts)})
    for start, stop in zip(edges[:-1], edges[1:], strict=True):  # frame after frame
        assert source.read(start, stop).tobytes() == array[start:stop].tobytes()
    for start, stop in zip(edges[::-1][1:], edges[::-1][:-1], strict=True):  # and backwards
        assert source.read(start, stop).tobytes() == rows[start:stop].tobytes()
    assert source.read(n, n).shape == (0, 4)


def test_reading_frame_after_frame_decodes_each_chunk_once(tmp_path: Path) -> None:
    rows = random_rows(np.random.default_rng(5), 83, zero_chunks=[])
    source = row_source(write_rows(tmp_path / "a.zarr", rows))
    assert source is not None
    decoded: list[int] = []
    decode = source._decoder

    def counting(data: memoryview, out: np.ndarray) -> None:
        decoded.append(len(data))
        decode(data, out)

    source._decoder = counting
    edges = [0, 3, 7, 7, 12, 26, 31, 50, 83]  # frames within, across and over chunks
    got = np.concatenate([source.read(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)])
    assert got.tobytes() == rows.tobytes()
    assert len(decoded) == 17  # ceil(83 / 5)
    with pytest.raises(IndexError, match="rows 80..84 out of range for 83 rows"):
        source.read(80, 84)


def test_a_rewritten_points_shard_is_decoded_afresh(tmp_path: Path) -> None:
    rows = random_rows(np.random.default_rng(6), 40, zero_chunks=[])
    array = write_rows(tmp_path / "a.zarr", rows)
    source = row_source(array)
    assert source is not None
    assert np.array_equal(source.read(0, 12), rows[:12])
    writable = zarr.open_array(array.store_path.store.root, mode="r+")
    changed = rows.copy()
    changed[:20] += 1
    changed[5:10] = 0  # a chunk no longer stored
    writable[:] = changed
    assert np.array_equal(source.read(0, 12), changed[:12])


def test_row_source_errors_and_fallbacks(tmp_path: Path) -> None:
    rows = random_rows(np.random.default_rng(7), 30, zero_chunks=[])
    array = write_rows(tmp_path / "a.zarr", rows)
    source = row_source(array)
    assert source is not None
    shard = source.shard_path(0)
    flip_byte_in_chunk(shard, chunk=2, chunks_per_shard=4)
    assert np.array_equal(source.read(0, 10), rows[:10])
    with pytest.raises(CorruptChunkError, match="chunk 2: crc32c checksum mismatch"):
        source.read(8, 12)
    assert row_source(_layout_variant(tmp_path, "f.zarr")) is None  # 3-D: frames, not rows
    memory = zarr.create_array(
        MemoryStore(), shape=(8, 4), dtype="float32", chunks=(20, 4),
        serializer=ShardingCodec(chunk_shape=(5, 4), codecs=POINT_CODECS), compressors=None,
        filters=None,
    )  # fmt: skip
    assert row_source(memory) is None


# -- shard writes --------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [64 * 3 + 9, 64, 5])
def test_label_shards_are_written_as_zarr_writes_them(tmp_path: Path, n: int) -> None:
    rng = np.random.default_rng(n)
    empty = list(rng.random(n) < 0.2)
    if n > 64:
        empty[64:128] = [True] * 64  # a shard of chunks equal to the fill value: no file
    frames = random_frames(rng, LABEL_ARRAY, LABEL_ROW, empty, 0)
    write_array(tmp_path / "zarr.zarr", LABEL_ARRAY, frames)
    group = zarr.open_group(LocalStore(tmp_path / "direct.zarr"), mode="w", zarr_format=3)
    array = create_array(group, LABEL_ARRAY, n, LABEL_ROW)
    appender = ShardAppender(array, 64)
    assert isinstance(appender._direct, ShardWriter)
    for k in range(0, n, 10):  # appended in pieces, as write_labels does frame by frame
        appender.extend(frames[k : k + 10])
    assert appender.close() == n

    def shards(folder: Path) -> dict[str, bytes]:
        return {
            p.relative_to(folder).as_posix(): p.read_bytes()
            for p in folder.rglob("c/**/*")
            if p.is_file()
        }

    want, got = shards(tmp_path / "zarr.zarr"), shards(tmp_path / "direct.zarr" / LABEL_ARRAY.path)
    assert sorted(got) == sorted(want) and got == want
    assert np.array_equal(zarr.open_array(tmp_path / "direct.zarr" / LABEL_ARRAY.path)[:], frames)


def test_other_arrays_are_written_through_zarr(tmp_path: Path) -> None:
    group = zarr.open_group(LocalStore(tmp_path / "a.zarr"), mode="w", zarr_format=3)
    cube = create_array(group, CUBE, 3, CUBE_ROW)
    assert shard_writer(cube) is None  # blosc
    points = create_array(group, SEQUENCE_ARRAYS["lidar/points"], 0, (4,))
    assert shard_writer(points) is None
    times = create_array(group, SEQUENCE_ARRAYS["radar/time_ns"], 3, ())
    assert shard_writer(times) is None  # one value per frame, not frames of rows
    memory = zarr.create_array(
        MemoryStore(), shape=(4, 6, 7), dtype="uint8", chunks=(64, 6, 7),
        serializer=LABEL_ARRAY.serializer((6, 7)), compressors=None, filters=None,
    )  # fmt: skip
    assert shard_writer(memory) is None
    writer = shard_writer(create_array(group, LABEL_ARRAY, 3, LABEL_ROW))
    assert writer is not None
    with pytest.raises(ValueError, match=r"a shard takes 1..64 rows of uint8 \(6, 7\)"):
        writer.write(0, np.zeros((65, *LABEL_ROW), np.uint8))


# -- corrupt bytes ---------------------------------------------------------------------------------


@pytest.fixture
def cube_array(tmp_path: Path) -> Callable[[], tuple[zarr.Array, np.ndarray, Path]]:
    """20 frames of a cube array: shard 0 full, shard 1 of 4 frames."""

    def make() -> tuple[zarr.Array, np.ndarray, Path]:
        frames = random_frames(np.random.default_rng(3), CUBE, CUBE_ROW, [False] * 20, 0)
        shutil.rmtree(tmp_path / "c.zarr", ignore_errors=True)
        array = write_array(tmp_path / "c.zarr", CUBE, frames)
        return array, frames, frame_source(array).shard_path(0)  # type: ignore[union-attr]

    return make


def replace_chunk(shard: Path, chunk: int, n_chunks: int, payload: bytes) -> None:
    """Store ``payload`` with a matching crc32c as ``chunk`` of the shard (appended to its
    data, the index and its crc32c rewritten), so that only the decoder can object."""
    data = bytearray(shard.read_bytes())
    index_bytes = 16 * n_chunks + 4
    body, index = data[:-index_bytes], bytearray(data[-index_bytes:-4])
    struct.pack_into("<QQ", index, 16 * chunk, len(body), len(payload) + 4)
    body += payload + struct.pack("<I", crc32c.crc32c(payload))
    shard.write_bytes(bytes(body + index + struct.pack("<I", crc32c.crc32c(bytes(index)))))


def chunk_payload(shard: Path, chunk: int, n_chunks: int) -> bytes:
    data = shard.read_bytes()
    offset, nbytes = struct.unpack_from("<QQ", data, len(data) - 16 * n_chunks - 4 + 16 * chunk)
    return data[offset : offset + nbytes - 4]


def test_flipped_byte_in_a_chunk(cube_array) -> None:
    array, frames, shard = cube_array()
    flip_byte_in_chunk(shard, chunk=5, chunks_per_shard=16)
    source = frame_source(array)
    assert source is not None
    with pytest.raises(CorruptChunkError, match="chunk 5: crc32c checksum mismatch"):
        source.read(5)
    assert np.array_equal(source.read(4), frames[4]) and np.array_equal(source.read(6), frames[6])
    wrapped = FrameArray(array, "/data/x.zarr", "sequences/s/radar/cube", source)
    with pytest.raises(
        DatasetCorruptError,
        match=r"^/data/x.zarr: sequences/s/radar/cube frame 5 is corrupt: crc32c checksum "
        "mismatch; re-download",
    ):
        wrapped[5]


def test_flipped_byte_in_a_shard_index_fails_every_frame_of_the_shard(cube_array) -> None:
    array, frames, shard = cube_array()
    data = bytearray(shard.read_bytes())
    data[-10] ^= 0xFF
    shard.write_bytes(bytes(data))
    source = frame_source(array)
    assert source is not None
    for i in (0, 15):
        with pytest.raises(CorruptChunkError, match="shard 0 index: crc32c checksum mismatch"):
            source.read(i)
    assert np.array_equal(source.read(16), frames[16])


def test_cut_shard_and_index_pointing_outside(cube_array) -> None:
    array, _, shard = cube_array()
    source = frame_source(array)
    assert source is not None
    shard.write_bytes(shard.read_bytes()[:100])
    with pytest.raises(CorruptChunkError, match="shard 0 of 100 bytes is shorter than its index"):
        source.read(0)
    array, _, shard = cube_array()
    data = bytearray(shard.read_bytes())
    index_at = len(data) - (16 * 16 + 4)
    struct.pack_into("<Q", data, index_at + 8, 10**9)  # chunk 0's length
    struct.pack_into("<I", data, len(data) - 4, crc32c.crc32c(bytes(data[index_at:-4])))
    shard.write_bytes(bytes(data))
    with pytest.raises(CorruptChunkError, match="shard 0 index points outside the shard"):
        frame_source(array).read(3)  # type: ignore[union-attr]


def test_decoder_errors_behind_a_good_checksum(cube_array, tmp_path: Path) -> None:
    array, _, shard = cube_array()
    lying = bytearray(chunk_payload(shard, 2, 16))
    struct.pack_into("<I", lying, 4, 10**6)  # blosc header: decoded size
    replace_chunk(shard, 2, 16, bytes(lying))
    compressible = np.tile(np.arange(8, dtype=np.int16), 30).tobytes()  # random data is
    garbled = bytearray(numcodecs.blosc.compress(compressible, b"lz4", 5, 2, 2))  # copied raw
    struct.pack_into("<i", garbled, 16, 10**6)  # the first block's start
    replace_chunk(shard, 3, 16, bytes(garbled))
    replace_chunk(shard, 4, 16, b"\x02")
    source = frame_source(array)
    assert source is not None
    with pytest.raises(CorruptChunkError, match="blosc header says 1000000 bytes"):
        source.read(2)
    with pytest.raises(CorruptChunkError, match="blosc decompression"):
        source.read(3)
    with pytest.raises(CorruptChunkError, match="shorter than its header"):
        source.read(4)
    wrapped = FrameArray(array, "loc", "s/radar/cube", source)
    with pytest.raises(
        DatasetCorruptError, match=r"s/radar/cube frame 3 is corrupt: cannot decode"
    ):
        wrapped[3]

    labels = random_frames(np.random.default_rng(4), LABEL_ARRAY, LABEL_ROW, [False] * 3, 0)
    label_source = frame_source(write_array(tmp_path / "l.zarr", LABEL_ARRAY, labels))
    assert label_source is not None
    label_shard = label_source.shard_path(0)
    replace_chunk(label_shard, 1, 64, zstandard.ZstdCompressor().compress(bytes(41)))
    replace_chunk(label_shard, 2, 64, b"not zstd")
    with pytest.raises(CorruptChunkError, match="zstd frame holds 41 bytes, expected 42"):
        label_source.read(1)
    with pytest.raises(CorruptChunkError):
        label_source.read(2)
    assert np.array_equal(label_source.read(0), labels[0])


def test_a_rewritten_shard_is_read_afresh(cube_array) -> None:
    array, frames, _ = cube_array()
    source = frame_source(array)
    assert source is not None
    assert np.array_equal(source.read(1), frames[1])
    writable = zarr.open_array(array.store_path.store.root, mode="r+")
    changed = frames[:16].copy()
    changed[:, 0, 0, 0, 0, 0] += 1
    changed[7] = 0  # now a missing chunk: the index changes shape, not only values
    writable[:16] = changed
    assert np.array_equal(source.read(1), changed[1])
    assert not source.read(7).any()


# -- through the reader --------------------------------------------------------------------------


def test_reader_reads_cubes_and_labels_directly(good_dataset: Path) -> None:
    reader = open_dataset(good_dataset).sequence("drive-0000")
    cubes, labels = reader.cube_array(), reader.labels("5.0")
    assert isinstance(cubes.source, FrameSource) and isinstance(labels.source, FrameSource)
    all_cubes, all_labels = cubes.zarr_array[:], labels.zarr_array[:]
    for i in range(reader.n_frames):
        assert reader.cube(i).tobytes() == all_cubes[i].tobytes()
        assert labels[i].tobytes() == all_labels[i].tobytes()
    assert reader.cube(-1).tobytes() == all_cubes[-1].tobytes()


def test_reader_reads_points_directly(good_dataset: Path) -> None:
    reader = open_dataset(good_dataset).sequence("drive-0000")
    stored = reader.array("lidar/points")[:]
    offsets = reader.lidar_offsets
    for i in [*range(reader.n_frames), 3, 0]:
        got = reader.points(i)
        assert got.tobytes() == stored[offsets[i] : offsets[i + 1]].tobytes()
    assert isinstance(reader._points_source, RowSource)


def test_reader_names_the_corrupt_label_frame(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    flip_byte_in_chunk(path / SEQ0 / "labels/5.0/state/c/0/0/0", chunk=3, chunks_per_shard=64)
    labels = open_dataset(path).sequence("drive-0000").labels("5.0")
    labels[2]
    with pytest.raises(
        DatasetCorruptError, match=r"drive-0000/labels/5.0/state frame 3 is corrupt: crc32c"
    ):
        labels[3]
