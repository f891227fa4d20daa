"""Radar decoding through the sources stage: pcap and MCAP written, read back, decoded."""

from __future__ import annotations

import numpy as np
import pytest
from support.radar import make_frame, stream

from rdbev_data.radar import CubeAssembler, decode_radar_cube_msg, encode_radar_cube_msg

sources = pytest.importorskip("rdbev_data.sources")


def _frames():
    return [make_frame((2, 3, 20, 16), seed=k, frame_counter=k) for k in range(3)]


def _assemble(log, names):
    assembler = CubeAssembler()
    out = [f for b in log.datagram_batches(names) for f in assembler.feed(b)]
    return out + assembler.flush(), assembler.stats


def test_pcap_round_trip(tmp_path):
    frames = _frames()
    dgs = [d for f in stream(frames) for d in f]
    path = tmp_path / "radar.pcap"
    with sources.LogWriter(path, "pcap") as writer:
        for i, d in enumerate(dgs):
            writer.write_datagram(1_000 + i, 55555, d)
    log = sources.open_log(path)
    (info,) = log.streams()
    assert info.name == "udp:55555" and info.kind == "radar-datagrams"
    out, stats = _assemble(log, ["udp:55555"])
    assert [f.frame_counter for f in out] == [0, 1, 2]
    assert all(np.array_equal(a.cube, b.cube) for a, b in zip(out, frames, strict=True))
    assert [f.time_ns for f in out] == [1_000, 1_007, 1_014]
    assert stats.port(55555).frames_complete == 3 and stats.port(55555).datagrams == len(dgs)


def test_mcap_packets_carry_header_stamps(tmp_path):
    frames = _frames()
    dgs = [d for f in stream(frames) for d in f]
    path = tmp_path / "radar.mcap"
    with sources.LogWriter(path, "mcap") as writer:
        writer.add_stream("/radar/packets", "ethernet_msgs/msg/Packet")
        for i, d in enumerate(dgs):
            writer.write("/radar/packets", 5_000 + i, sources.encode_packet_cdr(d, 9_000 + i))
    out, _ = _assemble(sources.open_log(path), ["/radar/packets"])
    assert [f.header_stamp_ns for f in out] == [9_000, 9_007, 9_014]
    assert [f.time_ns for f in out] == [5_000, 5_007, 5_014]
    assert all(np.array_equal(a.cube, b.cube) for a, b in zip(out, frames, strict=True))


def test_radar_cube_messages(tmp_path):
    frames = _frames()
    store = sources.get_typestore()
    cdr = encode_radar_cube_msg(frames[0])
    msg = store.deserialize_cdr(cdr, "edgefirst_msgs/msg/RadarCube")
    assert store.serialize_cdr(msg, "edgefirst_msgs/msg/RadarCube") == cdr
    path = tmp_path / "cubes.mcap"
    with sources.LogWriter(path, "mcap") as writer:
        writer.add_stream("/radar/cube", "edgefirst_msgs/msg/RadarCube")
        for f in frames:
            writer.write("/radar/cube", 100 + f.frame_counter, encode_radar_cube_msg(f))
    log = sources.open_log(path)
    got = [decode_radar_cube_msg(m.payload, m.time_ns) for m in log.messages()]
    assert [g.time_ns for g in got] == [100, 101, 102]
    assert all(np.array_equal(a.cube, b.cube) for a, b in zip(got, frames, strict=True))
