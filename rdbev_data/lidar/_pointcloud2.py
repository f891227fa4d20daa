"""sensor_msgs/msg/PointCloud2: decode any field layout, encode the Velodyne XYZIRT one.

Message layout (CDR): ``std_msgs/Header header`` (stamp sec int32, nanosec uint32,
frame_id string), ``uint32 height``, ``uint32 width``, ``PointField[] fields`` (name
string, offset uint32, datatype uint8, count uint32), ``bool is_bigendian``,
``uint32 point_step``, ``uint32 row_step``, ``uint8[] data``, ``bool is_dense``.

Point (row r, column c) starts at byte ``r * row_step + c * point_step`` of ``data``;
the points are read through a strided numpy view of the message bytes, so padding inside
a point and at the end of a row costs nothing.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from ..errors import DecodeError, RdbevError
from ..records import LidarFrame
from ._cdr import CdrReader, CdrWriter
from ._points import N_COLUMNS, PointColumn, empty_points, make_frame

__all__ = [
    "EncodeError",
    "PointField",
    "PointFieldType",
    "decode_pointcloud2",
    "encode_pointcloud2",
    "read_pointcloud2_layout",
]


class EncodeError(RdbevError, ValueError):
    """Arrays given to an encoder do not fit the message (length, range)."""


class PointFieldType(enum.IntEnum):
    """``sensor_msgs/msg/PointField`` datatype codes."""

    INT8 = 1
    UINT8 = 2
    INT16 = 3
    UINT16 = 4
    INT32 = 5
    UINT32 = 6
    FLOAT32 = 7
    FLOAT64 = 8

    @property
    def numpy_code(self) -> str:
        return _NUMPY_CODES[self]


_NUMPY_CODES = {
    PointFieldType.INT8: "i1",
    PointFieldType.UINT8: "u1",
    PointFieldType.INT16: "i2",
    PointFieldType.UINT16: "u2",
    PointFieldType.INT32: "i4",
    PointFieldType.UINT32: "u4",
    PointFieldType.FLOAT32: "f4",
    PointFieldType.FLOAT64: "f8",
}

# Field names that fill each output column, in order of preference.
_COLUMN_FIELD_NAMES: dict[PointColumn, tuple[str, ...]] = {
    PointColumn.x: ("x",),
    PointColumn.y: ("y",),
    PointColumn.z: ("z",),
    PointColumn.intensity: ("intensity", "i"),
}
_REQUIRED = (PointColumn.x, PointColumn.y, PointColumn.z)
_BLOCK_DTYPE = np.dtype((np.void, 4 * N_COLUMNS))
# name (uint32 length + at least the NUL) + offset + datatype + count
_MIN_POINT_FIELD_BYTES = 4 + 1 + 4 + 1 + 4


@dataclass(frozen=True)
class PointField:
    """One ``sensor_msgs/msg/PointField``: ``offset`` in bytes within a point."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class PointCloud2Layout:
    """Everything of a PointCloud2 message but its points; ``data_offset`` is the byte
    offset of ``data`` within the CDR message."""

    header_stamp_ns: int
    frame_id: str
    height: int
    width: int
    fields: tuple[PointField, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data_offset: int
    data_nbytes: int
    is_dense: bool


def read_pointcloud2_layout(cdr: bytes | memoryview) -> PointCloud2Layout:
    """Parse everything but the point data; raises :class:`DecodeError` naming the field
    and byte offset when the message is truncated or corrupt."""
    r = CdrReader(cdr, "PointCloud2")
    stamp_ns = r.stamp_ns("header.stamp")
    frame_id = r.string("header.frame_id")
    height = r.u32("height")
    width = r.u32("width")
    fields = []
    for i in range(r.sequence_length("fields", _MIN_POINT_FIELD_BYTES)):
        name = r.string(f"fields[{i}].name")
        offset = r.u32(f"fields[{i}].offset ({name!r})")
        datatype = r.u8(f"fields[{i}].datatype ({name!r})")
        count = r.u32(f"fields[{i}].count ({name!r})")
        fields.append(PointField(name, offset, datatype, count))
    is_bigendian = r.u8("is_bigendian") != 0
    point_step = r.u32("point_step")
    row_step = r.u32("row_step")
    data_nbytes = r.u32("data length")
    data_offset = r.skip(data_nbytes, f"data ({data_nbytes} bytes declared)")
    is_dense = r.u8("is_dense") != 0
    return PointCloud2Layout(
        header_stamp_ns=stamp_ns,
        frame_id=frame_id,
        height=height,
        width=width,
        fields=tuple(fields),
        is_bigendian=is_bigendian,
        point_step=point_step,
        row_step=row_step,
        data_offset=data_offset,
        data_nbytes=data_nbytes,
        is_dense=is_dense,
    )


def decode_pointcloud2(cdr: bytes | memoryview, time_ns: int) -> LidarFrame:
    """Decode a ``sensor_msgs/msg/PointCloud2`` CDR message into float32 (N, 4) x, y, z,
    intensity in the LiDAR frame (the message's ``frame_id``).

    Any field layout is read: fields of datatypes INT8..FLOAT64 at any offset, any
    ``point_step``, ``is_bigendian``, organized clouds (``height`` > 1), rows padded
    beyond ``width * point_step``, and ``row_step`` 0 (written by old drivers, taken as
    ``width * point_step``).  ``intensity`` (or ``i``) is optional and 0 when absent.
    Points with a non-finite value are dropped and counted in ``dropped_nonfinite``.
    ``time_ns`` is the log/receive time; ``header_stamp_ns`` comes from the header.
    """
    layout = read_pointcloud2_layout(cdr)
    chosen = _choose_fields(layout)
    n_points = layout.height * layout.width
    if n_points == 0:
        return make_frame(empty_points(), time_ns, layout.header_stamp_ns)
    row_step = _check_geometry(layout, chosen)
    order = ">" if layout.is_bigendian else "<"
    shape = (layout.height, layout.width)
    strides = (row_step, layout.point_step)
    block = _float32_block_offset(chosen)
    if block is not None:
        # x, y, z, intensity are 4 adjacent float32s: copy them as one 16-byte item per
        # point (4x faster than a float copy with a 4-byte inner stride), then read the
        # bytes as float32 in the cloud's byte order.
        raw = np.empty(shape, dtype=_BLOCK_DTYPE)
        raw[...] = np.ndarray(
            shape,
            dtype=_BLOCK_DTYPE,
            buffer=cdr,
            offset=layout.data_offset + block,
            strides=strides,
        )
        points = raw.reshape(-1).view(order + "f4").reshape(n_points, N_COLUMNS)
        points = points.astype(np.float32, copy=False)
    else:
        points = np.empty((n_points, N_COLUMNS), dtype=np.float32)
        grid = points.reshape(layout.height, layout.width, N_COLUMNS)
        _copy_columns(grid, cdr, layout, chosen, order, strides)
    return make_frame(points, time_ns, layout.header_stamp_ns)


def _copy_columns(
    grid: np.ndarray,
    cdr: bytes | memoryview,
    layout: PointCloud2Layout,
    chosen: dict[PointColumn, PointField],
    order: str,
    strides: tuple[int, int],
) -> None:
    # float64 values beyond float32 become inf here, and signalling NaNs (any bit pattern
    # can be one) raise the invalid flag; both are then dropped as non-finite points.
    with np.errstate(over="ignore", invalid="ignore"):
        for column in PointColumn:
            field = chosen.get(column)
            if field is None:
                grid[..., column] = 0.0
                continue
            grid[..., column] = np.ndarray(
                grid.shape[:2],
                dtype=order + PointFieldType(field.datatype).numpy_code,
                buffer=cdr,
                offset=layout.data_offset + field.offset,
                strides=strides,
            )


def _choose_fields(layout: PointCloud2Layout) -> dict[PointColumn, PointField]:
    by_name: dict[str, PointField] = {}
    for field in layout.fields:
        if field.name in by_name:
            raise DecodeError(
                f"PointCloud2: field {field.name!r} is declared twice (offsets "
                f"{by_name[field.name].offset} and {field.offset}); the layout is ambiguous"
            )
        by_name[field.name] = field
    chosen: dict[PointColumn, PointField] = {}
    for column, names in _COLUMN_FIELD_NAMES.items():
        for name in names:
            if name in by_name:
                chosen[column] = by_name[name]
                break
        else:
            if column in _REQUIRED:
                raise DecodeError(
                    f"PointCloud2: no field {column.name!r}; fields are "
                    f"{[f.name for f in layout.fields]!r}; a point cloud needs x, y and z"
                )
    return chosen


def _check_geometry(layout: PointCloud2Layout, chosen: dict[PointColumn, PointField]) -> int:
    """Check every size against the data before anything is allocated; returns the
    effective row_step."""
    for field in chosen.values():
        try:
            itemsize = np.dtype(PointFieldType(field.datatype).numpy_code).itemsize
        except ValueError:
            raise DecodeError(
                f"PointCloud2: field {field.name!r} (offset {field.offset}) has datatype "
                f"{field.datatype!r}; expected 1..8 (INT8 .. FLOAT64)"
            ) from None
        if field.offset + itemsize > layout.point_step:
            raise DecodeError(
                f"PointCloud2: field {field.name!r} at offset {field.offset} "
                f"({itemsize} bytes) does not fit in point_step {layout.point_step!r}"
            )
    row_bytes = layout.width * layout.point_step
    row_step = layout.row_step or row_bytes
    if row_step < row_bytes:
        raise DecodeError(
            f"PointCloud2: row_step {layout.row_step!r} is less than width * point_step = "
            f"{layout.width} * {layout.point_step} = {row_bytes}"
        )
    needed = (layout.height - 1) * row_step + row_bytes
    if layout.data_nbytes < needed:
        raise DecodeError(
            f"PointCloud2: data (offset {layout.data_offset}) holds {layout.data_nbytes} "
            f"bytes but height {layout.height} x width {layout.width} points with "
            f"point_step {layout.point_step} and row_step {row_step} need {needed}"
        )
    return row_step


def _float32_block_offset(chosen: dict[PointColumn, PointField]) -> int | None:
    """Offset of x when x, y, z, intensity are four consecutive float32s."""
    if len(chosen) != N_COLUMNS:
        return None
    base = chosen[PointColumn.x].offset
    for column, field in chosen.items():
        if field.datatype != PointFieldType.FLOAT32 or field.offset != base + 4 * column:
            return None
    return base


# Velodyne driver XYZIRT layout (velodyne_pointcloud, point_step 22, no padding).
_XYZIRT_FIELDS = (
    PointField("x", 0, PointFieldType.FLOAT32),
    PointField("y", 4, PointFieldType.FLOAT32),
    PointField("z", 8, PointFieldType.FLOAT32),
    PointField("intensity", 12, PointFieldType.FLOAT32),
    PointField("ring", 16, PointFieldType.UINT16),
    PointField("time", 18, PointFieldType.FLOAT32),
)
_XYZIRT_DTYPE = np.dtype(
    {
        "names": [f.name for f in _XYZIRT_FIELDS],
        "formats": ["<" + PointFieldType(f.datatype).numpy_code for f in _XYZIRT_FIELDS],
        "offsets": [f.offset for f in _XYZIRT_FIELDS],
        "itemsize": 22,
    }
)
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


def encode_pointcloud2(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    intensity: np.ndarray,
    ring: np.ndarray,
    time_s: np.ndarray,
    stamp_ns: int,
    frame_id: str = "lidar",
) -> bytes:
    """CDR (little-endian) of an unorganized ``sensor_msgs/msg/PointCloud2`` in the
    Velodyne driver's XYZIRT layout: x, y, z, intensity float32 at bytes 0, 4, 8, 12,
    ring uint16 at 16, time float32 (seconds relative to the stamp) at 18; point_step 22.

    All arrays are 1-D of one length N (metres, LiDAR frame; ring 0..65535).
    ``is_dense`` is true when no x, y or z is NaN/inf.
    """
    columns = {
        "x": x,
        "y": y,
        "z": z,
        "intensity": intensity,
        "ring": ring,
        "time": time_s,
    }
    arrays = {name: np.asarray(value) for name, value in columns.items()}
    n_points = _check_encode_arrays(arrays)
    sec = stamp_ns // 1_000_000_000
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise EncodeError(f"stamp_ns {stamp_ns!r} is outside the int32 seconds of a ROS stamp")
    if "\x00" in frame_id:
        raise EncodeError(f"frame_id {frame_id!r} contains a NUL character")
    cloud = np.empty(n_points, dtype=_XYZIRT_DTYPE)
    for name, value in arrays.items():
        cloud[name] = value
    dense = bool(
        np.isfinite(cloud["x"]).all()
        and np.isfinite(cloud["y"]).all()
        and np.isfinite(cloud["z"]).all()
    )
    w = CdrWriter()
    w.stamp_ns(int(stamp_ns))
    w.string(frame_id)
    w.u32(1)
    w.u32(n_points)
    w.u32(len(_XYZIRT_FIELDS))
    for field in _XYZIRT_FIELDS:
        w.string(field.name)
        w.u32(field.offset)
        w.u8(field.datatype)
        w.u32(field.count)
    w.u8(0)  # is_bigendian
    w.u32(_XYZIRT_DTYPE.itemsize)
    w.u32(_XYZIRT_DTYPE.itemsize * n_points)
    w.u32(cloud.nbytes)
    w.raw(cloud.tobytes())
    w.u8(1 if dense else 0)
    return w.getvalue()


def _check_encode_arrays(arrays: dict[str, np.ndarray]) -> int:
    lengths = {name: a.shape for name, a in arrays.items()}
    for name, a in arrays.items():
        if a.ndim != 1:
            raise EncodeError(f"{name} must be 1-D, got shape {a.shape!r}")
    if len({shape[0] for shape in lengths.values()}) != 1:
        raise EncodeError(f"x, y, z, intensity, ring, time_s differ in length: {lengths!r}")
    ring = arrays["ring"]
    if ring.size and (
        not np.issubdtype(ring.dtype, np.integer) or ring.min() < 0 or ring.max() > 65535
    ):
        raise EncodeError(
            f"ring must be integers in 0..65535, got dtype {ring.dtype} range "
            f"{ring.min()!r}..{ring.max()!r}"
        )
    return int(arrays["x"].shape[0])
