"""The rdbev dataset store: dataset format 1.0 (``docs/FORMAT.md``).

A dataset is a Zarr v3 folder ``NAME.zarr/``: the root record in
``attributes["rdbev"]``, ``index.parquet`` (one row per frame), and one group per
sequence under ``sequences/<id>/`` with ``radar/cube`` int16 (n, chirp, rx, range,
doppler, 2), ``radar/time_ns``, ``radar/sensor_time``, ``radar/frame_counter``,
``lidar/time_ns``, ``lidar/points`` float32 (P, 4), ``lidar/offsets`` (n + 1,) and
``labels/<res>/state`` uint8 (n, H, W).  Every array is sharded per sequence and
every chunk carries a crc32c checksum.

Write with :class:`DatasetWriter` (streaming, resumable) and :func:`write_labels`;
read with :func:`open_dataset` (local path or URL); check with :func:`validate_dataset`
(and :func:`dataset_warnings`).

The building blocks, for other stores that the toolkit writes the same way (the
predictions store, exports):

- Locations: :class:`Location` (a local folder or a URL with its storage options,
  opening its zarr store lazily, once per process), :func:`is_url`, :func:`local_path`
  (the folder of a location that is to be written; URLs refused),
  :func:`parse_storage_options`.
- Atomic nodes: a node (folder or file) is written under :func:`temp_name`
  (``.tmp-<name>-<pid>``; readers and consolidated metadata ignore names starting with
  :data:`TEMP_PREFIX`) and renamed into place by :func:`publish` (``replace``: the old
  node is moved aside first, so readers see the old or the new, never a mix);
  :func:`remove_dead_leftovers` removes what killed writers left, :func:`remove_tree`
  a node, :func:`read_node_attrs` reads a node's attributes from its ``zarr.json``;
  :func:`consolidate` rewrites the consolidated metadata and :func:`consolidated_nodes`
  lists the nodes it holds.
- Array layouts: :data:`SEQUENCE_ARRAYS` (path -> :class:`ArrayLayout`: dtype, dims,
  chunking), :data:`INDEX_FILE`, :data:`ROOT_KEY` (the root record's attribute) and
  :func:`sharding_codec`, the sharded, crc32c-checked codec chain of every array the
  toolkit writes.
"""

from ._card import dataset_card, dataset_summary, summary_text
from ._checked import CheckedArray, DatasetCorruptError
from ._fsops import (
    consolidate,
    consolidated_nodes,
    publish,
    read_node_attrs,
    remove_dead_leftovers,
    remove_tree,
)
from ._labels_io import write_labels
from ._layout import (
    FORMAT_NAME,
    FORMAT_VERSION,
    INDEX_FILE,
    LIMITS,
    SEQUENCE_ARRAYS,
    TEMP_PREFIX,
    ArrayLayout,
    Limits,
    parse_label_key,
    parse_sequence_id,
    sharding_codec,
    temp_name,
)
from ._reader import Dataset, SequenceInfo, SequenceReader, open_dataset
from ._records import ROOT_KEY
from ._remote import Location, is_url, local_path, parse_storage_options
from ._retry import RemoteReadError, RetryPolicy
from ._schemas import load_schema
from ._validate import dataset_warnings, validate_dataset
from ._writer import DatasetWriter, SequenceWriter

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "INDEX_FILE",
    "LIMITS",
    "ROOT_KEY",
    "SEQUENCE_ARRAYS",
    "TEMP_PREFIX",
    "ArrayLayout",
    "CheckedArray",
    "Dataset",
    "DatasetCorruptError",
    "DatasetWriter",
    "Limits",
    "Location",
    "RemoteReadError",
    "RetryPolicy",
    "SequenceInfo",
    "SequenceReader",
    "SequenceWriter",
    "consolidate",
    "consolidated_nodes",
    "dataset_card",
    "dataset_summary",
    "dataset_warnings",
    "is_url",
    "load_schema",
    "local_path",
    "open_dataset",
    "parse_label_key",
    "parse_sequence_id",
    "parse_storage_options",
    "publish",
    "read_node_attrs",
    "remove_dead_leftovers",
    "remove_tree",
    "sharding_codec",
    "summary_text",
    "temp_name",
    "validate_dataset",
    "write_labels",
]
