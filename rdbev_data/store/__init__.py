"""The rdbev dataset store: dataset format 1.0 (``docs/FORMAT.md``).

A dataset is a Zarr v3 folder ``NAME.zarr/``: the root record in
``attributes["rdbev"]``, ``index.parquet`` (one row per frame), and one group per
sequence under ``sequences/<id>/`` with ``radar/cube`` int16 (n, chirp, rx, range,
doppler, 2), ``radar/time_ns``, ``radar/sensor_time``, ``radar/frame_counter``,
``lidar/time_ns``, ``lidar/points`` float32 (P, 4), ``lidar/offsets`` (n + 1,) and
``labels/<res>/state`` uint8 (n, H, W).  Every array is sharded per sequence and
every chunk carries a crc32c checksum.

Write with :class:`DatasetWriter` (streaming, resumable) and :func:`write_labels`;
read with :func:`open_dataset` (local path or URL); check with :func:`validate_dataset` (and :func:`dataset_warnings`).
"""

from ._card import dataset_card, dataset_summary, summary_text
from ._checked import CheckedArray, DatasetCorruptError
from ._fsops import consolidate
from ._labels_io import write_labels
from ._layout import FORMAT_NAME, FORMAT_VERSION, LIMITS, Limits, parse_label_key, parse_sequence_id
from ._reader import Dataset, SequenceInfo, SequenceReader, open_dataset
from ._remote import parse_storage_options
from ._retry import RemoteReadError, RetryPolicy
from ._schemas import load_schema
from ._validate import dataset_warnings, validate_dataset
from ._writer import DatasetWriter, SequenceWriter

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "LIMITS",
    "CheckedArray",
    "Dataset",
    "DatasetCorruptError",
    "DatasetWriter",
    "Limits",
    "RemoteReadError",
    "RetryPolicy",
    "SequenceInfo",
    "SequenceReader",
    "SequenceWriter",
    "consolidate",
    "dataset_card",
    "dataset_summary",
    "dataset_warnings",
    "load_schema",
    "open_dataset",
    "parse_label_key",
    "parse_sequence_id",
    "parse_storage_options",
    "summary_text",
    "validate_dataset",
    "write_labels",
]
