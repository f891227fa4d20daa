"""edgefirst_msgs/msg/RadarCube CDR: our by-offset codec against rosbags' typestore."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from support.radar import make_frame

from rdbev_data.errors import DecodeError
from rdbev_data.radar import (
    RADAR_CUBE_MSGDEF,
    RADAR_CUBE_MSGTYPE,
    EncodeError,
    RadarCubeDim,
    decode_radar_cube_msg,
    encode_radar_cube_msg,
)
from rdbev_data.records import BinProperties, CubeFrame

UPSTREAM_MSGDEF = RADAR_CUBE_MSGDEF.replace("uint32 frame_id\n", "")
D = RadarCubeDim


@pytest.fixture(scope="module")
def typestore():
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(RADAR_CUBE_MSGDEF, RADAR_CUBE_MSGTYPE))
    store.register(get_types_from_msg(UPSTREAM_MSGDEF, "upstream_msgs/msg/RadarCube"))
    return store


def _msg(store, layout, shape, cube, *, is_complex=True, scales=None, upstream=False, frame_id=5):
    t = store.types
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=12, nanosec=34), frame_id="radar"
    )
    fields = dict(
        header=header,
        timestamp=np.uint64(2**63 + 5),
        layout=np.asarray(layout, dtype=np.uint8),
        shape=np.asarray(shape, dtype=np.uint16),
        scales=np.asarray(scales if scales is not None else [1.0] * len(layout), dtype=np.float32),
        cube=np.asarray(cube, dtype=np.int16).reshape(-1),
        is_complex=is_complex,
    )
    msgtype = "upstream_msgs/msg/RadarCube" if upstream else RADAR_CUBE_MSGTYPE
    if not upstream:
        fields["frame_id"] = frame_id
    return store.serialize_cdr(t[msgtype](**fields), msgtype)


def test_encoder_matches_rosbags_and_round_trips(typestore):
    frame = make_frame(
        (2, 3, 5, 4),
        frame_counter=77,
        sensor_time=2**40 + 3,
        time_ns=10**18,
        bin_properties=BinProperties(0.125, 0.3125, 8.0),
    )
    frame.header_stamp_ns = 12 * 10**9 + 34
    cdr = encode_radar_cube_msg(frame)
    assert cdr[:4] == b"\x00\x01\x00\x00"
    msg = typestore.deserialize_cdr(cdr, RADAR_CUBE_MSGTYPE)
    assert list(msg.layout) == [D.SEQUENCE, D.RXCHANNEL, D.RANGE, D.DOPPLER]
    assert list(msg.shape) == [2, 3, 5, 8] and msg.is_complex and msg.frame_id == 77
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (
        12,
        34,
        "radar",
    )
    assert msg.timestamp == 2**40 + 3
    assert list(msg.scales) == [1.0, 1.0, 0.3125, 0.125]
    assert typestore.serialize_cdr(msg, RADAR_CUBE_MSGTYPE) == cdr
    got = decode_radar_cube_msg(cdr, 99)
    assert np.array_equal(got.cube, frame.cube) and got.cube.dtype == np.int16
    assert (got.frame_counter, got.sensor_time, got.time_ns, got.header_stamp_ns) == (
        77,
        2**40 + 3,
        99,
        12 * 10**9 + 34,
    )
    assert got.bin_properties == BinProperties(0.125, 0.3125, 8.0)
    assert got.provenance == "radar-cube-msg" and got.complete


def test_encode_without_stamp_or_props_uses_time_ns():
    frame = make_frame((1, 1, 2, 2), time_ns=3 * 10**9 + 7, bin_properties=None)
    got = decode_radar_cube_msg(encode_radar_cube_msg(frame, frame_id="r"), 0)
    assert got.header_stamp_ns == 3 * 10**9 + 7
    assert got.bin_properties.range_per_bin_m == 1.0


@pytest.mark.parametrize("perm", list(itertools.permutations(range(4)))[::5])
def test_any_layout_order_is_transposed(typestore, perm):
    rng = np.random.default_rng(1)
    cube = rng.integers(
        -999, 999, size=(2, 3, 5, 4, 2), dtype=np.int16
    )  # chirp, rx, range, doppler
    labels = [D.SEQUENCE, D.RXCHANNEL, D.RANGE, D.DOPPLER]
    stored = cube.transpose(*perm, 4)
    layout = [labels[p] for p in perm]
    shape = list(stored.shape[:4])
    shape[-1] *= 2
    scales = [0.5 if lab == D.DOPPLER else 0.25 if lab == D.RANGE else 1.0 for lab in layout]
    got = decode_radar_cube_msg(_msg(typestore, layout, shape, stored, scales=scales), 5)
    assert np.array_equal(got.cube, cube)
    assert got.bin_properties == BinProperties(0.5, 0.25, 2.0)


def test_minimal_layout_and_extra_singleton_dims(typestore):
    cube = np.arange(5 * 4 * 2, dtype=np.int16).reshape(5, 4, 2)  # range, doppler
    got = decode_radar_cube_msg(_msg(typestore, [D.RANGE, D.DOPPLER], [5, 8], cube), 0)
    assert got.cube.shape == (1, 1, 5, 4, 2) and np.array_equal(got.cube[0, 0], cube)
    got = decode_radar_cube_msg(
        _msg(typestore, [D.AZIMUTH, D.RANGE, D.UNDEFINED, D.DOPPLER], [1, 5, 1, 8], cube), 0
    )
    assert np.array_equal(got.cube[0, 0], cube)


def test_complex_shape_not_doubled_is_accepted(typestore):
    cube = np.arange(5 * 4 * 2, dtype=np.int16).reshape(5, 4, 2)
    got = decode_radar_cube_msg(_msg(typestore, [D.RANGE, D.DOPPLER], [5, 4], cube), 0)
    assert np.array_equal(got.cube[0, 0], cube)


def test_real_cube(typestore):
    cube = np.arange(20, dtype=np.int16).reshape(5, 4)
    got = decode_radar_cube_msg(
        _msg(typestore, [D.RANGE, D.DOPPLER], [5, 4], cube, is_complex=False), 0
    )
    assert np.array_equal(got.cube[0, 0, ..., 0], cube) and not got.cube[..., 1].any()
    assert got.provenance == "radar-cube-msg-real"


def test_upstream_schema_without_frame_id(typestore):
    cube = np.arange(3 * 2 * 2, dtype=np.int16).reshape(3, 2, 2)
    cdr = _msg(typestore, [D.RANGE, D.DOPPLER], [3, 4], cube, upstream=True)
    got = decode_radar_cube_msg(cdr, 0)
    assert got.frame_counter == 0 and got.sensor_time == 2**63 + 5
    assert np.array_equal(got.cube[0, 0], cube)


def test_big_endian_cdr(typestore):
    frame = make_frame((1, 2, 3, 2))
    le = encode_radar_cube_msg(frame)
    msg = typestore.deserialize_cdr(le, RADAR_CUBE_MSGTYPE)
    be = typestore.serialize_cdr(msg, RADAR_CUBE_MSGTYPE, little_endian=False)
    assert be[:2] == b"\x00\x00"
    assert np.array_equal(decode_radar_cube_msg(be, 0).cube, frame.cube)


@pytest.mark.parametrize(
    ("layout", "shape", "n", "match"),
    [
        ([1, 9], [5, 8], 40, r"field 'layout' has unknown label 9 at dimension 1"),
        ([1, 2], [5, 8, 1], 40, r"field 'shape' has 3 entries but 'layout' has 2"),
        ([1, 2], [5, 8], 39, r"field 'cube' has 39 values but complex 'shape' \[5, 8\] needs 40"),
        ([1, 1, 2], [5, 1, 8], 40, r"field 'layout' \[1, 1, 2\] repeats RANGE"),
        ([3, 1, 2], [12, 5, 8], 480, r"has AZIMUTH of size 12; rdbev needs pre-beamforming"),
        ([5, 2], [2, 8], 16, r"field 'layout' \[5, 2\] has no RANGE dimension"),
    ],
)
def test_semantic_errors_name_the_field(typestore, layout, shape, n, match):
    cdr = _msg(typestore, layout, shape, np.zeros(n, np.int16))
    with pytest.raises(DecodeError, match=match):
        decode_radar_cube_msg(cdr, 0)


def test_real_cube_size_error(typestore):
    cdr = _msg(typestore, [1, 2], [5, 4], np.zeros(19, np.int16), is_complex=False)
    with pytest.raises(
        DecodeError, match=r"field 'cube' has 19 values but 'shape' \[5, 4\] needs 20"
    ):
        decode_radar_cube_msg(cdr, 0)


def test_framing_errors():
    cdr = encode_radar_cube_msg(make_frame((1, 1, 2, 2)))
    with pytest.raises(
        DecodeError, match=r"RadarCube CDR starts with '0002'; expected encapsulation"
    ):
        decode_radar_cube_msg(b"\x00\x02", 0)
    with pytest.raises(DecodeError, match=r"ends at byte \d+ while reading field 'cube'"):
        decode_radar_cube_msg(cdr[:-4], 0)
    with pytest.raises(DecodeError, match=r"ends at byte 4 while reading field 'header.stamp.sec'"):
        decode_radar_cube_msg(cdr[:4], 0)
    with pytest.raises(DecodeError, match=r"bytes after field 'is_complex'"):
        decode_radar_cube_msg(cdr + bytes(8), 0)
    with pytest.raises(DecodeError, match=r"field 'is_complex' is 7, not a bool"):
        decode_radar_cube_msg(cdr[:-1] + b"\x07", 0)


def test_encode_errors():
    bad = CubeFrame(cube=np.zeros((2, 2), np.int16), frame_counter=0, sensor_time=0, time_ns=0)
    with pytest.raises(EncodeError, match=r"expected int16 \(chirp, rx, range, doppler, 2\)"):
        encode_radar_cube_msg(bad)
    wide = CubeFrame(
        cube=np.zeros((1, 1, 1, 40000, 2), np.int16), frame_counter=0, sensor_time=0, time_ns=0
    )
    with pytest.raises(EncodeError, match=r"2 x doppler = 80000 exceeds uint16"):
        encode_radar_cube_msg(wide)
    with pytest.raises(EncodeError, match=r"frame_counter -3"):
        encode_radar_cube_msg(make_frame((1, 1, 1, 1), frame_counter=-3))
    with pytest.raises(EncodeError, match=r"sensor_time -1"):
        encode_radar_cube_msg(make_frame((1, 1, 1, 1), sensor_time=-1))
    with pytest.raises(EncodeError, match=r"header stamp .* does not fit builtin_interfaces/Time"):
        encode_radar_cube_msg(make_frame((1, 1, 1, 1), time_ns=2**62))
