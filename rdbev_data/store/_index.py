"""``index.parquet``: one row per frame, columns as ``schemas/index.schema.json`` says."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from ..errors import DatasetError
from ._layout import temp_name
from ._schemas import load_schema

__all__ = [
    "index_columns",
    "index_problems",
    "index_schema",
    "read_index",
    "sequence_rows",
    "write_index",
]


def index_columns() -> tuple[str, ...]:
    return tuple(load_schema("index")["x-column-order"])


def index_schema() -> pa.Schema:
    """The Arrow schema of ``index.parquet``, from ``x-arrow-type`` of the JSON Schema."""
    props = load_schema("index")["properties"]
    return pa.schema(
        [(name, pa.type_for_alias(props[name]["x-arrow-type"])) for name in index_columns()]
    )


def sequence_rows(
    *,
    seq_id: str,
    split: str,
    source: str,
    first_frame: int,
    radar_time_ns: np.ndarray,
    lidar_time_ns: np.ndarray,
    radar_frame_counter: np.ndarray,
    offsets: np.ndarray,
) -> pa.Table:
    """The index rows of one sequence, global frame numbers from ``first_frame``."""
    n = int(radar_time_ns.shape[0])
    columns: dict[str, Any] = {
        "frame": np.arange(first_frame, first_frame + n, dtype=np.int64),
        "sequence_id": pa.array([seq_id] * n, pa.string()),
        "index": np.arange(n, dtype=np.int64),
        "split": pa.array([split] * n, pa.string()),
        "radar_time_ns": radar_time_ns.astype(np.int64),
        "lidar_time_ns": lidar_time_ns.astype(np.int64),
        "offset_ns": (radar_time_ns.astype(np.int64) - lidar_time_ns.astype(np.int64)),
        "radar_frame_counter": radar_frame_counter.astype(np.uint32),
        "n_points": np.diff(offsets.astype(np.int64)),
        "source": pa.array([source] * n, pa.string()),
    }
    return pa.table(columns, schema=index_schema())


def write_index(path: Path, tables: Iterable[pa.Table]) -> int:
    """Write the tables (one per sequence, in order) to ``path`` atomically: to a
    temporary file first, then ``os.replace``, so a reader never sees half an index.
    Returns the number of rows."""
    tmp = path.with_name(temp_name(path.name))
    rows = 0
    try:
        with pq.ParquetWriter(tmp, index_schema(), compression="zstd") as writer:
            for table in tables:
                writer.write_table(table)
                rows += table.num_rows
            if rows == 0:
                writer.write_table(index_schema().empty_table())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return rows


def read_index(data: bytes | None, where: str) -> pa.Table:
    """Parse ``index.parquet`` bytes; a missing or unreadable index is a DatasetError."""
    if data is None:
        raise DatasetError(
            f"{where}: index.parquet is missing: rerun the ingest to finalize the dataset"
        )
    try:
        return pq.read_table(pa.BufferReader(data))
    except (pa.ArrowException, OSError) as exc:
        raise DatasetError(
            f"{where}: index.parquet cannot be read ({exc}); rerun the ingest"
        ) from None


def index_problems(table: pa.Table) -> list[str]:
    """Column names, Arrow types and value constraints of ``table`` against the schema."""
    schema = load_schema("index")
    props: dict[str, Any] = schema["properties"]
    expected = index_columns()
    problems = []
    if tuple(table.column_names) != expected:
        problems.append(
            f"index.parquet: columns {table.column_names!r} differ from {list(expected)!r} "
            "(schema index.schema.json)"
        )
    for name in expected:
        if name not in table.column_names:
            continue
        column = table.column(name)
        prop = props[name]
        if str(column.type) != prop["x-arrow-type"]:
            problems.append(
                f"index.parquet: column {name!r} has type {column.type}, expected "
                f"{prop['x-arrow-type']} (schema index.schema.json)"
            )
            continue
        if column.null_count:
            problems.append(f"index.parquet: column {name!r} has {column.null_count} null values")
            continue
        problems.extend(_value_problems(name, column, prop))
    return problems


def _value_problems(name: str, column: pa.ChunkedArray, prop: dict[str, Any]) -> list[str]:
    problems: list[str] = []
    if len(column) == 0:
        return problems
    if "minimum" in prop and pc.min(column).as_py() < prop["minimum"]:
        problems.append(f"index.parquet: column {name!r} has values below {prop['minimum']}")
    if "maximum" in prop and pc.max(column).as_py() > prop["maximum"]:
        problems.append(f"index.parquet: column {name!r} has values above {prop['maximum']}")
    if "pattern" in prop:
        pattern = re.compile(prop["pattern"])
        for value in pc.unique(column).to_pylist():
            if not pattern.search(value) or len(value) > prop.get("maxLength", len(value)):
                problems.append(f"index.parquet: column {name!r} has the invalid value {value!r}")
                break
    return problems
