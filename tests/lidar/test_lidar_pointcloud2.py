"""decode_pointcloud2 / encode_pointcloud2 against rosbags' independent CDR serializer."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from rdbev_data.errors import DecodeError
from rdbev_data.lidar import (
    EncodeError,
    PointColumn,
    PointFieldType,
    decode_lidar,
    decode_pointcloud2,
    encode_pointcloud2,
    read_pointcloud2_layout,
)

TS = get_typestore(Stores.ROS2_HUMBLE)
PC2 = TS.types["sensor_msgs/msg/PointCloud2"]
PF = TS.types["sensor_msgs/msg/PointField"]
HEADER = TS.types["std_msgs/msg/Header"]
TIME = TS.types["builtin_interfaces/msg/Time"]
STAMP_NS = 1_585_897_255_376_374_245
LOG_NS = STAMP_NS + 1_000_000


@dataclass
class Cloud:
    """A PointCloud2 to serialize: ``fields`` are (name, offset, datatype); ``values``
    maps field name -> array (height, width)."""

    fields: list[tuple[str, int, int]]
    values: dict[str, np.ndarray]
    point_step: int
    height: int = 1
    row_pad: int = 0
    big_endian: bool = False
    row_step_zero: bool = False
    cdr_little_endian: bool = True
    extra: dict[str, int] = field(default_factory=dict)

    @property
    def width(self) -> int:
        return next(iter(self.values.values())).shape[1]

    def data(self) -> np.ndarray:
        order = ">" if self.big_endian else "<"
        dtype = np.dtype(
            {
                "names": [f[0] for f in self.fields],
                "formats": [order + PointFieldType(f[2]).numpy_code for f in self.fields],
                "offsets": [f[1] for f in self.fields],
                "itemsize": self.point_step,
            }
        )
        row_bytes = self.width * self.point_step + self.row_pad
        buf = np.zeros(self.height * row_bytes, dtype=np.uint8)
        for r in range(self.height):
            row = np.zeros(self.width, dtype=dtype)
            for name, _, _ in self.fields:
                row[name] = self.values[name][r]
            buf[r * row_bytes : r * row_bytes + row.nbytes] = np.frombuffer(row.tobytes(), np.uint8)
        return buf

    def cdr(self) -> bytes:
        row_step = 0 if self.row_step_zero else self.width * self.point_step + self.row_pad
        msg = PC2(
            header=HEADER(
                stamp=TIME(sec=STAMP_NS // 10**9, nanosec=STAMP_NS % 10**9), frame_id="velodyne"
            ),
            height=self.height,
            width=self.width,
            fields=[PF(name=n, offset=o, datatype=d, count=1) for n, o, d in self.fields],
            is_bigendian=self.big_endian,
            point_step=self.point_step,
            row_step=row_step,
            data=self.data(),
            is_dense=False,
        )
        return bytes(
            TS.serialize_cdr(
                msg, "sensor_msgs/msg/PointCloud2", little_endian=self.cdr_little_endian
            )
        )

    def expected(self, intensity: str | None = "intensity") -> np.ndarray:
        cols = [self.values[n].reshape(-1).astype(np.float32) for n in ("x", "y", "z")]
        if intensity is None:
            cols.append(np.zeros_like(cols[0]))
        else:
            cols.append(self.values[intensity].reshape(-1).astype(np.float32))
        pts = np.stack(cols, axis=1)
        return pts[np.isfinite(pts).all(axis=1)]


F32, F64, U8, U16, I16, U32 = (
    PointFieldType.FLOAT32,
    PointFieldType.FLOAT64,
    PointFieldType.UINT8,
    PointFieldType.UINT16,
    PointFieldType.INT16,
    PointFieldType.UINT32,
)


XYZ = [("x", 0, F32), ("y", 4, F32), ("z", 8, F32)]
XYZIRT = [*XYZ, ("intensity", 12, F32), ("ring", 16, U16), ("time", 18, F32)]  # velodyne driver


@dataclass(frozen=True)
class Layout:
    """A field layout seen in the wild: ``shape`` (height, width) of the cloud, the
    fields drawn as integers, and the field the decoder takes as intensity."""

    fields: list[tuple[str, int, int]]
    point_step: int
    shape: tuple[int, int]
    ints: tuple[str, ...] = ()
    row_pad: int = 0
    intensity: str | None = "intensity"

    def cloud(self, rng: np.random.Generator, **options) -> Cloud:
        """Random values (floats, then integers, each in field offset order)."""
        by_offset = sorted(self.fields, key=lambda f: f[1])
        names = [f[0] for f in by_offset if f[0] not in self.ints]
        names += [f[0] for f in by_offset if f[0] in self.ints]
        values = {
            n: rng.integers(0, 200, self.shape) if n in self.ints else rng.normal(0, 30, self.shape)
            for n in names
        }
        height = self.shape[0]
        return Cloud(
            self.fields, values, self.point_step, height=height, row_pad=self.row_pad, **options
        )


_LAYOUTS = {
    # x y z float32, intensity uint8, ring uint16 at an odd offset
    "step18": Layout(
        [*XYZ, ("intensity", 12, U8), ("ring", 13, U16)], 18, (1, 57), ("intensity", "ring")
    ),
    "step22": Layout(XYZIRT, 22, (1, 64), ("ring",)),
    # PCL PointXYZIRT with padding after z
    "step32": Layout(
        [*XYZ, ("intensity", 16, F32), ("ring", 20, U16), ("time", 24, F32)], 32, (1, 40), ("ring",)
    ),
    # height 4, rows padded by 8 bytes
    "organized": Layout([*XYZ, ("intensity", 12, F32)], 16, (4, 25), row_pad=8),
    # doubles, int16 intensity named "i", fields out of order
    "float64_i": Layout(
        [("i", 24, I16), ("z", 16, F64), ("x", 0, F64), ("y", 8, F64)],
        26,
        (1, 30),
        ("i",),
        intensity="i",
    ),
    "no_intensity": Layout(XYZ, 12, (1, 20), intensity=None),
    # x y z pad, intensity f4, t u32, reflectivity u16, ring u8, ..., 48 bytes
    "ouster": Layout(
        [
            *XYZ,
            ("intensity", 16, F32),
            ("t", 20, U32),
            ("reflectivity", 24, U16),
            ("ring", 26, U8),
            ("range", 32, U32),
        ],
        48,
        (2, 16),
        ("t", "reflectivity", "ring", "range"),
    ),
}
# a layout above written differently: (layout, Cloud options)
_VARIANTS = {
    "bigendian": ("step32", {"big_endian": True}),
    "cdr_bigendian": ("step22", {"cdr_little_endian": False}),  # point data little-endian
    "row_step_zero": ("step22", {"row_step_zero": True}),
}


def _layout(name: str, rng: np.random.Generator) -> tuple[Cloud, str | None]:
    """The cloud of a named layout or variant and its intensity field name."""
    base, options = _VARIANTS.get(name, (name, {}))
    layout = _LAYOUTS[base]
    return layout.cloud(rng, **options), layout.intensity


LAYOUTS = [
    "step18",
    "step22",
    "step32",
    "bigendian",
    "cdr_bigendian",
    "organized",
    "row_step_zero",
    "float64_i",
    "no_intensity",
    "ouster",
]


@pytest.mark.parametrize("name", LAYOUTS)
def test_decode_layouts_from_rosbags_serializer(name: str) -> None:
    cloud, intensity = _layout(name, np.random.default_rng(LAYOUTS.index(name)))
    frame = decode_pointcloud2(cloud.cdr(), LOG_NS)
    np.testing.assert_array_equal(frame.points, cloud.expected(intensity))
    assert frame.points.dtype == np.float32 and frame.points.shape[1] == len(PointColumn)
    assert frame.time_ns == LOG_NS
    assert frame.header_stamp_ns == STAMP_NS
    assert frame.dropped_nonfinite == 0


def test_nonfinite_points_are_dropped_and_counted() -> None:
    cloud, _ = _layout("step22", np.random.default_rng(3))
    cloud.values["x"][0, [1, 5]] = np.nan
    cloud.values["z"][0, 7] = np.inf
    cloud.values["intensity"][0, 9] = -np.inf
    frame = decode_pointcloud2(cloud.cdr(), LOG_NS)
    assert frame.dropped_nonfinite == 4
    assert frame.points.shape == (cloud.width - 4, 4)
    np.testing.assert_array_equal(frame.points, cloud.expected())


def test_float64_beyond_float32_range_counts_as_nonfinite() -> None:
    cloud, _ = _layout("float64_i", np.random.default_rng(4))
    cloud.values["y"][0, 2] = 1e300
    frame = decode_pointcloud2(cloud.cdr(), LOG_NS)
    assert frame.dropped_nonfinite == 1
    assert frame.points.shape[0] == cloud.width - 1


def test_memoryview_input() -> None:
    cloud, _ = _layout("organized", np.random.default_rng(1))
    frame = decode_pointcloud2(memoryview(cloud.cdr()), LOG_NS)
    np.testing.assert_array_equal(frame.points, cloud.expected())


def test_empty_cloud() -> None:
    cloud = Cloud(XYZ, {n: np.zeros((1, 0)) for n in "xyz"}, 12)
    frame = decode_pointcloud2(cloud.cdr(), LOG_NS)
    assert frame.points.shape == (0, 4) and frame.points.dtype == np.float32


def test_layout_reader_fields() -> None:
    cloud, _ = _layout("organized", np.random.default_rng(0))
    layout = read_pointcloud2_layout(cloud.cdr())
    assert (layout.height, layout.width, layout.point_step, layout.row_step) == (4, 25, 16, 408)
    assert [f.name for f in layout.fields] == ["x", "y", "z", "intensity"]
    assert layout.frame_id == "velodyne" and layout.data_nbytes == 4 * 408


# --- encoder ---------------------------------------------------------------------


def _xyzirt(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "x": rng.normal(0, 30, n).astype(np.float32),
        "y": rng.normal(0, 30, n).astype(np.float32),
        "z": rng.normal(0, 3, n).astype(np.float32),
        "intensity": rng.integers(0, 256, n).astype(np.float32),
        "ring": rng.integers(0, 128, n).astype(np.uint16),
        "time_s": rng.uniform(-0.1, 0, n).astype(np.float32),
    }


def test_encoder_bytes_equal_rosbags_serializer() -> None:
    arrays = _xyzirt(100)
    ours = encode_pointcloud2(**arrays, stamp_ns=STAMP_NS, frame_id="velodyne")
    cloud = Cloud(
        XYZIRT, {("time" if k == "time_s" else k): v[None, :] for k, v in arrays.items()}, 22
    )
    msg = TS.deserialize_cdr(cloud.cdr(), "sensor_msgs/msg/PointCloud2")
    msg.is_dense = True
    theirs = bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
    assert ours == theirs


def test_encoder_round_trip_and_rosbags_reads_it() -> None:
    arrays = _xyzirt(1000, seed=1)
    cdr = encode_pointcloud2(**arrays, stamp_ns=STAMP_NS)
    frame = decode_pointcloud2(cdr, LOG_NS)
    expected = np.stack([arrays["x"], arrays["y"], arrays["z"], arrays["intensity"]], axis=1)
    np.testing.assert_array_equal(frame.points, expected)
    assert frame.header_stamp_ns == STAMP_NS
    msg = TS.deserialize_cdr(cdr, "sensor_msgs/msg/PointCloud2")
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 1000, 22, 22000)
    assert msg.header.frame_id == "lidar" and msg.is_dense
    rings = np.frombuffer(
        msg.data.tobytes(),
        np.dtype({"names": ["r"], "formats": ["<u2"], "offsets": [16], "itemsize": 22}),
    )
    np.testing.assert_array_equal(rings["r"], arrays["ring"])


def test_encoder_marks_nan_cloud_not_dense_and_decoder_drops_it() -> None:
    arrays = _xyzirt(10, seed=2)
    arrays["y"][3] = np.nan
    cdr = encode_pointcloud2(**arrays, stamp_ns=0)
    assert not TS.deserialize_cdr(cdr, "sensor_msgs/msg/PointCloud2").is_dense
    frame = decode_pointcloud2(cdr, 0)
    assert frame.dropped_nonfinite == 1 and frame.points.shape == (9, 4)


def test_encoder_negative_stamp_round_trips() -> None:
    cdr = encode_pointcloud2(**_xyzirt(2), stamp_ns=-1_500_000_000)
    assert decode_pointcloud2(cdr, 0).header_stamp_ns == -1_500_000_000


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"x": np.zeros(3)}, "differ in length"),
        ({"y": np.zeros((5, 1))}, "must be 1-D"),
        ({"ring": np.full(5, 70000)}, "ring must be integers in 0..65535"),
        ({"ring": np.full(5, 1.5)}, "ring must be integers"),
        ({"stamp_ns": 2**31 * 10**9}, "outside the int32 seconds"),
        ({"frame_id": "a\x00b"}, "contains a NUL"),
    ],
)
def test_encoder_errors(change: dict, match: str) -> None:
    kwargs: dict = {**_xyzirt(5), "stamp_ns": 0, "frame_id": "lidar", **change}
    with pytest.raises(EncodeError, match=match):
        encode_pointcloud2(**kwargs)


# --- malformed messages ----------------------------------------------------------


def _xyz_cloud(**kwargs) -> Cloud:
    fields = kwargs.pop("fields", XYZ)
    values = {f[0]: np.ones((1, 4)) for f in fields}
    return Cloud(fields, values, kwargs.pop("point_step", 12), **kwargs)


def _patch_u32(cdr: bytes, offset: int, value: int) -> bytes:
    return cdr[:offset] + struct.pack("<I", value) + cdr[offset + 4 :]


def _offsets(cdr: bytes) -> dict[str, int]:
    """Byte offsets of a few u32 fields of an xyz cloud with frame_id "velodyne"."""
    layout = read_pointcloud2_layout(cdr)
    data_len_at = layout.data_offset - 4
    frame_id_end = 4 + 8 + 4 + len("velodyne\x00")  # CDR header, stamp, length, text
    return {
        "height": 4 + -(-(frame_id_end - 4) // 4) * 4,  # aligned to 4 after the CDR header
        "data_len": data_len_at,
        "row_step": data_len_at - 4,
        "point_step": data_len_at - 8,
    }


def _shrink_point_step(cdr: bytes, point_step: int) -> bytes:
    return _patch_u32(cdr, _offsets(cdr)["point_step"], point_step)


def test_offsets_helper_matches_message() -> None:
    cdr = _xyz_cloud().cdr()
    at = _offsets(cdr)
    assert struct.unpack_from("<I", cdr, at["height"])[0] == 1
    assert struct.unpack_from("<I", cdr, at["height"] + 4)[0] == 4
    assert struct.unpack_from("<I", cdr, at["point_step"])[0] == 12


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (
            lambda: _xyz_cloud(fields=[("x", 0, F32), ("z", 8, F32)]).cdr(),
            r"no field 'y'; fields are \['x', 'z'\]",
        ),
        (
            lambda: (
                _xyz_cloud(fields=[("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("q", 4, F32)])
                .cdr()
                .replace(b"q\x00", b"x\x00")
            ),
            r"'x' is declared twice \(offsets 0 and 4\)",
        ),
        (
            lambda: _shrink_point_step(
                _xyz_cloud(
                    fields=[("x", 0, F32), ("y", 4, F32), ("z", 10, F32)], point_step=14
                ).cdr(),
                12,
            ),
            r"'z' at offset 10 \(4 bytes\) does not fit in point_step 12",
        ),
        (
            lambda: _patch_u32(_xyz_cloud().cdr(), _offsets(_xyz_cloud().cdr())["row_step"], 40),
            "row_step 40 is less than width",
        ),
        (
            lambda: _patch_u32(_xyz_cloud().cdr(), _offsets(_xyz_cloud().cdr())["height"], 2),
            r"holds 48 bytes but height 2 x width 4 .* need 96",
        ),
        (
            lambda: _patch_u32(_xyz_cloud().cdr(), _offsets(_xyz_cloud().cdr())["data_len"], 10**6),
            r"data \(1000000 bytes declared\) at offset \d+ needs 1000000 bytes",
        ),
        (
            lambda: _xyz_cloud().cdr()[:-10],
            r"data \(48 bytes declared\) at offset \d+ needs 48 bytes",
        ),
        (lambda: _xyz_cloud().cdr()[:-1], r"is_dense at offset \d+ needs 1 bytes"),
        (lambda: _xyz_cloud().cdr()[:30], r"at offset \d+ needs 4 bytes"),
        (lambda: b"\x00\x01", "fewer than the 4-byte CDR header"),
        (lambda: b"\x00\x03\x00\x00" + bytes(40), "representation id '0003'"),
    ],
)
def test_malformed_messages(make, match: str) -> None:
    with pytest.raises(DecodeError, match=match):
        decode_pointcloud2(make(), LOG_NS)


def test_bad_datatype_names_field() -> None:
    cdr = _xyz_cloud().cdr()
    layout = read_pointcloud2_layout(cdr)
    assert layout.fields[1].datatype == F32
    # name "y\0" (2 bytes), padding to 4 (2), offset (4), then the datatype byte
    y_datatype_at = cdr.index(b"y\x00") + 2 + 2 + 4
    assert cdr[y_datatype_at] == F32
    bad = cdr[:y_datatype_at] + bytes([9]) + cdr[y_datatype_at + 1 :]
    with pytest.raises(DecodeError, match=r"field 'y' \(offset 4\) has datatype 9; expected 1..8"):
        decode_pointcloud2(bad, 0)


def test_absurd_sizes_fail_before_allocating() -> None:
    cdr = _xyz_cloud().cdr()
    at = _offsets(cdr)
    huge = _patch_u32(_patch_u32(cdr, at["height"], 2**31), at["height"] + 4, 2**31)
    huge = _patch_u32(huge, at["row_step"], 0)
    with pytest.raises(
        DecodeError, match="holds 48 bytes but height 2147483648 x width 2147483648"
    ):
        decode_pointcloud2(huge, 0)
    fields_len_at = at["height"] + 8
    with pytest.raises(DecodeError, match=r"fields length 4294967295 at offset \d+ needs at least"):
        decode_pointcloud2(_patch_u32(cdr, fields_len_at, 2**32 - 1), 0)


def test_bad_stamp_and_frame_id() -> None:
    cdr = _xyz_cloud().cdr()
    bad_ns = _patch_u32(cdr, 8, 1_000_000_000)
    with pytest.raises(DecodeError, match=r"header.stamp.nanosec = 1000000000 at offset 8"):
        decode_pointcloud2(bad_ns, 0)
    frame_at = cdr.index(b"velodyne")
    bad_utf8 = cdr[:frame_at] + b"\xff" + cdr[frame_at + 1 :]
    with pytest.raises(DecodeError, match="header.frame_id at offset 16 is not UTF-8"):
        decode_pointcloud2(bad_utf8, 0)


def test_registry_dispatch() -> None:
    cdr = encode_pointcloud2(**_xyzirt(7), stamp_ns=5)
    for msgtype in ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2"):
        assert decode_lidar(msgtype, cdr, 9).points.shape == (7, 4)
    with pytest.raises(
        DecodeError,
        match=r"no LiDAR decoder for message type 'sensor_msgs/msg/LaserScan'; supported: sensor_msgs/msg/PointCloud2, velodyne_msgs/msg/VelodyneScan",
    ):
        decode_lidar("sensor_msgs/msg/LaserScan", cdr, 9)


# --- properties --------------------------------------------------------------------

_TYPES = [PointFieldType.INT8, U8, I16, U16, PointFieldType.INT32, U32, F32, F64]


@st.composite
def random_clouds(draw) -> tuple[Cloud, str | None]:
    names = ["x", "y", "z"]
    intensity = draw(st.sampled_from([None, "intensity", "i"]))
    extra = draw(
        st.lists(st.sampled_from(["ring", "time", "t", "ambient"]), unique=True, max_size=3)
    )
    names += ([intensity] if intensity else []) + extra
    order = draw(st.permutations(names))
    fields, offset = [], 0
    for name in order:
        dtype = PointFieldType(draw(st.sampled_from(_TYPES)))
        offset += draw(st.integers(0, 5))  # padding, unaligned offsets included
        fields.append((name, offset, int(dtype)))
        offset += np.dtype(dtype.numpy_code).itemsize
    point_step = offset + draw(st.integers(0, 6))
    height = draw(st.integers(1, 4))
    width = draw(st.integers(0, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    values = {}
    for name, _, dt in fields:
        code = PointFieldType(dt).numpy_code
        if code.startswith("f"):
            v = rng.normal(0, 100, (height, width))
            v[rng.random((height, width)) < 0.1] = np.nan
        else:
            info = np.iinfo(code)
            v = rng.integers(info.min, info.max, (height, width), endpoint=True)
        values[name] = v
    cloud = Cloud(
        fields,
        values,
        point_step,
        height=height,
        row_pad=draw(st.integers(0, 9)),
        big_endian=draw(st.booleans()),
        row_step_zero=False,
        cdr_little_endian=draw(st.booleans()),
    )
    if cloud.row_pad == 0:
        cloud.row_step_zero = draw(st.booleans())
    return cloud, intensity


@settings(max_examples=150, deadline=None)
@given(random_clouds())
def test_random_layouts_decode_like_independent_encoder(case: tuple[Cloud, str | None]) -> None:
    cloud, intensity = case
    frame = decode_pointcloud2(cloud.cdr(), LOG_NS)
    expected = cloud.expected(intensity)
    np.testing.assert_array_equal(frame.points, expected)
    assert frame.dropped_nonfinite == cloud.height * cloud.width - expected.shape[0]


@settings(max_examples=50, deadline=None)
@given(
    st.integers(0, 300),
    st.integers(-(2**31) * 10**9, (2**31 - 1) * 10**9 + 999_999_999),
    st.text(
        alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)),
        max_size=12,
    ),
    st.integers(0, 2**32 - 1),
)
def test_encode_decode_round_trip(n: int, stamp_ns: int, frame_id: str, seed: int) -> None:
    arrays = _xyzirt(n, seed)
    cdr = encode_pointcloud2(**arrays, stamp_ns=stamp_ns, frame_id=frame_id)
    frame = decode_pointcloud2(cdr, 1)
    layout = read_pointcloud2_layout(cdr)
    assert layout.frame_id == frame_id and frame.header_stamp_ns == stamp_ns
    expected = np.stack([arrays[k] for k in ("x", "y", "z", "intensity")], axis=1)
    np.testing.assert_array_equal(frame.points, expected)
    msg = TS.deserialize_cdr(cdr, "sensor_msgs/msg/PointCloud2")
    assert msg.header.frame_id == frame_id and msg.width == n
