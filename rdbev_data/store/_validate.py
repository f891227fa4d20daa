"""``validate_dataset``: everything that can be checked about a dataset, as a list of
problems (empty = valid).

Checked: the root, sequence and label records against their JSON Schemas; the index
columns and types; every array's dtype, shape, ``dimension_names`` and checksum codecs;
frame counts across a sequence's arrays; LiDAR offsets; label shapes against their
grid; the index against the arrays (rows, frame numbering, times, counters, points);
leftover temporary nodes; stale consolidated metadata (local datasets); and, reading
every chunk, the crc32c checksums (problems name the array and frame or chunk).

A remote shard that cannot be read after every retry is a problem of its array and
frames, and validation goes on; after :data:`_MAX_UNREADABLE_IN_A_ROW` such shards with
no read succeeding between them the server is taken to be down and validation stops
with the :class:`RemoteReadError` (each further read would wait out its retries).

``dataset_warnings`` reports what leaves a dataset valid but wants a clean-up: the
``*.partial`` files that killed writers leave (local datasets).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import zarr
from zarr.codecs import Crc32cCodec, ShardingCodec
from zarr.core.metadata import ArrayV3Metadata
from zarr.errors import ZarrUserWarning
from zarr.storage import LocalStore

from ..config import GridSpec
from ..errors import DatasetError, LabelError
from ._checked import attrs_of
from ._fsops import PARTIAL_SUFFIX, find_partials
from ._index import index_problems, read_index
from ._layout import (
    FORMAT_NAME,
    INDEX_FILE,
    LABEL_ARRAY,
    LABELS,
    LIMITS,
    OLD_PREFIX,
    SEQUENCE_ARRAYS,
    SEQUENCES,
    SUPPORTED_MAJOR,
    TEMP_PREFIX,
    ArrayLayout,
    extra_layout,
    parse_label_key,
    parse_sequence_id,
)
from ._records import ROOT_KEY
from ._remote import Location, TempHidingStore
from ._retry import RemoteReadError
from ._schemas import schema_problems

__all__ = ["dataset_warnings", "validate_dataset"]

_MAX_CORRUPT_REPORTED = 10
_MAX_PATHS_REPORTED = 10
_MAX_UNREADABLE_IN_A_ROW = 3
_MAX_READ_BYTES = 1 << 30  # one shard read by the checksum check (real ones: a few MB)


def validate_dataset(
    location: str | Path, storage_options: dict[str, Any] | None = None, *, check_data: bool = True
) -> list[str]:
    """Problems found in the dataset at ``location`` (path or URL); ``[]`` means valid.

    ``check_data`` reads every chunk to verify its checksum (the slow part).  Raises
    :class:`DatasetNotFoundError` when there is no zarr group at ``location``.
    """
    handle = Location(location, storage_options)
    root = handle.root()
    record = dict(root.attrs).get(ROOT_KEY)
    if not isinstance(record, dict) or record.get("format") != FORMAT_NAME:
        return [
            f"not an rdbev dataset: the root group has no attributes['rdbev'] with format {FORMAT_NAME!r}"
        ]
    problems = schema_problems(record, "dataset", "dataset record")
    if str(record.get("format_version", "")).split(".")[0] != str(SUPPORTED_MAJOR):
        return [
            *problems,
            f"dataset record: format_version {record.get('format_version')!r} is not {SUPPORTED_MAJOR}.x",
        ]
    if record.get("complete") is not True:
        return [
            *problems,
            "dataset record: the dataset is not finalized (interrupted ingest): rerun the ingest",
        ]
    listed = _listed_sequences(record, problems)
    problems += _check_sequence_folder(root, listed)
    cube_shape = _rig_cube_shape(record)
    index = _read_index(handle, problems)
    runs = _index_runs(index, problems) if index is not None else {}
    first = 0
    unreadable = _Unreadable()
    for seq_id, entry in sorted(listed.items()):
        checker = _SequenceCheck(root, seq_id, entry, cube_shape, check_data, unreadable)
        problems += checker.run()
        if index is not None:
            problems += checker.check_index(index, runs.get(seq_id), first)
        first += int(entry.get("n_frames", 0)) if isinstance(entry.get("n_frames"), int) else 0
    if index is not None:
        extra_ids = sorted(set(runs) - set(listed))
        if extra_ids:
            problems.append(
                f"index.parquet: rows for sequences not in the dataset record: {extra_ids[:10]!r}"
            )
        if isinstance(record.get("frames"), int) and index.num_rows != record["frames"]:
            problems.append(
                f"index.parquet: {index.num_rows} rows, the dataset record says {record['frames']} frames"
            )
    if not handle.is_remote:
        problems += _check_consolidated(Path(handle.location))
    return problems


def dataset_warnings(
    location: str | Path, storage_options: dict[str, Any] | None = None
) -> list[str]:
    """Findings that leave the dataset valid (readers are not affected) but call for a
    clean-up; ``[]`` when there are none.

    Local datasets: the ``*.partial`` temporary files that killed writers leave (zarr
    writes every file under such a name and renames it), with their count and paths.
    URLs are not listed (no warnings).
    """
    handle = Location(location, storage_options)
    if handle.is_remote:
        return []
    root = Path(handle.location)
    found, live = find_partials(root)
    if not found:
        return []
    names = [p.relative_to(root).as_posix() for p in found]
    shown = ", ".join(names[:_MAX_PATHS_REPORTED])
    more = len(names) - _MAX_PATHS_REPORTED
    listing = shown + (f" and {more} more" if more > 0 else "")
    todo = (
        "an rdbev process is writing the dataset now, so some may still be in use: "
        "check again when it has finished"
        if live
        else "readers ignore them; the next rdbev ingest into the dataset removes them, "
        "or delete them yourself while no rdbev process writes to it"
    )
    return [
        f"{len(names)} temporary file(s) of interrupted writes (*{PARTIAL_SUFFIX}): "
        f"{listing}; {todo}"
    ]


def _listed_sequences(record: dict[str, Any], problems: list[str]) -> dict[str, dict[str, Any]]:
    listed: dict[str, dict[str, Any]] = {}
    for i, entry in enumerate(record.get("sequences") or []):
        if not isinstance(entry, dict):
            continue
        try:
            seq_id = parse_sequence_id(entry.get("id"))
        except DatasetError as exc:
            problems.append(f"dataset record: sequences/{i}: {exc}")
            continue
        if seq_id in listed:
            problems.append(f"dataset record: sequence {seq_id!r} is listed twice")
        listed[seq_id] = entry
    return listed


def _check_sequence_folder(root: zarr.Group, listed: dict[str, Any]) -> list[str]:
    try:
        folder = root.get(SEQUENCES)
        names = {name for name, _ in folder.members()} if isinstance(folder, zarr.Group) else set()
    except (KeyError, ValueError, OSError) as exc:
        return [f"{SEQUENCES}: cannot list ({exc})"]
    problems = []
    for name in sorted(names):
        if name.startswith((TEMP_PREFIX, OLD_PREFIX)):
            problems.append(
                f"{SEQUENCES}/{name}: leftover of an interrupted writer; rerun the ingest or remove it"
            )
        elif name not in listed:
            problems.append(f"{SEQUENCES}/{name}: not listed in the dataset record")
    for seq_id in sorted(set(listed) - names):
        problems.append(f"{SEQUENCES}/{seq_id}: listed in the dataset record but missing")
    return problems


def _rig_cube_shape(record: dict[str, Any]) -> tuple[int, ...] | None:
    try:
        radar = record["rig"]["radar"]
        return (
            len(radar["chirp_labels"]),
            int(radar["n_rx"]),
            int(radar["n_range"]),
            int(radar["n_doppler"]),
            2,
        )
    except (KeyError, TypeError, ValueError):
        return None


def _read_index(handle: Location, problems: list[str]) -> pa.Table | None:
    try:
        table = read_index(handle.read_bytes(INDEX_FILE), "index.parquet")
    except DatasetError as exc:
        problems.append(str(exc))
        return None
    found = index_problems(table)
    problems += found
    return None if any("columns" in p or "type" in p for p in found) else table


class _Unreadable:
    """Counts remote reads that failed on every try, in a row (see the module docstring)."""

    def __init__(self) -> None:
        self.in_a_row = 0

    def failed(self, exc: RemoteReadError) -> None:
        self.in_a_row += 1
        if self.in_a_row >= _MAX_UNREADABLE_IN_A_ROW:
            raise RemoteReadError(
                f"validation stopped: {self.in_a_row} shards in a row could not be read; "
                f"the last: {exc}",
                exc.url,
                exc.reason,
            ) from exc

    def succeeded(self) -> None:
        self.in_a_row = 0


def _index_runs(index: pa.Table, problems: list[str]) -> dict[str, tuple[int, int]]:
    """sequence id -> (first row, stop row) of its contiguous block of rows."""
    ids = index.column("sequence_id").to_numpy(zero_copy_only=False)
    runs: dict[str, tuple[int, int]] = {}
    if ids.size == 0:
        return runs
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    stops = np.r_[starts[1:], ids.size]
    for start, stop in zip(starts, stops, strict=True):
        seq_id = str(ids[start])
        if seq_id in runs:
            problems.append(f"index.parquet: rows of sequence {seq_id!r} are not contiguous")
            continue
        runs[seq_id] = (int(start), int(stop))
    order = list(runs)
    if order != sorted(order):
        problems.append("index.parquet: sequences are not in id order")
    return runs


class _SequenceCheck:
    """Checks of one sequence group; problems are prefixed with its path."""

    def __init__(
        self,
        root: zarr.Group,
        seq_id: str,
        entry: dict[str, Any],
        cube_shape: tuple[int, ...] | None,
        check_data: bool,
        unreadable: _Unreadable,
    ) -> None:
        self.root = root
        self.id = seq_id
        self.path = f"{SEQUENCES}/{seq_id}"
        self.entry = entry
        self.cube_shape = cube_shape
        self.check_data = check_data
        self.unreadable = unreadable
        self.unread: set[str] = set()  # arrays with a shard that could not be read
        self.problems: list[str] = []
        self.n = entry.get("n_frames") if isinstance(entry.get("n_frames"), int) else None
        self.arrays: dict[str, zarr.Array] = {}
        self.attrs: dict[str, Any] = {}

    def problem(self, text: str) -> None:
        self.problems.append(text)

    def run(self) -> list[str]:
        try:
            group = self.root[self.path]
        except KeyError:
            return []  # reported by _check_sequence_folder
        if not isinstance(group, zarr.Group):
            return [f"{self.path}: is not a group"]
        self.group = group
        self.attrs = attrs_of(group)
        self.problems += schema_problems(self.attrs, "sequence", self.path)
        for key in ("id", "split", "n_frames", "source"):
            want = self.id if key == "id" else self.entry.get(key)
            if self.attrs.get(key) != want:
                self.problem(
                    f"{self.path}: {key} {self.attrs.get(key)!r} differs from the dataset record's {want!r}"
                )
        if self.n is None or not 0 < self.n <= LIMITS.frames_per_sequence:
            self.problem(
                f"{self.path}: n_frames {self.entry.get('n_frames')!r} is not a frame count"
            )
            return self.problems
        for layout in SEQUENCE_ARRAYS.values():
            self._check_array(layout)
        extra = self.attrs.get("extra")
        for name, dtype in extra.items() if isinstance(extra, dict) else []:
            if isinstance(name, str) and isinstance(dtype, str):
                self._check_array(extra_layout(name, dtype))
        self._check_values()
        self._check_labels()
        return self.problems

    def _check_array(
        self, layout: ArrayLayout, group: zarr.Group | None = None, prefix: str = ""
    ) -> zarr.Array | None:
        group = group if group is not None else self.group
        name = f"{self.path}/{prefix}{layout.path}"
        try:
            array = group[layout.path]
        except KeyError:
            self.problem(f"{name}: missing")
            return None
        if not isinstance(array, zarr.Array):
            self.problem(f"{name}: is not an array")
            return None
        meta = array.metadata
        if not isinstance(meta, ArrayV3Metadata):
            self.problem(f"{name}: is not a Zarr format 3 array")
            return None
        if str(array.dtype) != layout.dtype:
            self.problem(f"{name}: dtype {array.dtype} should be {layout.dtype}")
        dims = tuple(meta.dimension_names or ())
        if dims != layout.dims:
            self.problem(f"{name}: dimension_names {list(dims)!r} should be {list(layout.dims)!r}")
        if len(array.shape) != len(layout.dims):
            self.problem(f"{name}: shape {array.shape!r} should have {len(layout.dims)} axes")
            return None
        _check_codecs(meta, name, self.problems)
        if not prefix:
            self._check_shape(layout, array, name)
        if not prefix and layout.path not in self.arrays:
            self.arrays[layout.path] = array
        if self.check_data and self._readable(layout, array, name):
            unit = "frame" if dims[:1] == ("frame",) else "row"
            if not _read_all(array, unit, name, self.problems, self.unreadable):
                self.unread.add(name)
        return array

    def _readable(self, layout: ArrayLayout, array: zarr.Array, name: str) -> bool:
        """Whether the checksum read may go ahead: a hostile shape must not make it
        allocate petabytes or walk 10^12 empty rows.  Row counts that differ from the
        record are reported by the shape checks; reading them would prove nothing."""
        n = self.n or 0
        rows = array.shape[0]
        if layout.kind == "points":
            if rows > n * LIMITS.points_per_frame:
                self.problem(
                    f"{name}: not read: {rows} points, more than {n} frames x the limit "
                    f"{LIMITS.points_per_frame}"
                )
                return False
        elif rows != (n + 1 if layout.kind == "edges" else n):
            return False
        shard_rows = min(array.shards[0] if array.shards else array.chunks[0], rows)
        read_bytes = shard_rows * int(np.prod(array.shape[1:], dtype=object)) * array.dtype.itemsize
        if read_bytes > _MAX_READ_BYTES:
            self.problem(
                f"{name}: not read: shape {array.shape!r} needs {read_bytes} bytes per shard "
                f"(more than {_MAX_READ_BYTES})"
            )
            return False
        return True

    def _check_shape(self, layout: ArrayLayout, array: zarr.Array, name: str) -> None:
        n = self.n or 0
        shape = tuple(array.shape)
        if layout.path == "radar/cube":
            want = (n, *self.cube_shape) if self.cube_shape else None
            if want is not None and shape != want:
                self.problem(
                    f"{name}: shape {shape!r} should be {want!r} (n_frames, rig cube shape)"
                )
            if list(shape[1:]) != self.attrs.get("cube_shape"):
                self.problem(
                    f"{name}: frame shape {shape[1:]!r} differs from the record's cube_shape"
                )
        elif layout.kind == "points":
            if shape[1:] != (4,):
                self.problem(f"{name}: shape {shape!r} should be (P, 4)")
            if self.attrs.get("n_points") != shape[0]:
                self.problem(
                    f"{name}: {shape[0]} points, the record says {self.attrs.get('n_points')!r}"
                )
        else:
            want_n = n + 1 if layout.kind == "edges" else n
            if shape[0] != want_n:
                self.problem(f"{name}: {shape[0]} rows, expected {want_n} for {n} frames")

    def _values(self, rel: str) -> np.ndarray | None:
        array = self.arrays.get(rel)
        if array is None or array.shape[0] != (self.n or 0) + (1 if rel == "lidar/offsets" else 0):
            return None
        if f"{self.path}/{rel}" in self.unread:
            return None
        try:
            return np.asarray(array[:])
        except (ValueError, RuntimeError, RemoteReadError):
            return None  # reported by the checksum read

    def _check_values(self) -> None:
        offsets = self._values("lidar/offsets")
        points = self.arrays.get("lidar/points")
        if offsets is not None and points is not None:
            counts = np.diff(offsets)
            if offsets[0] != 0 or offsets[-1] != points.shape[0] or (counts < 0).any():
                self.problem(
                    f"{self.path}/lidar/offsets: must rise from 0 to {points.shape[0]} (the points), "
                    f"got {offsets[0]}..{offsets[-1]}{' with decreases' if (counts < 0).any() else ''}"
                )
            elif counts.size and counts.max() > LIMITS.points_per_frame:
                self.problem(
                    f"{self.path}/lidar/offsets: a frame has {counts.max()} points (limit {LIMITS.points_per_frame})"
                )
        for rel, first, last in (
            ("radar/time_ns", "radar_start_time_ns", "radar_end_time_ns"),
            ("lidar/time_ns", "lidar_start_time_ns", "lidar_end_time_ns"),
        ):
            times = self._values(rel)
            if times is None or times.size == 0:
                continue
            if (np.diff(times) < 0).any():
                self.problem(
                    f"{self.path}/{rel}: times decrease at frame {int(np.argmax(np.diff(times) < 0)) + 1}"
                )
            if self.attrs.get(first) != int(times[0]) or self.attrs.get(last) != int(times[-1]):
                self.problem(f"{self.path}: {first}/{last} differ from {rel}[0]/[-1]")

    def check_index(self, index: pa.Table, run: tuple[int, int] | None, first: int) -> list[str]:
        """The index rows of this sequence against its arrays."""
        out: list[str] = []
        n = self.n
        if n is None:
            return out
        if run is None:
            return [f"index.parquet: no rows for sequence {self.id!r}"]
        rows = index.slice(run[0], run[1] - run[0])
        if rows.num_rows != n:
            return [
                f"index.parquet: {rows.num_rows} rows for sequence {self.id!r}, it has {n} frames"
            ]
        col = {name: rows.column(name).to_numpy(zero_copy_only=False) for name in rows.column_names}
        where = f"index.parquet rows of {self.id!r}"
        if not np.array_equal(col["frame"], np.arange(first, first + n)):
            out.append(f"{where}: frame should run {first}..{first + n - 1}")
        if not np.array_equal(col["index"], np.arange(n)):
            out.append(f"{where}: index should run 0..{n - 1}")
        for name, want in (
            ("split", self.entry.get("split")),
            ("source", self.entry.get("source")),
        ):
            if not (col[name] == want).all():
                out.append(f"{where}: {name} should be {want!r}")
        radar, lidar = self._values("radar/time_ns"), self._values("lidar/time_ns")
        checks = [
            ("radar_time_ns", radar),
            ("lidar_time_ns", lidar),
            ("offset_ns", radar - lidar if radar is not None and lidar is not None else None),
            ("radar_frame_counter", self._values("radar/frame_counter")),
        ]
        offsets = self._values("lidar/offsets")
        checks.append(("n_points", np.diff(offsets) if offsets is not None else None))
        for name, want in checks:
            if want is not None and not np.array_equal(
                col[name].astype(np.int64), want.astype(np.int64)
            ):
                bad = int(np.argmax(col[name].astype(np.int64) != want.astype(np.int64)))
                out.append(f"{where}: {name} differs from the arrays (first at index {bad})")
        return out

    def _check_labels(self) -> None:
        if LABELS not in self.group:
            return
        labels = self.group[LABELS]
        if not isinstance(labels, zarr.Group):
            self.problem(f"{self.path}/{LABELS}: is not a group")
            return
        for name, node in sorted(labels.members()):
            where = f"{self.path}/{LABELS}/{name}"
            if name.startswith((TEMP_PREFIX, OLD_PREFIX)):
                self.problem(
                    f"{where}: leftover of an interrupted label writer; rerun `rdbev labels` or remove it"
                )
                continue
            try:
                key = parse_label_key(name, strict=True)
            except LabelError:
                self.problem(f"{where}: not a resolution key like '0.35'")
                continue
            if not isinstance(node, zarr.Group):
                self.problem(f"{where}: is not a group")
                continue
            self._check_label_set(key, node, where)

    def _check_label_set(self, key: str, group: zarr.Group, where: str) -> None:
        attrs = attrs_of(group)
        found = schema_problems(attrs, "labels", where)
        self.problems += found
        if found:
            return
        grid = attrs["grid"]
        if attrs["res"] != key or parse_label_key(grid["res_m"]) != key:
            self.problem(
                f"{where}: res {attrs['res']!r} / grid res_m {grid['res_m']!r} differ from the key {key!r}"
            )
        if attrs["n_frames"] != self.n:
            self.problem(
                f"{where}: n_frames {attrs['n_frames']!r} differs from the sequence's {self.n}"
            )
        try:
            spec = GridSpec(
                grid["res_m"], grid["x_min_m"], grid["x_max_m"], grid["y_min_m"], grid["y_max_m"]
            )
            if spec.shape != (grid["height"], grid["width"]):
                self.problem(
                    f"{where}: grid height/width {(grid['height'], grid['width'])!r} should be {spec.shape!r}"
                )
        except ValueError as exc:
            self.problem(f"{where}: grid is invalid ({exc})")
        array = self._check_array(LABEL_ARRAY, group, prefix=f"{LABELS}/{key}/")
        if array is None:
            return
        want = (self.n, grid["height"], grid["width"])
        if tuple(array.shape) != want:
            self.problem(
                f"{where}/state: shape {tuple(array.shape)!r} should be {want!r} (n_frames, grid)"
            )
        elif self.check_data and f"{where}/state" not in self.unread:
            _check_label_values(array, f"{where}/state", self.problems)


def _check_codecs(meta: ArrayV3Metadata, name: str, problems: list[str]) -> None:
    """Sharded, with crc32c checksums on every chunk and on the shard index."""
    codecs = meta.codecs
    sharding = codecs[0] if len(codecs) == 1 and isinstance(codecs[0], ShardingCodec) else None
    if sharding is None:
        problems.append(f"{name}: not sharded with the sharding_indexed codec")
        return
    if not any(isinstance(c, Crc32cCodec) for c in sharding.codecs):
        problems.append(f"{name}: chunks carry no crc32c checksum")
    if not any(isinstance(c, Crc32cCodec) for c in sharding.index_codecs):
        problems.append(f"{name}: the shard index carries no crc32c checksum")


def _read_all(
    array: zarr.Array, unit: str, name: str, problems: list[str], unreadable: _Unreadable
) -> bool:
    """Read every chunk (a shard at a time) and report the chunks that fail to decode
    and the shards or chunks that cannot be read; False when one could not be read."""
    chunk_rows = array.chunks[0]
    shard_rows = array.shards[0] if array.shards else chunk_rows
    bad = 0
    read = True

    def rows(start: int, stop: int) -> str:
        return f"{unit} {start}" if stop - start == 1 else f"{unit}s {start}..{stop - 1}"

    for start in range(0, array.shape[0], shard_rows):
        stop = min(start + shard_rows, array.shape[0])
        failed = _try_read(array, start, stop, unreadable)
        if isinstance(failed, RemoteReadError):
            read = False
            problems.append(
                _unreadable(name, rows(start, stop), start // shard_rows, "shard", failed)
            )
        if failed is None or isinstance(failed, RemoteReadError):
            continue
        for chunk_start in range(start, stop, chunk_rows):
            chunk_stop = min(chunk_start + chunk_rows, stop)
            what = rows(chunk_start, chunk_stop)
            failed = _try_read(array, chunk_start, chunk_stop, unreadable)
            if isinstance(failed, RemoteReadError):
                read = False
                problems.append(_unreadable(name, what, chunk_start // chunk_rows, "chunk", failed))
            elif failed is not None:
                bad += 1
                if bad <= _MAX_CORRUPT_REPORTED:
                    reason = (
                        "crc32c checksum mismatch"
                        if "checksum" in str(failed)
                        else f"cannot decode ({failed})"
                    )
                    problems.append(f"{name}: {what} (chunk {chunk_start // chunk_rows}): {reason}")
    if bad > _MAX_CORRUPT_REPORTED:
        problems.append(f"{name}: {bad - _MAX_CORRUPT_REPORTED} more corrupt chunks")
    return read


def _try_read(
    array: zarr.Array, start: int, stop: int, unreadable: _Unreadable
) -> Exception | None:
    """None when rows ``start:stop`` read and decode, else why not: a decoding error, or
    a :class:`RemoteReadError` (counted by ``unreadable``)."""
    try:
        array[start:stop]
    except RemoteReadError as exc:
        unreadable.failed(exc)
        return exc
    except (ValueError, RuntimeError) as exc:
        unreadable.succeeded()
        return exc
    unreadable.succeeded()
    return None


def _unreadable(name: str, rows: str, number: int, unit: str, exc: RemoteReadError) -> str:
    return f"{name}: {rows} ({unit} {number}): cannot be read from {exc.url}: {exc.reason}"


def _check_label_values(array: zarr.Array, name: str, problems: list[str]) -> None:
    shard_rows = array.shards[0] if array.shards else array.chunks[0]
    for start in range(0, array.shape[0], shard_rows):
        try:
            block = np.asarray(array[start : start + shard_rows])
        except (ValueError, RuntimeError, RemoteReadError):
            continue  # reported by the checksum read
        if block.size and int(block.max()) > 3:
            frame = start + int(np.argmax(block.reshape(block.shape[0], -1).max(axis=1) > 3))
            problems.append(
                f"{name}: frame {frame} holds state {int(block.max())}, not a label state (0..3)"
            )
            return


def _check_consolidated(path: Path) -> list[str]:
    """Local datasets: the consolidated metadata must match the nodes on disk."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ZarrUserWarning)
        group = zarr.open_group(
            LocalStore(path, read_only=True), mode="r", zarr_format=3, use_consolidated=True
        )
        consolidated = group.metadata.consolidated_metadata
        if consolidated is None:
            return [
                "zarr.json: no consolidated metadata; run rdbev_data.store.consolidate() on the dataset"
            ]
        stored = {k: _comparable(v) for k, v in consolidated.flattened_metadata.items()}
        live_root = zarr.open_group(
            TempHidingStore(LocalStore(path, read_only=True)),
            mode="r",
            zarr_format=3,
            use_consolidated=False,
        )
        actual = {k: _comparable(v.metadata) for k, v in live_root.members(max_depth=None)}
    missing = sorted(set(actual) - set(stored))
    gone = sorted(set(stored) - set(actual))
    changed = sorted(k for k in set(actual) & set(stored) if actual[k] != stored[k])
    if not (missing or gone or changed):
        return []
    example = (missing or gone or changed)[0]
    return [
        f"zarr.json: consolidated metadata is stale ({len(missing)} nodes missing, {len(gone)} gone, "
        f"{len(changed)} changed, e.g. {example!r}); run rdbev_data.store.consolidate() on the dataset"
    ]


def _comparable(metadata: Any) -> str:
    data = metadata.to_dict()
    data.pop("consolidated_metadata", None)
    return json.dumps(data, sort_keys=True, default=str)
