"""The predictions store (format "rdbev-predictions" 1.0): per-frame occupancy probabilities.

Layout (Zarr v3)::

    PREDS.zarr/                     attributes["rdbev_predictions"]: the record below
      sequences/<sequence_id>/      attributes: n_frames, split, complete
        prob                        float16 | float32 (n, H, W) in [0, 1], dims (frame, x, y)

The record holds ``format``, ``format_version``, ``dataset_id`` (the dataset's
``record["dataset_id"]``), ``res`` (label key like "0.5"), ``grid``
(:meth:`GridSpec.to_dict`), ``producer`` (who made the numbers, e.g.
``{"kind": "baseline", "name": "range-energy", "params": {...}}`` or
``{"kind": "model", "checkpoint_sha256": ..., "config": {...}}``), ``split`` (the split
the written sequences belong to: "train", "val" or "mixed"), ``dtype``, ``sequences``
and ``complete`` (set when the writer closed cleanly) and ``toolkit_version``.

``prob`` is chunked one frame per chunk and sharded 64 frames per shard (one shard
never spans two sequences), each chunk and shard index with a crc32c checksum.  A
sequence is written under a temporary name (``sequences/.tmp-<id>-<token>``, one per
attempt) and renamed into place only when all its frames are in, so an interrupted run
never leaves a sequence that looks complete; readers ignore names starting with ".".
Closing the writer consolidates the metadata into the root ``zarr.json``, so a store
served over HTTP or S3 opens like a dataset (:class:`~rdbev_data.store.Location`: a
few requests, whole-file reads from servers without range support) and needs no
directory listing.  The temporary names, the rename into place and the codecs are the
store's (:func:`~rdbev_data.store.temp_name`, :func:`~rdbev_data.store.publish`,
:func:`~rdbev_data.store.sharding_codec`), so a dataset and a predictions store are
written the same way.

Sequences can be written by independent tasks (:mod:`rdbev_data.parallel`): the
coordinator's :class:`PredictionWriter` creates the store and the record and hands out
one picklable :class:`SequenceTarget` per sequence; a task writes that whole group with
:func:`write_sequence_group`; the coordinator counts it with
:meth:`PredictionWriter.mark_written` and finishes the record on close.  A retried
task writes a fresh temporary group and keeps a group an earlier attempt completed (a
sequence is never written twice); temporary groups of failed attempts are removed when
the writer closes, after every task has ended, so no attempt deletes another's files
while it may still be writing.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import ZstdCodec
from zarr.storage import LocalStore

from .. import __version__
from ..config import GridSpec, format_res
from ..errors import DatasetError, DatasetNotFoundError, EvalError
from ..store import (
    Location,
    RemoteReadError,
    consolidate,
    is_url,
    local_path,
    publish,
    read_node_attrs,
    remove_dead_leftovers,
    remove_tree,
    sharding_codec,
    temp_name,
)

__all__ = [
    "PREDICTIONS_FORMAT",
    "PREDICTIONS_FORMAT_VERSION",
    "Predictions",
    "PredictionWriter",
    "SequenceTarget",
    "method_name",
    "open_predictions",
    "write_sequence_group",
]

PREDICTIONS_FORMAT = "rdbev-predictions"
PREDICTIONS_FORMAT_VERSION = "1.0"
_SUPPORTED_MAJOR = 1
ATTR_KEY = "rdbev_predictions"
SEQUENCES = "sequences"
PROB = "prob"
PROB_DIMS = ("frame", "x", "y")
FRAMES_PER_SHARD = 64
_DTYPES = ("float16", "float32")
_GRID_FIELDS = ("res_m", "x_min_m", "x_max_m", "y_min_m", "y_max_m")


class PredictionWriter:
    """Write a predictions store for ``dataset`` on ``grid``, one sequence at a time.

    Use as a context manager; :meth:`write_sequence` takes every frame of one sequence
    (float (H, W) probabilities, in the dataset's frame order).  For tasks in other
    processes, :meth:`target` gives what :func:`write_sequence_group` needs and
    :meth:`mark_written` counts the group once the task is done.  ``split`` is recorded
    as given, or inferred from the sequences written.  An existing store at ``path`` is
    replaced only with ``overwrite`` (and only if it is a predictions store).
    """

    def __init__(
        self,
        path: str | Path,
        dataset: Any,
        grid: GridSpec,
        producer: dict[str, Any],
        dtype: str = "float16",
        overwrite: bool = False,
        *,
        split: str | None = None,
    ) -> None:
        if is_url(path):
            raise EvalError(f"{path}: predictions can only be written to a local path")
        if str(np.dtype(dtype)) not in _DTYPES:
            raise EvalError(f"dtype {dtype!r} is not supported; use one of {_DTYPES}")
        if not isinstance(producer, dict) or "kind" not in producer:
            raise EvalError(f"producer {producer!r} must be a dict with a 'kind' entry")
        try:
            json.dumps(producer)
        except (TypeError, ValueError) as exc:
            raise EvalError(
                f"producer is not JSON-serialisable ({exc}); use plain values"
            ) from None
        self.path = local_path(path, "write predictions to")
        self.grid = grid
        self.dtype = str(np.dtype(dtype))
        self._split = split
        self._infos = {info.id: info for info in dataset.sequences()}
        self._written: dict[str, str] = {}
        self._closed = False
        _prepare_path(self.path, overwrite)
        self.record: dict[str, Any] = {
            "format": PREDICTIONS_FORMAT,
            "format_version": PREDICTIONS_FORMAT_VERSION,
            "dataset_id": dataset.record.get("dataset_id"),
            "res": format_res(grid.res_m),
            "grid": grid.to_dict(),
            "producer": producer,
            "split": split,
            "dtype": self.dtype,
            "sequences": 0,
            "complete": False,
            "toolkit_version": __version__,
        }
        self._root = zarr.open_group(str(self.path), mode="w-", attributes={ATTR_KEY: self.record})
        self._root.create_group(SEQUENCES)

    def __enter__(self) -> PredictionWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()

    @property
    def written(self) -> list[str]:
        """Ids of the sequences written so far."""
        return list(self._written)

    def write_sequence(self, seq_id: str, probs: Iterable[np.ndarray]) -> int:
        """Write all frames of ``seq_id``; returns the number of frames written."""
        n_frames = write_sequence_group(self.target(seq_id), probs)
        self._written[seq_id] = self._infos[seq_id].split
        return n_frames

    def target(self, seq_id: str) -> SequenceTarget:
        """What a task needs to write the group of ``seq_id`` (see :func:`write_sequence_group`)."""
        info = self._unwritten(seq_id)
        seq_dir = self.path / SEQUENCES / seq_id
        if seq_dir.exists():
            raise EvalError(f"{seq_dir}: exists already; write to a new predictions store")
        return SequenceTarget(
            str(self.path.absolute()),
            seq_id,
            int(info.n_frames),
            str(info.split),
            self.grid,
            self.dtype,
        )

    def mark_written(self, seq_id: str) -> None:
        """Count the group of ``seq_id`` that a task wrote with :func:`write_sequence_group`."""
        info = self._unwritten(seq_id)
        seq_dir = self.path / SEQUENCES / seq_id
        if not _is_complete(seq_dir, int(info.n_frames)):
            raise EvalError(
                f"{seq_dir}: no complete group of {info.n_frames} frames; the task writing "
                f"sequence {seq_id!r} did not finish"
            )
        self._written[seq_id] = info.split

    def _unwritten(self, seq_id: str) -> Any:
        """The dataset's info of ``seq_id``, which this open writer has not written yet."""
        if self._closed:
            raise EvalError(f"{self.path}: writer is closed")
        info = self._infos.get(seq_id)
        if info is None:
            raise EvalError(
                f"sequence {seq_id!r} is not in the dataset; it has {sorted(self._infos)[:10]!r}"
            )
        if seq_id in self._written:
            raise EvalError(f"{self.path}: sequence {seq_id!r} was already written")
        return info

    def close(self) -> None:
        """Record the split and sequence count, mark the store complete and consolidate
        its metadata (every task has ended: all groups are in)."""
        if self._closed:
            return
        remove_dead_leftovers(self.path / SEQUENCES)  # groups of failed attempts
        splits = sorted(set(self._written.values()))
        if self._split is None:
            self.record["split"] = splits[0] if len(splits) == 1 else "mixed"
        self.record["sequences"] = len(self._written)
        self.record["complete"] = True
        self._root.attrs[ATTR_KEY] = self.record
        consolidate(self.path)
        self._closed = True


@dataclass(frozen=True)
class SequenceTarget:
    """One sequence group of a predictions store, as a task writes it (picklable; made
    by :meth:`PredictionWriter.target`).  ``store`` is the store's absolute local path."""

    store: str
    seq_id: str
    n_frames: int
    split: str
    grid: GridSpec
    dtype: str


def write_sequence_group(target: SequenceTarget, probs: Iterable[np.ndarray]) -> int:
    """Write every frame of ``target.seq_id`` (float (H, W) probabilities in frame order)
    as its group of the store; returns the number of frames.

    The frames go to a temporary group of this attempt, renamed into place once all are
    in.  A group that an earlier attempt of the same task completed is kept as it is, so
    a retried task never writes a sequence twice.
    """
    sequences = Path(target.store) / SEQUENCES
    final = sequences / target.seq_id
    if _is_complete(final, target.n_frames):
        return target.n_frames
    # One name per attempt: attempts of one task may run at once in one process.
    tmp_name = temp_name(target.seq_id, uuid.uuid4().hex[:12])
    tmp = sequences / tmp_name
    try:
        _write_frames(target, f"{SEQUENCES}/{tmp_name}", probs)
        try:
            publish(tmp, final, replace=False)
        except DatasetError:
            if not _is_complete(final, target.n_frames):
                raise
            remove_tree(tmp)  # a concurrent attempt of this task finished first
    except BaseException:
        remove_tree(tmp, ignore_errors=True)
        raise
    return target.n_frames


def _write_frames(target: SequenceTarget, group_path: str, probs: Iterable[np.ndarray]) -> None:
    shape = target.grid.shape
    seq_id, n_frames = target.seq_id, target.n_frames
    group = zarr.open_group(
        LocalStore(target.store),
        path=group_path,
        mode="w-",
        zarr_format=3,
        attributes={"n_frames": n_frames, "split": target.split, "complete": False},
    )
    array = group.create_array(
        PROB,
        shape=(n_frames, *shape),
        dtype=target.dtype,
        chunks=(FRAMES_PER_SHARD, *shape),
        serializer=sharding_codec((1, *shape), [ZstdCodec(level=3)]),
        compressors=None,
        fill_value=0,
        dimension_names=PROB_DIMS,
    )
    block = np.empty((FRAMES_PER_SHARD, *shape), dtype=target.dtype)
    filled = 0
    count = 0
    for frame in probs:
        if count >= n_frames:
            raise EvalError(f"sequence {seq_id!r}: more than its {n_frames} frames were given")
        block[filled] = _check_frame(frame, shape, seq_id, count)
        filled += 1
        count += 1
        if filled == FRAMES_PER_SHARD:
            array[count - filled : count] = block
            filled = 0
    if count != n_frames:
        raise EvalError(
            f"sequence {seq_id!r}: {count} prediction frames given, the dataset has {n_frames}"
        )
    if filled:
        array[count - filled : count] = block[:filled]
    group.attrs["complete"] = True


def _is_complete(seq_dir: Path, n_frames: int) -> bool:
    """Whether ``seq_dir`` holds a finished group of ``n_frames`` frames."""
    attrs = read_node_attrs(seq_dir)
    return attrs is not None and attrs.get("complete") is True and attrs.get("n_frames") == n_frames


def _check_frame(frame: np.ndarray, shape: tuple[int, int], seq_id: str, index: int) -> np.ndarray:
    values = np.asarray(frame)
    where = f"sequence {seq_id!r} frame {index}"
    if values.shape != shape:
        raise EvalError(f"{where}: prediction shape {values.shape} != grid shape {shape}")
    if values.dtype.kind != "f":
        raise EvalError(f"{where}: predictions must be float, got {str(values.dtype)!r}")
    bad = ~((values >= 0) & (values <= 1))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise EvalError(
            f"{where} cell (row {row}, col {col}): prediction {values[row, col].item()!r} "
            "is not a probability in [0, 1]"
        )
    return values


def _prepare_path(path: Path, overwrite: bool) -> None:
    if not path.exists():
        return
    if not overwrite:
        raise EvalError(f"{path}: exists; pass overwrite=True (--overwrite) to replace it")
    if path.is_dir() and not any(path.iterdir()):
        path.rmdir()
        return
    try:
        record = zarr.open_group(str(path), mode="r").attrs.get(ATTR_KEY)
    except (FileNotFoundError, ValueError, zarr.errors.BaseZarrError):
        record = None
    if not isinstance(record, dict) or record.get("format") != PREDICTIONS_FORMAT:
        raise EvalError(f"{path}: exists and is not a predictions store; refusing to replace it")
    remove_tree(path)


class Predictions:
    """A predictions store opened for reading (see :func:`open_predictions`)."""

    def __init__(self, location: str, root: zarr.Group, record: dict[str, Any]) -> None:
        self.location = location
        self.record = record
        self._root = root
        grid = record.get("grid")
        try:
            self.grid = GridSpec(**{k: float(grid[k]) for k in _GRID_FIELDS})  # type: ignore[index]
        except (TypeError, KeyError, ValueError):
            raise EvalError(f"{location}: predictions record has no valid grid: {grid!r}") from None

    @property
    def producer(self) -> dict[str, Any]:
        return dict(self.record.get("producer") or {})

    @property
    def dataset_id(self) -> str | None:
        return self.record.get("dataset_id")

    @property
    def res(self) -> str:
        return format_res(self.grid.res_m)

    @property
    def split(self) -> str | None:
        return self.record.get("split")

    @property
    def dtype(self) -> str:
        """Score dtype of the store ("float16" or "float32")."""
        dtype = self.record.get("dtype")
        if dtype not in _DTYPES:
            raise EvalError(
                f"{self.location}: predictions record has dtype {dtype!r}, not one of {_DTYPES}"
            )
        return str(dtype)

    @property
    def complete(self) -> bool:
        return bool(self.record.get("complete"))

    def sequence_ids(self) -> list[str]:
        """Ids of the completely written sequences, sorted."""
        if SEQUENCES not in self._root:
            return []
        group = self._root[SEQUENCES]
        return sorted(k for k in group.group_keys() if not k.startswith("."))  # type: ignore[union-attr]

    def probs(self, seq_id: str) -> zarr.Array:
        """float (n, H, W) probabilities of ``seq_id`` (a lazy Zarr array)."""
        if seq_id.startswith(".") or seq_id not in self.sequence_ids():
            raise EvalError(
                f"{self.location}: no predictions for sequence {seq_id!r}; "
                f"it holds {self.sequence_ids()[:10]!r}"
            )
        array = self._root[f"{SEQUENCES}/{seq_id}/{PROB}"]
        if not isinstance(array, zarr.Array):
            raise EvalError(f"{self.location}: sequences/{seq_id}/{PROB} is not an array")
        return array


def open_predictions(
    path: str | Path, storage_options: dict[str, Any] | None = None
) -> Predictions:
    """Open a predictions store written by :class:`PredictionWriter`: a local path, or a
    URL read through fsspec with ``storage_options`` (ignored for a local path, so one set
    of options can serve a remote dataset and local predictions).

    Local stores are read from their metadata files, so stores written before the
    metadata was consolidated still open; remote ones from the consolidated metadata.
    """
    location = str(path)
    remote = is_url(location)
    root = _open_root(Location(location, storage_options if remote else None), location)
    record = root.attrs.get(ATTR_KEY)
    if not isinstance(record, dict) or record.get("format") != PREDICTIONS_FORMAT:
        raise EvalError(f"{location}: a Zarr group but not an rdbev predictions store")
    version = str(record.get("format_version", ""))
    if version.split(".")[0] != str(_SUPPORTED_MAJOR):
        raise EvalError(
            f"{location}: predictions format version {version!r} is not supported "
            f"(this toolkit reads {_SUPPORTED_MAJOR}.x); upgrade rdbev"
        )
    return Predictions(location, root, dict(record))


def _open_root(handle: Location, location: str) -> zarr.Group:
    """The root group behind ``handle``; access and storage-option errors pass through."""
    try:
        handle.store()
    except DatasetNotFoundError:
        raise _not_found(location) from None
    try:
        return handle.root()
    except DatasetNotFoundError:
        raise _not_found(location) from None
    except RemoteReadError:
        raise
    except DatasetError:
        if handle.is_remote:
            raise EvalError(
                f"{location}: the predictions store has no consolidated metadata (written "
                "by an older rdbev), so its sequences cannot be found remotely; run "
                "rdbev_data.store.consolidate() on the local original and upload its "
                "zarr.json again, or rewrite the store"
            ) from None
        raise EvalError(f"{location}: a Zarr group but not an rdbev predictions store") from None


def _not_found(location: str) -> EvalError:
    return EvalError(
        f"{location}: no predictions store here; write one with `rdbev baselines` "
        "or `rdbev predict`"
    )


_BASELINE_NAMES = {
    "random-prior": "Random prior",
    "range-energy": "Range-energy projection",
    "beamform": "Beamform",
    "cell-prior": "Cell prior",
}


def method_name(producer: dict[str, Any]) -> str:
    """Table row name of a producer: its ``"name"`` ("random-prior" -> "Random prior";
    the beamform baseline with its chirps, "Beamform (A+B)"), or "Model <first 8 hex of
    checkpoint_sha256>" for an unnamed model."""
    name = producer.get("name")
    if isinstance(name, str) and name:
        text = _BASELINE_NAMES.get(name, name)
        chirps = (producer.get("params") or {}).get("chirps") if name == "beamform" else None
        if isinstance(chirps, list) and chirps:
            text += f" ({'+'.join(map(str, chirps))})"  # "Beamform (A+B)"
        return text
    sha = producer.get("checkpoint_sha256")
    if isinstance(sha, str) and sha:
        return f"Model {sha[:8]}"
    return str(producer.get("kind", "unknown"))
