"""Reading written recordings back with each library's own reader: Rerun's chunk
reader for ``.rrd``, the ``mcap`` reader with the protobuf decoder (the Foxglove
schemas embedded in the file) for ``.mcap``."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class RerunRows:
    """The rows of one entity, in time order of the ``frame`` timeline."""

    static: bool = False
    frame: list[int] = field(default_factory=list)
    time_ns: list[int] = field(default_factory=list)
    columns: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))


def read_rrd(path: Path) -> dict[str, RerunRows]:
    """Entity path -> its rows, read with ``rerun.chunk.RrdReader``."""
    from rerun.chunk import RrdReader

    entities: dict[str, RerunRows] = defaultdict(RerunRows)
    for chunk in RrdReader(path).stream():
        rows = entities[chunk.entity_path]
        batch = chunk.to_record_batch()
        rows.static = chunk.is_static
        if not chunk.is_static:
            rows.frame += batch.column("frame").to_pylist()
            rows.time_ns += [int(t) for t in batch.column("time").cast("int64").to_pylist()]
        for name in batch.schema.names:
            if name not in ("rerun.controls.RowId", "frame", "time"):
                rows.columns[name] += batch.column(name).to_pylist()
    for rows in entities.values():
        if rows.frame:
            order = np.argsort(rows.frame, kind="stable")
            rows.frame = [rows.frame[i] for i in order]
            rows.time_ns = [rows.time_ns[i] for i in order]
            for name, values in rows.columns.items():
                rows.columns[name] = [values[i] for i in order]
    return dict(entities)


def grid_map_array(rows: RerunRows, k: int) -> np.ndarray:
    """Row ``k``'s grid-map image (height, width[, channels]) in its stored dtype."""
    fmt = rows.columns["GridMap:format"][k][0]
    data = np.array(rows.columns["GridMap:data"][k][0], np.uint8)
    channels = {1: 1, 2: 3, 3: 4}[fmt["color_model"]]  # L, RGB, RGBA
    dtype = {6: np.uint8, 34: np.float32}[fmt["channel_datatype"]]
    values = data.view(dtype).reshape(fmt["height"], fmt["width"], channels)
    return values[..., 0] if channels == 1 else values


def tensor_array(rows: RerunRows, k: int) -> tuple[np.ndarray, list[str]]:
    tensor = rows.columns["Tensor:data"][k][0]
    buffer = np.asarray(tensor["buffer"], np.float64)
    return buffer.reshape([int(s) for s in tensor["shape"]]), list(tensor["names"])


@dataclass
class McapMessage:
    topic: str
    schema: str
    log_time: int
    message: Any


def read_mcap(path: Path) -> tuple[list[McapMessage], dict[str, Any], dict[str, dict[str, str]]]:
    """All messages decoded (protobuf via the embedded schemas, JSON parsed), the
    file's summary and its metadata records."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    factory = DecoderFactory()
    out = []
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decoder = factory.decoder_for(channel.message_encoding, schema)
                assert decoder is not None, channel.topic
                decoded = decoder(message.data)
            out.append(McapMessage(channel.topic, schema.name, message.log_time, decoded))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return out, summary, metadata


def grid_field(grid: Any, name: str) -> np.ndarray:
    """One field of a ``foxglove.Grid`` as an array (rows along the grid's y, columns x)."""
    fields = {f.name: f for f in grid.fields}
    kinds = {1: np.uint8, 7: np.float32}
    f = fields[name]
    dtype = np.dtype(kinds[f.type])
    raw = np.frombuffer(grid.data, np.uint8).reshape(-1, grid.row_stride)
    rows = raw.shape[0]
    cells = raw[:, : grid.column_count * grid.cell_stride].reshape(
        rows, grid.column_count, grid.cell_stride
    )
    return np.ascontiguousarray(cells[..., f.offset : f.offset + dtype.itemsize]).view(dtype)[
        ..., 0
    ]
