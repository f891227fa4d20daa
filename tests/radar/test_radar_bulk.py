"""Bulk batch parsing against the single-datagram parser, on valid and garbage input."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rdbev_data.errors import DecodeError
from rdbev_data.radar import (
    BAD_REASONS,
    BadReason,
    ParsedDatagrams,
    encode_sms_header,
    make_datagram_batch,
    parse_datagrams,
    parse_sms_header,
)

from .reference import parse_datagrams_reference


def reference(dg: bytes) -> dict:
    """What parse_datagrams must say about one datagram, from the scalar parser."""
    out = {
        "reason": 0,
        "message_counter": -1,
        "frame_counter": -1,
        "debug_flags": -1,
        "port_id": -1,
    }
    try:
        h = parse_sms_header(dg)
    except DecodeError as exc:
        out["reason"] = BAD_REASONS.index(str(exc).split(":")[0]) + 1
        return out
    payload = dg[h.header_length : h.header_length + h.payload_length]
    out["message_counter"] = -1 if h.message_counter is None else h.message_counter
    if h.app_protocol == 5:
        if len(payload) < 8 or payload[4] > 3:
            out["reason"] = BadReason.DEBUG_HEADER
            out["message_counter"] = out["message_counter"]
            return out
        out["frame_counter"], out["debug_flags"] = struct.unpack_from(">IB", payload)
        if payload[4] in (1, 3) and len(payload) >= 32:
            (out["port_id"],) = struct.unpack_from(">I", payload, 8)
    elif h.app_protocol == 8 and h.segmentation is None:
        if len(payload) < 24:
            out["reason"] = BadReason.PORT_HEADER
            return out
        (out["port_id"],) = struct.unpack_from(">I", payload)
    return out


def check(datagrams: list[bytes]) -> None:
    batch = make_datagram_batch(datagrams)
    p = parse_datagrams(batch.data, batch.offsets)
    assert len(p) == len(datagrams)
    for i, dg in enumerate(datagrams):
        want = reference(dg)
        got = {
            "reason": int(p.reason[i]),
            "message_counter": int(p.message_counter[i]),
            "frame_counter": int(p.frame_counter[i]),
            "debug_flags": int(p.debug_flags[i]),
            "port_id": int(p.port_id[i]),
        }
        if want["reason"]:
            got = {"reason": got["reason"]}
            want = {"reason": want["reason"]}
        assert got == want, (i, dg.hex())


@st.composite
def datagrams(draw):
    app = draw(st.sampled_from([5, 5, 5, 6, 8, 8, 3]))
    if app == 5:
        payload = struct.pack(">IB3x", draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 5)))
        payload += draw(st.binary(max_size=40))
        payload = payload[: draw(st.integers(0, len(payload)))]
    else:
        payload = draw(st.binary(max_size=40))
    dg = (
        encode_sms_header(
            len(payload),
            app,
            message_counter=draw(st.none() | st.integers(0, 65535)),
            client_id=draw(st.none() | st.integers(0, 2**32 - 1)),
            data_id=draw(st.none() | st.integers(0, 65535)),
            segmentation=draw(st.none() | st.integers(0, 65535)),
        )
        + payload
        + draw(st.binary(max_size=3))
    )
    mutation = draw(st.sampled_from(["none", "none", "flip", "truncate", "garbage"]))
    if mutation == "flip" and dg:
        buf = bytearray(dg)
        buf[draw(st.integers(0, len(dg) - 1))] ^= 1 << draw(st.integers(0, 7))
        dg = bytes(buf)
    elif mutation == "truncate":
        dg = dg[: draw(st.integers(0, len(dg)))]
    elif mutation == "garbage":
        dg = draw(st.binary(max_size=60))
    return dg


@settings(max_examples=100, deadline=None)
@given(st.lists(datagrams(), min_size=1, max_size=20))
def test_bulk_matches_scalar_parser(dgs):
    check(dgs)


@settings(max_examples=200, deadline=None)
@given(st.lists(datagrams(), min_size=1, max_size=30))
def test_kernel_matches_the_numpy_formulation(dgs):
    """Every field, also those meaningless for bad datagrams, as the numpy code gave."""
    batch = make_datagram_batch(dgs)
    got = parse_datagrams(batch.data, batch.offsets)
    want = parse_datagrams_reference(batch.data, batch.offsets)
    for name in (f.name for f in dataclasses.fields(ParsedDatagrams)):
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name


def test_each_reason_is_detected():
    good = encode_sms_header(24, 8) + bytes(24)
    crc = bytearray(good)
    crc[10] ^= 1
    cases = {
        "start_byte": b"\x00" + good[1:],
        "header_length": good[:2] + b"\x10" + good[3:],
        "length": good[:-1],
        "crc": bytes(crc),
        "debug_header": encode_sms_header(5, 5) + bytes(5),
        "port_header": encode_sms_header(10, 8) + bytes(10),
    }
    batch = make_datagram_batch([good, *cases.values(), b"", b"\x7e"])
    p = parse_datagrams(batch.data, batch.offsets)
    names = ["ok", *BAD_REASONS]
    assert [names[r] for r in p.reason] == ["ok", *cases, "length", "length"]


def test_empty_batch_and_tiny_buffer():
    batch = make_datagram_batch([])
    assert len(parse_datagrams(batch.data, batch.offsets)) == 0
    batch = make_datagram_batch([b"\x7e\x01"])
    assert parse_datagrams(batch.data, batch.offsets).reason.tolist() == [BadReason.LENGTH]


def test_make_datagram_batch():
    batch = make_datagram_batch(
        [b"ab", b"", b"cde"], [1, 2, 3], 9, stream="udp:9", header_stamp_ns=[4, 5, 6]
    )
    assert len(batch) == 3
    assert batch.offsets.tolist() == [0, 2, 2, 5]
    assert bytes(batch.data) == b"abcde"
    assert batch.time_ns.tolist() == [1, 2, 3] and batch.udp_port.tolist() == [9, 9, 9]
    assert batch.header_stamp_ns.tolist() == [4, 5, 6] and batch.stream == "udp:9"
    assert batch.udp_port.dtype == np.int32 and batch.time_ns.dtype == np.int64
    with pytest.raises(ValueError, match=r"time_ns has shape \(2,\); give one value or 3 values"):
        make_datagram_batch([b"a", b"b", b"c"], [1, 2])
