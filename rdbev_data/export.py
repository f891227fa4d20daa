"""Copy a dataset, or a subset of it, for readers that do not speak dataset format 1.0.

:func:`export_dataset` writes ``OUT`` with the same group layout as the dataset
(``sequences/<id>/radar/cube``, ..., ``sequences/<id>/labels/<res>/state``), the root
record, the sequence and label records, and ``index.parquet`` filtered to the selection.

- ``zarr_format=2`` (the default): an unsharded Zarr v2 copy for older consumers
  (zarr-python 2, R, ...).  Per-frame tensors (radar cubes, label grids) have one frame
  per chunk; per-frame scalars keep the dataset's 4,096-frame chunks and points its
  262,144-row chunks (one file per chunk in v2, so one-value chunks would mean one file
  per frame and array).  Every chunk is compressed with Blosc (numcodecs: lz4 for cubes
  and points, zstd for the rest), which every Zarr v2 reader decodes.  **Zarr v2 has no checksum codec, so the copy carries no
  crc32c checksums**: corruption is no longer detected on read; keep the original, or
  checksum the files when you ship the copy.  ``dimension_names`` become the
  ``_ARRAY_DIMENSIONS`` attribute (the xarray convention), and ``.zmetadata``
  (consolidated metadata) is written.
- ``zarr_format=3``: a subset copy in dataset format 1.0 itself (sharded, crc32c, the
  dataset's own codecs), which ``open_dataset`` and ``rdbev validate`` accept.

Either way the root record gets an ``exported_from`` note (the source ``dataset_id``,
location and selection) and keeps ``dataset_id``, so predictions and checkpoints keyed
on it still match the copied sequences; ``sequences``, ``frames`` and ``splits`` in the
record and the ``frame`` column of the index describe the copy (frames renumbered from 0
in sequence id order, as a finalized dataset numbers them).

Data streams one shard of the source at a time (at most :data:`BLOCK_BYTES` per step in
v2), so memory stays flat however long the sequences are.  The copy is written to
``.tmp-<OUT>-<pid>`` beside ``OUT`` and renamed into place only when complete.
"""

from __future__ import annotations

import contextlib
import datetime
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numcodecs
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import zarr
from zarr.codecs import ShardingCodec
from zarr.core.metadata import ArrayV3Metadata
from zarr.errors import ZarrUserWarning
from zarr.storage import LocalStore

from . import __version__
from .errors import DatasetError, LabelError
from .store import (
    INDEX_FILE,
    ROOT_KEY,
    SEQUENCE_ARRAYS,
    CheckedArray,
    Dataset,
    SequenceReader,
    consolidate,
    is_url,
    local_path,
    open_dataset,
    parse_label_key,
    publish,
    remove_dead_leftovers,
    remove_tree,
    temp_name,
)

__all__ = ["BLOCK_BYTES", "ExportReport", "export_dataset"]

BLOCK_BYTES = 64 << 20
"""Most bytes of one array read and written per step of a Zarr v2 export."""

ZARR_FORMATS = (2, 3)


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_dataset` wrote."""

    source: str
    out: str
    zarr_format: int
    sequences: list[str]
    frames: int
    splits: dict[str, int]
    resolutions: dict[str, list[str]]
    """Sequence id -> label resolutions copied for it."""
    arrays: int
    bytes_written: int
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def export_dataset(
    location: str | Path,
    out: str | Path,
    *,
    zarr_format: int = 2,
    split: str | None = None,
    sequences: Sequence[str] | None = None,
    resolutions: Sequence[str | float] | None = None,
    overwrite: bool = False,
    storage_options: dict[str, Any] | None = None,
) -> ExportReport:
    """Copy the dataset at ``location`` (path or URL) to the local folder ``out``.

    ``split`` and ``sequences`` select sequences (both: the named sequences, each of
    which must be in ``split``); ``resolutions`` selects label sets, each of which
    every selected sequence must have (``None``: every complete label set of each
    sequence; ``[]``: no labels).  An existing ``out`` is replaced only with
    ``overwrite`` and only when it is empty or an earlier export.  Raises
    :class:`DatasetError` (or :class:`LabelError` for a missing resolution) with one
    line saying what to change.  See the module docstring for the layout.
    """
    started = time.perf_counter()
    if zarr_format not in ZARR_FORMATS:
        raise DatasetError(f"zarr_format {zarr_format!r} is not supported: use 2 or 3")
    ds = open_dataset(location, storage_options)
    target = _check_out(out, ds, overwrite)
    readers = [ds.sequence(seq_id) for seq_id in _select_sequences(ds, split, sequences)]
    labels = _select_labels(readers, resolutions)
    tmp = target.with_name(temp_name(target.name))
    remove_dead_leftovers(target.parent, target.name)
    remove_tree(tmp)
    try:
        tmp.mkdir(parents=True)
        root = zarr.open_group(LocalStore(tmp), mode="w", zarr_format=2 if zarr_format == 2 else 3)
        root.attrs[ROOT_KEY] = _export_record(ds, readers, labels, zarr_format, split, sequences)
        arrays = 0
        seq_group = root.require_group("sequences")
        for reader in readers:
            arrays += _copy_sequence(reader, seq_group, labels[reader.id], ds.location, zarr_format)
        _write_index(ds, [r.id for r in readers], tmp / INDEX_FILE)
        if zarr_format == 2:
            with warnings.catch_warnings():  # "index.parquet is not a zarr node": as meant
                warnings.simplefilter("ignore", ZarrUserWarning)
                zarr.consolidate_metadata(LocalStore(tmp), zarr_format=2)
        else:
            consolidate(tmp)
        written = _tree_bytes(tmp)
        publish(tmp, target, replace=True)
    except BaseException:
        remove_tree(tmp)
        raise
    return ExportReport(
        source=ds.location,
        out=str(target),
        zarr_format=zarr_format,
        sequences=[r.id for r in readers],
        frames=sum(r.n_frames for r in readers),
        splits=_frames_per_split(readers),
        resolutions=labels,
        arrays=arrays,
        bytes_written=written,
        seconds=round(time.perf_counter() - started, 3),
    )


def _check_out(out: str | Path, ds: Dataset, overwrite: bool) -> Path:
    text = str(out)
    if is_url(text):
        raise DatasetError(
            f"cannot export to {text!r}: export writes local folders only; upload the copy afterwards"
        )
    target = local_path(text, "export to").absolute()
    if not target.name or target.name in (".", ".."):
        raise DatasetError(f"output {text!r} names no folder; give a path like out/copy.zarr")
    if not is_url(ds.location):
        source, resolved = Path(ds.location).resolve(), target.resolve()
        if resolved == source or source in resolved.parents or resolved in source.parents:
            raise DatasetError(
                f"output {str(target)!r} overlaps the dataset {str(source)!r}; export to a folder outside it"
            )
    if not target.exists() and not target.is_symlink():
        return target
    if not overwrite:
        raise DatasetError(
            f"{str(target)!r} already exists; pass --overwrite (overwrite=True) to replace it"
        )
    if not target.is_dir() or not (_is_export(target) or not any(target.iterdir())):
        raise DatasetError(
            f"{str(target)!r} exists and is not an earlier rdbev export; refusing to replace it "
            "(even with --overwrite): choose a new path or remove it yourself"
        )
    return target


def _is_export(folder: Path) -> bool:
    """True when ``folder`` holds an export (v2 or v3) made by this function."""
    with contextlib.suppress(Exception):
        group = zarr.open_group(LocalStore(folder, read_only=True), mode="r")
        record = dict(group.attrs).get(ROOT_KEY)
        return isinstance(record, dict) and isinstance(record.get("exported_from"), dict)
    return False


def _select_sequences(ds: Dataset, split: str | None, sequences: Sequence[str] | None) -> list[str]:
    infos = {info.id: info for info in ds.sequences()}
    if split is not None:
        splits = sorted({info.split for info in infos.values()})
        if split not in splits:
            raise DatasetError(
                f"no sequences in split {split!r}; the dataset has the splits {splits!r}"
            )
    if sequences is None:
        return sorted(i for i, info in infos.items() if split is None or info.split == split)
    if isinstance(sequences, str):
        raise DatasetError(f"sequences must be a list of ids, got the text {sequences!r}")
    chosen: list[str] = []
    for seq_id in sequences:
        info = infos.get(seq_id)
        if info is None:
            known = ", ".join(sorted(infos)[:10])
            raise DatasetError(f"no sequence {seq_id!r} in {ds.location}; known sequences: {known}")
        if split is not None and info.split != split:
            raise DatasetError(f"sequence {seq_id!r} is in split {info.split!r}, not {split!r}")
        if seq_id not in chosen:
            chosen.append(seq_id)
    if not chosen:
        raise DatasetError("the selection is empty: name at least one sequence")
    return sorted(chosen)


def _select_labels(
    readers: list[SequenceReader], resolutions: Sequence[str | float] | None
) -> dict[str, list[str]]:
    if resolutions is None:
        return {r.id: r.label_resolutions() for r in readers}
    if isinstance(resolutions, str):
        resolutions = [resolutions]
    keys = sorted({parse_label_key(res) for res in resolutions}, key=float)
    for reader in readers:
        present = reader.label_resolutions()
        for key in keys:
            if key not in present:
                raise LabelError(
                    f"no labels at resolution {key!r} for sequence {reader.id!r} (it has "
                    f"{present!r}); choose other --res values or run `rdbev labels DATASET --res {key}`"
                )
    return {r.id: list(keys) for r in readers}


def _frames_per_split(readers: list[SequenceReader]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in readers:
        out[r.split] = out.get(r.split, 0) + r.n_frames
    return dict(sorted(out.items()))


def _export_record(
    ds: Dataset,
    readers: list[SequenceReader],
    labels: dict[str, list[str]],
    zarr_format: int,
    split: str | None,
    sequences: Sequence[str] | None,
) -> dict[str, Any]:
    chosen = {r.id for r in readers}
    record = dict(ds.record)
    record["sequences"] = [entry for entry in ds.record["sequences"] if entry["id"] in chosen]
    record["frames"] = sum(r.n_frames for r in readers)
    record["splits"] = _frames_per_split(readers)
    record["exported_from"] = {
        "dataset_id": ds.dataset_id,
        "location": ds.location,
        "format_version": ds.format_version,
        "frames": ds.n_frames,
        "selection": {
            "split": split,
            "sequences": None if sequences is None else sorted(chosen),
            "resolutions": labels,
        },
        "zarr_format": zarr_format,
        "sharded": zarr_format == 3,
        "checksums": "crc32c" if zarr_format == 3 else None,
        "exported": datetime.datetime.now(datetime.UTC)
        .isoformat(timespec="seconds")
        .replace("+00:00", "Z"),
        "toolkit_version": __version__,
    }
    return record


def _copy_sequence(
    reader: SequenceReader, parent: zarr.Group, keys: list[str], location: str, zarr_format: int
) -> int:
    group = parent.create_group(reader.id)
    group.update_attributes(reader.attrs)
    rels = [*SEQUENCE_ARRAYS, *(f"extra/{name}" for name in reader.extra_names)]
    for rel in rels:
        source = CheckedArray(reader.array(rel), location, f"{reader.path}/{rel}")
        _copy_array(source, group, rel, zarr_format)
    if keys:
        labels = group.require_group("labels")
        for key in keys:
            label_group = labels.create_group(key)
            label_group.update_attributes(reader.label_attrs(key))
            _copy_array(reader.labels(key), label_group, "state", zarr_format)
    return len(rels) + len(keys)


def _copy_array(source: CheckedArray, group: zarr.Group, name: str, zarr_format: int) -> None:
    src = source.zarr_array
    meta = src.metadata
    if not isinstance(meta, ArrayV3Metadata):
        raise DatasetError(f"{source.array_path}: not a Zarr v3 array; run `rdbev validate`")
    folder, _, leaf = name.rpartition("/")
    parent = group.require_group(folder) if folder else group
    attrs = dict(src.attrs)
    dims = [str(d) for d in meta.dimension_names or ()]
    if zarr_format == 2:
        if dims:
            attrs["_ARRAY_DIMENSIONS"] = dims
        dest = parent.create_array(
            leaf,
            shape=src.shape,
            dtype=src.dtype,
            chunks=src.chunks,
            compressors=_v2_compressor(np.dtype(src.dtype)),
            filters=None,
            fill_value=meta.fill_value,
            attributes=attrs,
        )
        row_bytes = max(1, int(np.prod(src.shape[1:], dtype=np.int64)) * src.dtype.itemsize)
        chunk_rows = max(1, src.chunks[0])
        step = max(
            chunk_rows, min(_shard_rows(src), BLOCK_BYTES // row_bytes) // chunk_rows * chunk_rows
        )
    else:
        codecs = meta.codecs
        if len(codecs) != 1 or not isinstance(codecs[0], ShardingCodec):
            raise DatasetError(
                f"{source.array_path}: not sharded as dataset format 1.0 requires; run `rdbev validate`"
            )
        dest = parent.create_array(
            leaf,
            shape=src.shape,
            dtype=src.dtype,
            chunks=meta.chunk_grid.chunk_shape,  # type: ignore[attr-defined]
            serializer=codecs[0],
            compressors=None,
            filters=None,
            fill_value=meta.fill_value,
            dimension_names=dims or None,
            attributes=attrs or None,
        )
        # Whole shards only: a partial shard write would rewrite the shard each time.
        step = _shard_rows(src)
    for start in range(0, src.shape[0], step):
        stop = min(start + step, src.shape[0])
        dest[start:stop] = source[start:stop]


def _shard_rows(src: zarr.Array) -> int:
    shards = src.shards
    return int(shards[0] if shards else src.chunks[0]) or 1


def _v2_compressor(dtype: np.dtype[Any]) -> numcodecs.Blosc:
    # Blosc: decoded by every Zarr v2 reader (zarr-python 2, Rarr, pizzarr, zarr.js).  As
    # in the dataset's own codecs, lz4 with bit shuffle for the int16 cubes and byte
    # shuffle for the float32 points (measured on 820 kB noise cubes: lz4 + bit shuffle
    # wrote 1.6x faster than zstd level 3 and stored 0.71 of the raw size, where Blosc
    # zstd stored 0.99), zstd for labels and per-frame values (small, very regular).
    if dtype == np.int16:
        return numcodecs.Blosc(cname="lz4", clevel=5, shuffle=numcodecs.Blosc.BITSHUFFLE)
    if dtype == np.float32:
        return numcodecs.Blosc(cname="lz4", clevel=5, shuffle=numcodecs.Blosc.SHUFFLE)
    return numcodecs.Blosc(cname="zstd", clevel=3, shuffle=numcodecs.Blosc.SHUFFLE)


def _write_index(ds: Dataset, seq_ids: list[str], path: Path) -> None:
    table = ds.index()
    chosen = table.filter(
        pc.is_in(table.column("sequence_id"), value_set=pa.array(seq_ids, pa.string()))
    )
    frame_type = table.schema.field("frame").type
    frames = pa.array(np.arange(chosen.num_rows, dtype=np.int64), frame_type)
    chosen = chosen.set_column(
        table.schema.get_field_index("frame"), table.schema.field("frame"), frames
    )
    pq.write_table(chosen, path, compression="zstd")


def _tree_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
