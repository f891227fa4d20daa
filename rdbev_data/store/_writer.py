"""Writing a dataset: :class:`DatasetWriter` and its per-sequence :class:`SequenceWriter`.

A sequence is written frame by frame under ``sequences/.tmp-<id>-<pid>``, one whole
shard per array at a time, and renamed to ``sequences/<id>`` only when its context
manager exits cleanly; on an exception the temporary group is removed.  So an
interrupted ingest never leaves a half sequence that looks valid, and a rerun skips
:meth:`DatasetWriter.completed_sequences` and redoes the rest.

Replacing sequences (``ingest --append --replace``) keeps the old ones in place until
:meth:`DatasetWriter.finalize`: the run's sequences are written to a staging folder
``.tmp-replace-<pid>/`` (hidden from readers and from the consolidated metadata),
and finalize swaps them in as one commit.  It first writes a journal
(``.tmp-replace-<pid>/commit.json``: the new root record and the sequences to move),
then swaps each staged sequence with the old one (one ``renameat2`` exchange where the
filesystem allows, else two renames), moves the new index into place and writes the
root record.  A crash before the journal leaves the old dataset as it was; after it,
the next :class:`DatasetWriter` opened on the dataset (a rerun) finishes the commit
before anything else.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.storage import LocalStore

from .. import __version__
from ..config import RigConfig, SplitConfig, SyncConfig
from ..errors import DatasetError
from ._appender import ShardAppender
from ._checked import attrs_of, get_array
from ._fsops import (
    STAGED_MARK,
    consolidate,
    held_by_other_writer,
    mark_owner,
    move_in,
    names_path,
    publish,
    read_node_attrs,
    remove_dead_leftovers,
    remove_stale_partials,
    remove_tree,
    write_json,
)
from ._index import sequence_rows, write_index
from ._layout import (
    EXTRA_DTYPES,
    FORMAT_NAME,
    FORMAT_VERSION,
    INDEX_FILE,
    LIMITS,
    OLD_PREFIX,
    POINT_FIELDS,
    SEQUENCE_ARRAYS,
    SEQUENCES,
    TEMP_PREFIX,
    ArrayLayout,
    check_cube_shape,
    extra_layout,
    parse_sequence_id,
    temp_name,
)
from ._records import ROOT_KEY, new_root_record, now_iso, plain_json
from ._remote import local_path
from ._schemas import schema_problems

__all__ = ["DatasetWriter", "SequenceWriter", "create_array"]

_EXTRA_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")
_COMPARED = ("rig", "sync", "split", "sources")
_SPLIT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
_STAGING = "replace"
_JOURNAL = "commit.json"


def create_array(
    group: zarr.Group, layout: ArrayLayout, length: int, row_shape: tuple[int, ...], **attrs: Any
) -> zarr.Array:
    """An empty (capacity ``length``) array of ``layout`` in ``group``."""
    chunks, shards = layout.chunks_and_shards(row_shape)
    return group.create_array(
        layout.path,
        shape=(length, *row_shape),
        dtype=layout.dtype,
        chunks=shards,
        serializer=layout.serializer(row_shape),
        compressors=None,
        filters=None,
        fill_value=0,
        dimension_names=list(layout.dims),
        attributes=attrs or None,
    )


class DatasetWriter:
    """Writes (or resumes writing) the dataset at ``path``.

    An empty or missing ``path`` gets a new dataset.  An existing rdbev dataset is
    resumed when it was started with the same rig, sync, split and sources (its
    complete sequences are kept, temporary leftovers of dead writers removed), or
    replaced with ``overwrite=True``.  Any other existing content is refused, even
    with ``overwrite``: this writer never deletes what it did not write.

    The writer holds no open files, and can be copied to forked worker processes; each
    process may write different sequences at the same time.  ``removed_leftovers``
    lists the temporary nodes and ``.partial`` files of dead writers removed when it
    was opened.  Opening it
    first finishes the commit of a replace run that stopped half-way.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        rig: RigConfig,
        sync: SyncConfig,
        split: SplitConfig,
        sources: list[dict[str, Any]],
        overwrite: bool = False,
        append: bool = False,
    ) -> None:
        self.path = local_path(path, "write")
        self.rig = rig
        self._open: set[str] = set()
        self._replacing: frozenset[str] = frozenset()
        self._staging: Path | None = None
        record = new_root_record(rig=rig, sync=sync, split=split, sources=sources)
        existing = self._existing_record(overwrite and not append)
        if existing is None and append:
            raise DatasetError(
                f"{self.path}: no dataset to append to; drop --append to create a new one"
            )
        if existing is not None and append:
            _check_same_start(self.path, existing, record, keys=("rig",))
            # Appending keeps the dataset's sync and split settings and grows its sources.
            record["sync"], record["split"] = existing["sync"], existing["split"]
            known = {s["sha256"] for s in sources}
            record["sources"] = [s for s in existing["sources"] if s["sha256"] not in known]
            record["sources"] += sources
        elif existing is not None:
            _check_same_start(self.path, existing, record)
            record["dataset_id"] = existing.get("dataset_id", record["dataset_id"])
            record["created"] = existing.get("created", record["created"])
        self._record = record
        self.path.mkdir(parents=True, exist_ok=True)
        with names_path(self.path / "zarr.json"):
            root = zarr.open_group(LocalStore(self.path), mode="a", zarr_format=3)
            if not append and not (existing is not None and existing.get("complete") is True):
                # An append, or a rerun over a finalized dataset, leaves the finalized record
                # as it is until finalize(), so readers keep reading it meanwhile and a failed
                # or interrupted run changes nothing they see.
                root.attrs[ROOT_KEY] = record
            root.require_group(SEQUENCES)
        self.removed_leftovers = (
            remove_dead_leftovers(self.path / SEQUENCES)
            + remove_dead_leftovers(self.path, _STAGING)
            + remove_dead_leftovers(self.path, INDEX_FILE)
            + remove_stale_partials(self.path)
        )

    def _existing_record(self, overwrite: bool) -> dict[str, Any] | None:
        if not self.path.exists():
            return None
        if not self.path.is_dir():
            raise DatasetError(
                f"{self.path} exists and is not a folder; choose another output path"
            )
        if not any(self.path.iterdir()):
            return None
        attrs = read_node_attrs(self.path)
        record = (attrs or {}).get(ROOT_KEY)
        if not isinstance(record, dict) or record.get("format") != FORMAT_NAME:
            raise DatasetError(
                f"{self.path} exists, is not empty and is not an rdbev dataset; refusing to "
                "write there (even with overwrite): choose a new path or remove it yourself"
            )
        if overwrite:
            shutil.rmtree(self.path)
            return None
        if self._finish_commits():
            record = (read_node_attrs(self.path) or {}).get(ROOT_KEY)
            if not isinstance(record, dict):  # pragma: no cover - the commit wrote one
                raise DatasetError(f"{self.path}: no dataset record after finishing a replace")
        if str(record.get("format_version", "")).split(".")[0] != FORMAT_VERSION.split(".")[0]:
            raise DatasetError(
                f"{self.path} holds a dataset of format_version {record.get('format_version')!r}; "
                f"this rdbev writes {FORMAT_VERSION}: pass overwrite=True (rdbev ingest --overwrite) "
                "to replace it, or choose a new path"
            )
        return record

    def _finish_commits(self) -> bool:
        """Finish the commits of replace runs that stopped after writing their journal
        (see the module docstring); whether there was one."""
        finished = False
        for journal in sorted(self.path.glob(f"{TEMP_PREFIX}{_STAGING}-*/{_JOURNAL}")):
            staging = journal.parent
            if held_by_other_writer(staging):
                raise DatasetError(
                    f"{self.path}: another rdbev process is finishing a replace in it "
                    f"({staging.name}); wait for it to end, then rerun"
                )
            _finish_commit(self.path, staging)
            finished = True
        return finished

    def existing_splits(self) -> dict[str, str]:
        """Split of every complete sequence that already has one (appending keeps them)."""
        out = {}
        for seq_id in _complete_in(self.path / SEQUENCES):
            attrs = read_node_attrs(self.path / SEQUENCES / seq_id) or {}
            if isinstance(attrs.get("split"), str):
                out[seq_id] = attrs["split"]
        return out

    def sequence_sources(self) -> dict[str, str]:
        """``source`` attribute of every complete sequence."""
        out = {}
        for seq_id in _complete_in(self.path / SEQUENCES):
            attrs = read_node_attrs(self.path / SEQUENCES / seq_id) or {}
            out[seq_id] = str(attrs.get("source", ""))
        return out

    def replace_sequences(self, seq_ids: Collection[str]) -> None:
        """Replace the complete sequences ``seq_ids`` (``ingest --append --replace``).

        They stay as they are until :meth:`finalize`, and every sequence this writer
        writes from now on is staged; finalize swaps the staged ones in and drops the
        replaced ones that got no successor (see the module docstring).  Call it before
        writing sequences and before handing the writer to worker processes."""
        ids = frozenset(parse_sequence_id(seq_id) for seq_id in seq_ids)
        if not ids:
            return
        if self._staging is None:
            staging = self.path / temp_name(_STAGING)
            remove_tree(staging)
            mark_owner(staging)
            self._staging = staging
        self._replacing |= ids

    def completed_sequences(self) -> set[str]:
        """Ids of the sequences already complete (renamed into place) and not being
        replaced, and of those staged to replace them."""
        done = _complete_in(self.path / SEQUENCES) - self._replacing
        if self._staging is not None:
            done |= _complete_in(self._staging)
        return done

    def sequence_writer(
        self, seq_id: str, source: str, expected_frames: int | None = None
    ) -> SequenceWriter:
        """A context manager writing sequence ``seq_id`` (see :class:`SequenceWriter`)."""
        parse_sequence_id(seq_id)
        if not isinstance(source, str) or not source:
            raise DatasetError(
                f"sequence {seq_id!r}: source must be non-empty text, got {source!r}"
            )
        if expected_frames is not None and not (0 <= expected_frames <= LIMITS.frames_per_sequence):
            raise DatasetError(
                f"sequence {seq_id!r}: expected_frames {expected_frames!r} is out of range"
            )
        if seq_id in self._open:
            raise DatasetError(f"sequence {seq_id!r} is already being written by this writer")
        staged = self._staging is not None and (self._staging / seq_id).exists()
        if staged or (seq_id not in self._replacing and (self.path / SEQUENCES / seq_id).exists()):
            raise DatasetError(
                f"sequence {seq_id!r} is already complete in {self.path}; skip the ids in "
                "completed_sequences() when resuming"
            )
        return SequenceWriter(self, seq_id, source, expected_frames)

    def finalize(self, splits: dict[str, str], report: dict[str, Any]) -> None:
        """Write each sequence's split, ``index.parquet``, the root record and the
        consolidated metadata, swapping in the staged sequences of a replace.  ``splits``
        maps every id of :meth:`completed_sequences` to its split."""
        if self._open:
            raise DatasetError(
                f"cannot finalize while sequences {sorted(self._open)!r} are being written"
            )
        done = self.completed_sequences()
        missing = sorted(done - set(splits))
        unknown = sorted(set(splits) - done)
        if missing:
            raise DatasetError(f"finalize: no split given for the sequences {missing[:10]!r}")
        if unknown:
            raise DatasetError(
                f"finalize: splits name sequences that were never written: {unknown[:10]!r}"
            )
        for seq_id, split in splits.items():
            if not isinstance(split, str) or not _SPLIT_RE.match(split):
                raise DatasetError(
                    f"finalize: split {split!r} of sequence {seq_id!r} is not a split name "
                    "(letters, digits, '_', '-'), e.g. 'train'"
                )
        report_json = plain_json(report, "ingest report")
        if not isinstance(report_json, dict):
            raise DatasetError(
                f"finalize: the ingest report must be a dict, got {type(report).__name__}"
            )
        summaries: list[dict[str, Any]] = []
        index = (self._staging or self.path) / INDEX_FILE
        with names_path(index):
            frames = write_index(index, self._index_tables(splits, summaries))
        frames_per_split: dict[str, int] = {}
        for summary in summaries:
            frames_per_split[summary["split"]] = (
                frames_per_split.get(summary["split"], 0) + summary["n_frames"]
            )
        record = dict(self._record)
        record.update(
            complete=True,
            finalized=now_iso(),
            ingest_report=report_json,
            frames=frames,
            splits=dict(sorted(frames_per_split.items())),
            sequences=summaries,
        )
        problems = schema_problems(record, "dataset", "dataset record")
        if problems:
            raise DatasetError("finalize: " + "; ".join(problems[:5]))
        if self._staging is None:
            _write_root_record(self.path, record)
            consolidate(self.path)
        else:
            self._commit(record)
        self._record = record

    def _commit(self, record: dict[str, Any]) -> None:
        """Swap the staged sequences in (see the module docstring)."""
        staging = self._staging
        if staging is None:  # pragma: no cover - finalize calls it with staging only
            raise DatasetError("no replace to commit")
        moved = sorted(_complete_in(staging))
        for seq_id in moved:
            (staging / seq_id / STAGED_MARK).touch()
        journal = {"record": record, "sequences": moved, "removed": sorted(self._replacing)}
        write_json(staging / _JOURNAL, journal)
        _finish_commit(self.path, staging)
        self._staging, self._replacing = None, frozenset()

    def _node(self, seq_id: str) -> str:
        """Path of sequence ``seq_id``'s group relative to the dataset (staged or final)."""
        if self._staging is not None and (self._staging / seq_id).is_dir():
            return f"{self._staging.name}/{seq_id}"
        return f"{SEQUENCES}/{seq_id}"

    def _index_tables(
        self, splits: dict[str, str], summaries: list[dict[str, Any]]
    ) -> Iterator[Any]:
        store = LocalStore(self.path)
        first = 0
        for seq_id in sorted(splits):
            split = splits[seq_id]
            node = self._node(seq_id)
            with names_path(self.path / node / "zarr.json"):
                group = zarr.open_group(store, path=node, mode="a", zarr_format=3)
                group.attrs["split"] = split
            attrs = attrs_of(group)
            where = f"{self.path}/{node}"

            def values(rel: str, group: zarr.Group = group, where: str = where) -> np.ndarray:
                return np.asarray(get_array(group, rel, where)[:])

            table = sequence_rows(
                seq_id=seq_id,
                split=split,
                source=str(attrs["source"]),
                first_frame=first,
                radar_time_ns=values("radar/time_ns"),
                lidar_time_ns=values("lidar/time_ns"),
                radar_frame_counter=values("radar/frame_counter"),
                offsets=values("lidar/offsets"),
            )
            first += table.num_rows
            summaries.append(
                {
                    "id": seq_id,
                    "split": split,
                    "n_frames": table.num_rows,
                    "source": attrs["source"],
                }
            )
            yield table


def _complete_in(folder: Path) -> set[str]:
    """Ids of the complete sequence groups in ``folder``."""
    done = set()
    if folder.is_dir():
        for entry in folder.iterdir():
            if not entry.is_dir():
                continue
            try:
                parse_sequence_id(entry.name)
            except DatasetError:
                continue
            attrs = read_node_attrs(entry)
            if attrs is not None and attrs.get("complete") is True:
                done.add(entry.name)
    return done


def _finish_commit(path: Path, staging: Path) -> None:
    """Carry out the commit journal in ``staging`` (see the module docstring): every
    step can be repeated, so a commit stopped anywhere is finished by running it again."""
    journal_path = staging / _JOURNAL
    try:
        journal = json.loads(journal_path.read_text("utf-8"))
        moved = [parse_sequence_id(seq_id) for seq_id in journal["sequences"]]
        removed = [parse_sequence_id(seq_id) for seq_id in journal["removed"]]
        record = journal["record"]
    except (OSError, ValueError, KeyError, TypeError, DatasetError) as exc:
        raise DatasetError(
            f"{journal_path}: unreadable commit journal of a replace ({exc}); sequences it "
            f"already swapped have their old version in {staging} (named {OLD_PREFIX}<id>): "
            f"move those back into {path / SEQUENCES}, remove {staging}, then rerun the ingest"
        ) from None
    problems = schema_problems(record, "dataset", f"{journal_path} record")
    if problems:
        raise DatasetError("; ".join(problems[:5]))
    folder = path / SEQUENCES
    for seq_id in moved:
        move_in(staging / seq_id, folder / seq_id, staging / f"{OLD_PREFIX}{seq_id}")
    for seq_id in sorted(set(removed) - set(moved)):
        if (folder / seq_id).is_dir():
            trash = staging / f"{OLD_PREFIX}{seq_id}"
            remove_tree(trash)
            os.rename(folder / seq_id, trash)
    index = staging / INDEX_FILE
    if index.is_file():
        os.replace(index, path / INDEX_FILE)
    _write_root_record(path, record)
    consolidate(path)
    journal_path.unlink()
    remove_tree(staging)


def _write_root_record(path: Path, record: dict[str, Any]) -> None:
    with names_path(path / "zarr.json"):
        root = zarr.open_group(LocalStore(path), mode="a", zarr_format=3)
        root.attrs[ROOT_KEY] = record


def _check_same_start(
    path: Path,
    existing: dict[str, Any],
    record: dict[str, Any],
    keys: tuple[str, ...] = _COMPARED,
) -> None:
    for key in keys:
        if json.dumps(existing.get(key), sort_keys=True) != json.dumps(record[key], sort_keys=True):
            raise DatasetError(
                f"{path} holds a dataset started with a different {key} configuration; "
                "to resume, use the same inputs and options; to start again, pass "
                "overwrite=True (rdbev ingest --overwrite) or choose a new path"
            )


class SequenceWriter:
    """Writes one sequence, frame by frame; use it as a context manager::

        with writer.sequence_writer("log0-0000", source="log0.mcap") as seq:
            for pair in pairs:
                seq.append(cube, radar_time_ns, sensor_time, frame_counter, points, lidar_time_ns)

    Memory: at most one shard per array is buffered (16 cubes, 1,048,576 points).
    Shards are written in the calling thread: a background writer thread was measured
    slower with a GIL-bound producer (1.50 s vs 1.10 s for 64 frames) and no faster with
    a numpy one, so parallelism belongs to processes (one per log), not threads.
    """

    def __init__(
        self, owner: DatasetWriter, seq_id: str, source: str, expected_frames: int | None
    ) -> None:
        self._owner = owner
        self.id = seq_id
        self.source = source
        self._expected = expected_frames or 0
        self._cube_shape = owner.rig.radar.cube_shape
        check_cube_shape(self._cube_shape, f"rig for sequence {seq_id!r}")
        folder = owner._staging or owner.path / SEQUENCES
        self._tmp = folder / temp_name(seq_id)
        self._final = folder / seq_id
        self._group: zarr.Group | None = None
        self._app: dict[str, ShardAppender] = {}
        self._extra: dict[str, str] | None = None
        self._n_points = 0
        self._first_times: tuple[int, int] | None = None
        self._last_times = (0, 0)
        self._closed = False

    @property
    def n_frames(self) -> int:
        """Frames appended so far."""
        return self._app["radar/time_ns"].rows if self._app else 0

    def __enter__(self) -> SequenceWriter:
        if self._group is not None or self._closed:
            raise DatasetError(f"sequence writer {self.id!r} can be entered once only")
        remove_tree(self._tmp)
        self._owner._open.add(self.id)
        try:
            store = LocalStore(self._owner.path)
            with names_path(self._tmp):
                self._group = zarr.open_group(
                    store,
                    path=self._tmp.relative_to(self._owner.path).as_posix(),
                    mode="w",
                    zarr_format=3,
                )
                mark_owner(self._tmp)
                self._create_arrays()
        except BaseException:
            self._abort()
            raise
        return self

    def _create_arrays(self) -> None:
        group = self._group
        if group is None:  # pragma: no cover - set by __enter__
            raise DatasetError("sequence writer not entered")
        n = self._expected
        radar = self._owner.rig.radar
        rows: dict[str, tuple[int, tuple[int, ...], dict[str, Any]]] = {
            "radar/cube": (
                n,
                self._cube_shape,
                {"chirp_labels": list(radar.chirp_labels), "complex": ["real", "imag"]},
            ),
            "radar/time_ns": (n, (), {}),
            "radar/sensor_time": (n, (), {}),
            "radar/frame_counter": (n, (), {}),
            "lidar/time_ns": (n, (), {}),
            "lidar/points": (
                0,
                (len(POINT_FIELDS),),
                {"fields": list(POINT_FIELDS), "frame": "lidar"},
            ),
            "lidar/offsets": (n + 1, (), {}),
        }
        for path, layout in SEQUENCE_ARRAYS.items():
            length, row_shape, attrs = rows[path]
            array = create_array(group, layout, length, row_shape, **attrs)
            _, shards = layout.chunks_and_shards(row_shape)
            self._app[path] = ShardAppender(array, shards[0])
        self._app["lidar/offsets"].extend(np.zeros(1, np.int64))

    def append(
        self,
        cube: np.ndarray,
        radar_time_ns: int,
        sensor_time: int,
        frame_counter: int,
        points: np.ndarray,
        lidar_time_ns: int,
        extra: dict[str, Any] | None = None,
    ) -> None:
        """Append one frame pair.

        ``cube`` int16 (chirp, rx, range, doppler, 2) as the rig says; ``points``
        float (N, 4) x, y, z, intensity in the LiDAR frame; times in ns, non-decreasing
        within the sequence; ``sensor_time`` uint64 and ``frame_counter`` uint32 as the
        radar sent them.  ``extra``: optional per-frame scalars (bool, int or float) by
        name, the same names in every frame, stored as ``extra/<name>``.
        """
        if self._group is None or self._closed:
            raise DatasetError(
                f"sequence {self.id!r}: append() outside its context manager; use "
                "`with writer.sequence_writer(...) as seq: seq.append(...)`"
            )
        i = self.n_frames
        where = f"sequence {self.id!r} frame {i}"
        cube = _check_cube(cube, self._cube_shape, where)
        points_f32 = _check_points(points, where)
        radar_t = _check_int(radar_time_ns, "radar_time_ns", -(2**63), 2**63 - 1, where)
        lidar_t = _check_int(lidar_time_ns, "lidar_time_ns", -(2**63), 2**63 - 1, where)
        sensor = _check_int(sensor_time, "sensor_time", 0, 2**64 - 1, where)
        counter = _check_int(frame_counter, "frame_counter", 0, 2**32 - 1, where)
        if self._first_times is not None and (
            radar_t < self._last_times[0] or lidar_t < self._last_times[1]
        ):
            raise DatasetError(
                f"{where}: times go backwards (radar {radar_t} after {self._last_times[0]}, "
                f"lidar {lidar_t} after {self._last_times[1]}); append frames in time order"
            )
        extra_values = self._check_extra(extra, where)
        app = self._app
        app["radar/cube"].extend(cube[None])
        app["radar/time_ns"].extend(np.array([radar_t], np.int64))
        app["radar/sensor_time"].extend(np.array([sensor], np.uint64))
        app["radar/frame_counter"].extend(np.array([counter], np.uint32))
        app["lidar/time_ns"].extend(np.array([lidar_t], np.int64))
        app["lidar/points"].extend(points_f32)
        self._n_points += points_f32.shape[0]
        app["lidar/offsets"].extend(np.array([self._n_points], np.int64))
        for name, value in extra_values.items():
            app[f"extra/{name}"].extend(value)
        if self._first_times is None:
            self._first_times = (radar_t, lidar_t)
        self._last_times = (radar_t, lidar_t)

    def _check_extra(self, extra: dict[str, Any] | None, where: str) -> dict[str, np.ndarray]:
        extra = extra or {}
        if not isinstance(extra, dict):
            raise DatasetError(
                f"{where}: extra must be a dict of scalars, got {type(extra).__name__}"
            )
        if self._extra is None:
            self._extra = {
                name: _extra_dtype(name, value, where) for name, value in sorted(extra.items())
            }
            group = self._group
            for name, dtype in self._extra.items():
                layout = extra_layout(name, dtype)
                array = create_array(group, layout, self._expected, ())  # type: ignore[arg-type]
                self._app[layout.path] = ShardAppender(array, layout.chunks_and_shards(())[1][0])
        if set(extra) != set(self._extra):
            raise DatasetError(
                f"{where}: extra names {sorted(extra)!r} differ from the first frame's "
                f"{sorted(self._extra)!r}; give the same names in every frame"
            )
        values = {}
        for name, dtype in self._extra.items():
            value = extra[name]
            if _extra_dtype(name, value, where) != dtype and not (
                dtype == "float64" and _is_int(value)
            ):
                raise DatasetError(
                    f"{where}: extra {name!r} = {value!r} is not {dtype} like the first frame's"
                )
            values[name] = np.array([value], dtype)
        return values

    def __exit__(self, *exc: object) -> None:
        if exc[0] is not None:
            self._abort()
            return
        try:
            self._complete()
        except BaseException:
            self._abort()
            raise

    def _complete(self) -> None:
        n = self.n_frames
        if n == 0:
            raise DatasetError(f"sequence {self.id!r} has no frames; do not open a writer for it")
        for appender in self._app.values():
            appender.close()
        first = self._first_times or (0, 0)
        record = {
            "id": self.id,
            "source": self.source,
            "split": None,
            "n_frames": n,
            "n_points": self._n_points,
            "cube_shape": list(self._cube_shape),
            "radar_start_time_ns": first[0],
            "radar_end_time_ns": self._last_times[0],
            "lidar_start_time_ns": first[1],
            "lidar_end_time_ns": self._last_times[1],
            "start_time_ns": min(first),
            "end_time_ns": max(self._last_times),
            "extra": dict(self._extra or {}),
            "toolkit_version": __version__,
            "complete": True,
        }
        problems = schema_problems(record, "sequence", f"sequence {self.id!r}")
        if problems:
            raise DatasetError("; ".join(problems[:5]))
        group = self._group
        if group is None:  # pragma: no cover - set by __enter__
            raise DatasetError("sequence writer not entered")
        with names_path(self._tmp / "zarr.json"):
            group.update_attributes(record)
        publish(self._tmp, self._final, replace=False)
        self._closed = True
        self._owner._open.discard(self.id)

    def _abort(self) -> None:
        self._closed = True
        self._owner._open.discard(self.id)
        remove_tree(self._tmp)


def _check_cube(cube: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    if not isinstance(cube, np.ndarray) or cube.dtype != np.int16:
        kind = cube.dtype if isinstance(cube, np.ndarray) else type(cube).__name__
        raise DatasetError(f"{where}: cube must be a numpy int16 array, got {kind}")
    if cube.shape != shape:
        raise DatasetError(
            f"{where}: cube shape {cube.shape!r} differs from the rig's (chirp, rx, range, "
            f"doppler, 2) = {shape!r}; fix the rig's radar n_rx/n_range/n_doppler/chirp_labels"
        )
    return cube


def _check_points(points: Any, where: str) -> np.ndarray:
    if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] != 4:
        shape = points.shape if isinstance(points, np.ndarray) else type(points).__name__
        raise DatasetError(f"{where}: points must be a float array (N, 4), got {shape}")
    if points.dtype.kind != "f":
        raise DatasetError(f"{where}: points must be floating point, got {points.dtype}")
    if points.shape[0] > LIMITS.points_per_frame:
        raise DatasetError(
            f"{where}: {points.shape[0]} points exceed the limit {LIMITS.points_per_frame}"
        )
    return np.ascontiguousarray(points, dtype=np.float32)


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def _check_int(value: Any, name: str, low: int, high: int, where: str) -> int:
    if not _is_int(value) or not low <= int(value) <= high:
        raise DatasetError(f"{where}: {name} = {value!r} is not an integer in [{low}, {high}]")
    return int(value)


def _extra_dtype(name: Any, value: Any, where: str) -> str:
    if (
        not isinstance(name, str)
        or not name
        or not name[0].isalnum()
        or not set(name) <= _EXTRA_NAME_CHARS
    ):
        raise DatasetError(f"{where}: extra name {name!r} must be letters, digits and '_'")
    if isinstance(value, bool | np.bool_):
        dtype = "bool"
    elif _is_int(value):
        dtype = "int64"
    elif isinstance(value, float | np.floating):
        dtype = "float64"
    else:
        raise DatasetError(f"{where}: extra {name!r} = {value!r} is not a bool, int or float")
    if dtype not in EXTRA_DTYPES:  # pragma: no cover - the branches above give only these
        raise DatasetError(f"{where}: extra {name!r} has unsupported type {dtype}")
    return dtype
