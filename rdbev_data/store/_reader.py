"""Reading a dataset: :func:`open_dataset`, :class:`Dataset`, :class:`SequenceReader`.

Readers are lazy and fork-safe: a :class:`Dataset` or :class:`SequenceReader` holds a
location, not an open store; zarr arrays are opened on first use and reopened in a new
process (after ``fork`` in DataLoader workers, or after unpickling with ``spawn``).
Local datasets are read from their zarr metadata directly, so labels written since
the last :func:`consolidate` are visible; remote ones from the consolidated metadata.
Single cube and label frames of local datasets are read past zarr-python
(``_direct``: the same bytes, a fraction of the time).  Every read checks crc32c
checksums; a mismatch is a :class:`DatasetCorruptError` naming the array and frame.  Sizes in records are checked against :data:`LIMITS`
before anything is allocated.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import zarr

from ..config import RigConfig, rig_from_dict
from ..errors import ConfigError, DatasetError, LabelError
from ._checked import CheckedArray, corrupt_error, get_array
from ._direct import FrameArray, FrameSource, RowSource, frame_source, row_source
from ._index import index_problems, read_index
from ._layout import (
    EXTRA,
    INDEX_FILE,
    LABEL_STATE,
    LABELS,
    LIMITS,
    POINT_FIELDS,
    SEQUENCES,
    check_cube_shape,
    parse_label_key,
    parse_sequence_id,
)
from ._records import check_root_record
from ._remote import Location
from ._schemas import schema_problems

__all__ = ["Dataset", "SequenceInfo", "SequenceReader", "open_dataset"]


@dataclass(frozen=True)
class SequenceInfo:
    """A sequence as the root record lists it."""

    id: str
    split: str
    n_frames: int
    source: str


def open_dataset(location: str | Path, storage_options: dict[str, Any] | None = None) -> Dataset:
    """Open the dataset at a local path or URL (``http(s)://``, ``s3://``, ... via
    fsspec, with ``storage_options`` for the back-end, e.g. ``{"anon": True}``).

    Raises :class:`DatasetNotFoundError` when nothing is there and
    :class:`DatasetError` when it is not a finalized rdbev dataset this version reads.
    """
    handle = Location(location, storage_options)
    root = handle.root()
    record = check_root_record(dict(root.attrs), handle.location)
    problems = schema_problems(record, "dataset", "dataset record")
    if problems:
        raise DatasetError(
            f"{handle.location}: the dataset record is malformed ({problems[0]}); "
            "run `rdbev validate` for every problem"
        )
    return Dataset(handle, record)


class Dataset:
    """A finalized rdbev dataset (format 1.x).  See :func:`open_dataset`."""

    def __init__(self, handle: Location, record: dict[str, Any]) -> None:
        self._handle = handle
        self.record = record
        self._infos = {
            parse_sequence_id(s["id"]): SequenceInfo(
                s["id"], s["split"], int(s["n_frames"]), s["source"]
            )
            for s in record["sequences"]
        }
        if len(self._infos) != len(record["sequences"]):
            raise DatasetError(f"{handle.location}: the dataset record lists a sequence twice")
        self._index: pa.Table | None = None

    def __repr__(self) -> str:
        return f"Dataset({self.location!r}, sequences={len(self._infos)}, frames={self.n_frames})"

    @property
    def location(self) -> str:
        return self._handle.location

    @property
    def storage_options(self) -> dict[str, Any]:
        return dict(self._handle.storage_options)

    @property
    def format_version(self) -> str:
        return str(self.record["format_version"])

    @property
    def dataset_id(self) -> str:
        return str(self.record["dataset_id"])

    @property
    def n_frames(self) -> int:
        return sum(info.n_frames for info in self._infos.values())

    @functools.cached_property
    def rig(self) -> RigConfig:
        try:
            return rig_from_dict(self.record["rig"], where=f"{self.location} (dataset record rig)")
        except ConfigError as exc:
            raise DatasetError(
                f"{exc}; the dataset may come from a newer rdbev: upgrade rdbev"
            ) from None

    def sequences(self, split: str | None = None) -> list[SequenceInfo]:
        """Sequences in id order, all or those of ``split``."""
        return [
            info for _, info in sorted(self._infos.items()) if split is None or info.split == split
        ]

    def splits(self) -> dict[str, int]:
        """Frames per split."""
        out: dict[str, int] = {}
        for info in self._infos.values():
            out[info.split] = out.get(info.split, 0) + info.n_frames
        return dict(sorted(out.items()))

    def sequence(self, seq_id: str) -> SequenceReader:
        parse_sequence_id(seq_id)
        info = self._infos.get(seq_id)
        if info is None:
            known = ", ".join(sorted(self._infos)[:10])
            raise DatasetError(f"{self.location}: no sequence {seq_id!r}; known sequences: {known}")
        return SequenceReader(self._handle, info)

    def index(self) -> pa.Table:
        """``index.parquet`` as a pyarrow Table (one row per frame)."""
        if self._index is None:
            table = read_index(self._handle.read_bytes(INDEX_FILE), self.location)
            problems = index_problems(table)
            if problems:
                raise DatasetError(f"{self.location}: {problems[0]}; run `rdbev validate`")
            self._index = table
        return self._index

    def label_resolutions(self) -> list[str]:
        """Resolutions (keys like "0.35") whose labels are complete in every sequence."""
        common: set[str] | None = None
        for seq_id in sorted(self._infos):
            present = set(self.sequence(seq_id).label_resolutions())
            common = present if common is None else common & present
            if not common:
                return []
        return sorted(common or (), key=float)

    def label_coverage(self) -> dict[str, int]:
        """Resolution -> number of sequences with complete labels at it."""
        counts: dict[str, int] = {}
        for seq_id in sorted(self._infos):
            for key in self.sequence(seq_id).label_resolutions():
                counts[key] = counts.get(key, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: float(kv[0])))


def _scalar_array(
    rel: str, dtype: type[np.generic], doc: str
) -> functools.cached_property[np.ndarray]:
    """A cached property of :class:`SequenceReader`: the per-frame array ``rel`` read
    whole as ``dtype`` (n,)."""

    def read(self: SequenceReader) -> np.ndarray:
        return self._scalars(rel, dtype)

    read.__doc__ = f"{np.dtype(dtype).name} (n,): {doc}."
    return functools.cached_property(read)


class SequenceReader:
    """One sequence; arrays open lazily (see the module docstring on processes).

    Time arrays are int64 ns; ``cube(i)`` is int16 (chirp, rx, range, doppler, 2);
    ``points(i)`` float32 (N, 4) x, y, z, intensity in the LiDAR frame.
    """

    def __init__(self, handle: Location, info: SequenceInfo) -> None:
        self._handle = handle
        self.info = info
        self.id = info.id
        self.split = info.split
        self.source = info.source
        self.n_frames = info.n_frames
        self._pid = -1
        self._arrays: dict[str, zarr.Array] = {}
        self._sources: dict[str, FrameSource | None] = {}
        self._points_source: RowSource | None | bool = False  # False: not looked up yet

    def __repr__(self) -> str:
        return f"SequenceReader({self.id!r}, split={self.split!r}, n_frames={self.n_frames})"

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_pid"], state["_arrays"], state["_sources"] = -1, {}, {}
        state["_points_source"] = False
        return state

    @property
    def path(self) -> str:
        return f"{SEQUENCES}/{self.id}"

    def _node(self, rel: str) -> Any:
        if self._pid != os.getpid():
            self._pid, self._arrays, self._sources = os.getpid(), {}, {}
            self._points_source = False
        try:
            return self._handle.root()[f"{self.path}/{rel}" if rel else self.path]
        except KeyError:
            raise DatasetError(
                f"{self._handle.location}: {self.path}/{rel} is missing; run `rdbev validate`"
            ) from None

    def array(self, rel: str) -> zarr.Array:
        """The zarr array at ``rel`` in the sequence group (e.g. "radar/cube")."""
        if self._pid != os.getpid() or rel not in self._arrays:
            node = self._node(rel)
            if not isinstance(node, zarr.Array):
                raise DatasetError(f"{self._handle.location}: {self.path}/{rel} is not an array")
            self._check_length(rel, node)
            self._arrays[rel] = node
        return self._arrays[rel]

    def _check_length(self, rel: str, array: zarr.Array) -> None:
        n = self.n_frames
        expected = {"lidar/points": None, "lidar/offsets": n + 1}.get(rel, n)
        if expected is not None and array.shape[0] != expected:
            raise DatasetError(
                f"{self._handle.location}: {self.path}/{rel} has {array.shape[0]} rows, expected "
                f"{expected} for {n} frames; run `rdbev validate`"
            )
        if rel == "radar/cube":
            check_cube_shape(
                tuple(array.shape[1:]), f"{self._handle.location}: {self.path}/radar/cube"
            )
        elif array.shape[1:] != ((len(POINT_FIELDS),) if rel == "lidar/points" else ()):
            # a hostile row shape must not turn one frame's read into gigabytes
            raise DatasetError(
                f"{self._handle.location}: {self.path}/{rel} has shape {array.shape!r}, "
                f"expected {'(P, 4)' if rel == 'lidar/points' else '(n,)'}; run `rdbev validate`"
            )

    @functools.cached_property
    def attrs(self) -> dict[str, Any]:
        """The sequence record (group attributes)."""
        return dict(self._node("").attrs)

    def _scalars(self, rel: str, dtype: Any) -> np.ndarray:
        return CheckedArray(self.array(rel), self._handle.location, f"{self.path}/{rel}")[:].astype(
            dtype
        )

    radar_time_ns = _scalar_array("radar/time_ns", np.int64, "radar frame times used for sync")
    lidar_time_ns = _scalar_array("lidar/time_ns", np.int64, "LiDAR scan times")
    radar_sensor_time = _scalar_array("radar/sensor_time", np.uint64, "sensor timestamps as sent")
    radar_frame_counter = _scalar_array("radar/frame_counter", np.uint32, "radar frame counters")

    @functools.cached_property
    def lidar_offsets(self) -> np.ndarray:
        """int64 (n + 1,): frame i is ``points[offsets[i]:offsets[i+1]]``."""
        offsets = self._scalars("lidar/offsets", np.int64)
        total = self.array("lidar/points").shape[0]
        counts = np.diff(offsets)
        if offsets[0] != 0 or offsets[-1] != total or (counts < 0).any():
            raise DatasetError(
                f"{self._handle.location}: {self.path}/lidar/offsets are not 0..{total} "
                "non-decreasing; run `rdbev validate`"
            )
        if counts.size and counts.max() > LIMITS.points_per_frame:
            raise DatasetError(
                f"{self._handle.location}: {self.path} has a frame of {int(counts.max())} points, "
                f"more than the limit {LIMITS.points_per_frame}"
            )
        return offsets

    def cube(self, i: int) -> np.ndarray:
        """int16 (chirp, rx, range, doppler, 2) of frame ``i``."""
        return self.cube_array().frame(self._frame(i))

    def cubes(self, start: int, stop: int) -> np.ndarray:
        """int16 (stop - start, chirp, rx, range, doppler, 2)."""
        if not 0 <= start <= stop <= self.n_frames:
            raise IndexError(
                f"frames {start}..{stop} out of range for {self.n_frames} frames of {self.id!r}"
            )
        return self.cube_array()[start:stop]

    def cube_array(self) -> FrameArray:
        """All cubes as a lazily read (n, chirp, rx, range, doppler, 2) array; single
        frames of local datasets are read directly (see ``_direct``)."""
        return self._frame_array("radar/cube", self.array("radar/cube"))

    def _frame_array(self, rel: str, array: zarr.Array) -> FrameArray:
        if rel not in self._sources:
            self._sources[rel] = frame_source(array)
        return FrameArray(array, self._handle.location, f"{self.path}/{rel}", self._sources[rel])

    def points(self, i: int) -> np.ndarray:
        """float32 (N, 4) x, y, z, intensity of LiDAR frame ``i``.  In a local dataset
        the points are read directly (``_direct.RowSource``): reading frame after frame
        decodes each stored chunk once."""
        i = self._frame(i)
        start, stop = int(self.lidar_offsets[i]), int(self.lidar_offsets[i + 1])
        array = self.array("lidar/points")
        if self._points_source is False:
            self._points_source = row_source(array)
        source = self._points_source
        try:
            if isinstance(source, RowSource):
                return source.read(start, stop)
            return np.asarray(array[start:stop])
        except (ValueError, RuntimeError) as exc:  # CorruptChunkError is a ValueError
            raise corrupt_error(
                self._handle.location, f"{self.path}/lidar/points", f"frame {i}", exc
            ) from None

    @property
    def extra_names(self) -> list[str]:
        """Names of the per-frame extra values (``extra/<name>``)."""
        extra = self.attrs.get("extra", {})
        return sorted(extra) if isinstance(extra, dict) else []

    def extra(self, name: str) -> np.ndarray:
        """The per-frame extra values ``name`` (n,)."""
        if name not in self.extra_names:
            raise DatasetError(
                f"sequence {self.id!r} has no extra {name!r}; it has {self.extra_names!r}"
            )
        return CheckedArray(
            self.array(f"{EXTRA}/{name}"), self._handle.location, f"{self.path}/{EXTRA}/{name}"
        )[:]

    def label_resolutions(self) -> list[str]:
        """Keys of the complete label sets of this sequence, finest first."""
        try:
            group = self._node(LABELS)
        except DatasetError:
            return []
        keys = []
        for name, child in group.groups():
            try:
                key = parse_label_key(name, strict=True)
            except LabelError:
                continue
            if child.attrs.get("complete") is True:
                keys.append(key)
        return sorted(keys, key=float)

    def label_attrs(self, res: str | float) -> dict[str, Any]:
        """The label record (config, grid, stats) at resolution ``res``."""
        return dict(self._label_group(res).attrs)

    def labels(self, res: str | float) -> FrameArray:
        """uint8 (n, H, W) label states at ``res`` (0 outside HFOV, 1 unknown, 2 free,
        3 occupied), read lazily (single frames of local datasets directly);
        :class:`LabelError` when there are none.  The array is looked up once per
        reader and process, then reused."""
        key = parse_label_key(res)
        rel = f"{LABELS}/{key}/{LABEL_STATE}"
        if self._pid == os.getpid() and rel in self._arrays:
            return self._frame_array(rel, self._arrays[rel])
        group = self._label_group(key)
        state = get_array(group, LABEL_STATE, f"{self._handle.location}: {group.path}")
        shape = tuple(state.shape)
        limit = LIMITS.grid_cells_per_axis
        if (
            len(shape) != 3
            or shape[0] != self.n_frames
            or not all(0 < d <= limit for d in shape[1:])
        ):
            raise DatasetError(
                f"{self._handle.location}: {group.path}/state has shape {shape!r}, expected "
                f"({self.n_frames}, H, W) with H, W <= {limit}; run `rdbev validate`"
            )
        self._arrays[rel] = state
        self._sources.pop(rel, None)
        return self._frame_array(rel, state)

    def _label_group(self, res: str | float) -> zarr.Group:
        key = parse_label_key(res)
        if key not in self.label_resolutions():
            raise LabelError(
                f"no labels at resolution {key!r} for sequence {self.id!r}; "
                f"run `rdbev labels DATASET --res {key}`"
            )
        group: zarr.Group = self._node(f"{LABELS}/{key}")
        return group

    def _frame(self, i: int) -> int:
        if not isinstance(i, int | np.integer) or isinstance(i, bool):
            raise TypeError(f"frame index must be an int, got {i!r}")
        j = int(i) + (self.n_frames if i < 0 else 0)
        if not 0 <= j < self.n_frames:
            raise IndexError(f"frame {i} out of range for {self.n_frames} frames of {self.id!r}")
        return j
