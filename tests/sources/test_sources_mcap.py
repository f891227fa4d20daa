"""MCAP reader on files written by the mcap library: chunking, summaries, truncation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, IndexType, Writer
from support.captures import check_cut_report, ref_mcap_units, sms_datagram

from rdbev_data.errors import SourceError, UnsupportedFormatError
from rdbev_data.records import StreamKind
from rdbev_data.sources import (
    LogWriter,
    McapLogReader,
    deserialize,
    encode_packet_cdr,
    get_typestore,
    message_definition,
    open_log,
)
from rdbev_data.sources._mcap_records import walk_mcap_records

PACKET = "ethernet_msgs/msg/Packet"


def _packet_messages(n: int, order: list[int] | None = None) -> list[tuple[int, bytes]]:
    msgs = [
        (1_000_000 + 1000 * i, encode_packet_cdr(sms_datagram(20 + i % 50, i), 5 + i))
        for i in range(n)
    ]
    return [msgs[i] for i in order] if order else msgs


def _write_mcap(
    path: Path,
    msgs: list[tuple[int, bytes]],
    *,
    chunk_size: int = 2048,
    compression: CompressionType = CompressionType.NONE,
    summary: bool = True,
    chunking: bool = True,
    encoding: str = "cdr",
    schema: tuple[str, str, bytes] | None = None,
    topic: str = "/radar",
) -> None:
    with path.open("wb") as f:
        w = Writer(
            f,
            chunk_size=chunk_size,
            compression=compression,
            use_chunking=chunking,
            index_types=IndexType.ALL if summary else IndexType.NONE,
            repeat_channels=summary,
            repeat_schemas=summary,
            use_statistics=summary,
            use_summary_offsets=summary,
        )
        w.start(profile="ros2", library="tests")
        name, enc, data = schema or (PACKET, "ros2msg", message_definition(PACKET).encode())
        sid = w.register_schema(name, enc, data)
        cid = w.register_channel(topic, encoding, sid)
        for seq, (t, data) in enumerate(msgs):
            w.add_message(cid, t, data, t, seq)
        w.finish()


def _got(reader) -> list[tuple[int, bytes]]:
    return [(m.time_ns, bytes(m.payload)) for m in reader.messages()]


@pytest.mark.parametrize(
    "layout",
    [
        {"summary": True},
        {"summary": False},
        {"chunking": False},
        {"chunking": False, "summary": False},
        {"compression": CompressionType.ZSTD},
        {"compression": CompressionType.LZ4, "summary": False},
    ],
    ids=["indexed", "no-summary", "unchunked", "unchunked-no-summary", "zstd", "lz4-no-summary"],
)
def test_layouts_give_time_ordered_messages(tmp_path: Path, layout: dict) -> None:
    rng = np.random.default_rng(1)
    order = list(range(200))
    # local disorder that spans chunk boundaries: chunks overlap in time
    for a in range(0, 200, 25):
        block = order[a : a + 25]
        rng.shuffle(block)
        order[a : a + 25] = block
    msgs = _packet_messages(200, order)
    path = tmp_path / "x.mcap"
    _write_mcap(path, msgs, **layout)
    reader = open_log(path)
    assert isinstance(reader, McapLogReader)
    assert _got(reader) == sorted(msgs)
    (s,) = reader.streams()
    assert (s.name, s.msgtype, s.kind, s.count) == (
        "/radar",
        PACKET,
        StreamKind.RADAR_DATAGRAMS,
        200,
    )
    assert (s.start_ns, s.end_ns) == (min(msgs)[0], max(msgs)[0])
    assert reader.truncated_at is None and reader.skipped == {}
    payloads = [bytes(deserialize(PACKET, cdr).payload) for _, cdr in sorted(msgs)]
    batches = list(reader.datagram_batches(["/radar"], 64))
    got = [
        b.data[b.offsets[i] : b.offsets[i + 1]].tobytes() for b in batches for i in range(len(b))
    ]
    assert got == payloads


def _message_ends(data: bytes, msgs: list[tuple[int, bytes]]) -> list[int]:
    """File offset just after each message's bytes (uncompressed files: found verbatim)."""
    return [data.index(cdr) + len(cdr) for _, cdr in msgs]


def test_truncated_uncompressed_keeps_every_complete_message(tmp_path: Path) -> None:
    msgs = _packet_messages(60)
    full = tmp_path / "full.mcap"
    _write_mcap(full, msgs, chunk_size=1024)
    data = full.read_bytes()
    ends = _message_ends(data, msgs)
    cut_path = tmp_path / "cut.mcap"
    for cut in range(9, len(data), max(1, len(data) // 200)):
        cut_path.write_bytes(data[:cut])
        reader = open_log(cut_path)
        got = _got(reader)
        complete = sum(1 for e in ends if e <= cut)
        assert got == msgs[: len(got)]
        assert len(got) == complete, cut  # uncompressed chunks cut short are read too
        if cut < ends[-1]:
            assert any("cut short" in w or "data-end" in w for w in reader.warnings)


@pytest.mark.parametrize(
    "layout",
    [
        {},
        {"chunking": False},
        {"compression": CompressionType.LZ4},
        {"compression": CompressionType.ZSTD},
        {"chunk_size": 1 << 20, "summary": False},
    ],
    ids=["chunks", "unchunked", "lz4", "zstd", "one-chunk-no-summary"],
)
def test_a_cut_file_reports_where_it_stopped(tmp_path: Path, layout: dict) -> None:
    """``truncated_at`` is the first record the reader could not take (a record inside
    an uncompressed chunk, a compressed chunk whole), not the chunk holding it."""
    msgs = _packet_messages(60)
    full = tmp_path / "full.mcap"
    _write_mcap(full, msgs, **{"chunk_size": 1024, **layout})
    data = full.read_bytes()
    units = ref_mcap_units(data)
    assert sum(u.messages for u in units) == len(msgs)
    near_ends = {e + d for u in units for e in (u.end,) for d in (-1, 0, 1)}
    cut_path = tmp_path / "cut.mcap"
    for cut in sorted({*range(9, len(data), max(1, len(data) // 150)), *near_ends}):
        if not 9 <= cut < len(data):
            continue
        cut_path.write_bytes(data[:cut])
        reader = open_log(cut_path)
        got = _got(reader)
        assert got == msgs[: len(got)]
        check_cut_report(units, cut, reader.truncated_at, len(got))


def test_truncated_zstd_keeps_complete_chunks(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    msgs = _packet_messages(80)
    full = tmp_path / "full.mcap"
    _write_mcap(full, msgs, chunk_size=1024, compression=CompressionType.ZSTD)
    data = full.read_bytes()
    with full.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 5
    cut_path = tmp_path / "cut.mcap"
    for cut in range(9, len(data), max(1, len(data) // 120)):
        cut_path.write_bytes(data[:cut])
        reader = open_log(cut_path)
        got = _got(reader)
        done = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        expected = sum(1 for t, _ in msgs if done and t <= max(c.message_end_time for c in done))
        assert got == msgs[: len(got)] and len(got) >= expected


def test_strict_mode_raises_after_delivering(tmp_path: Path) -> None:
    msgs = _packet_messages(30)
    full = tmp_path / "x.mcap"
    _write_mcap(full, msgs, chunk_size=512)
    data = full.read_bytes()
    full.write_bytes(data[: len(data) // 2])
    reader = McapLogReader(full, strict=True)
    with pytest.raises(SourceError, match=r"MCAP record cut short at byte \d+ of \d+"):
        reader.streams()


def test_corrupt_chunk_is_counted_and_others_kept(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    msgs = _packet_messages(50)
    path = tmp_path / "x.mcap"
    _write_mcap(path, msgs, chunk_size=1024, compression=CompressionType.ZSTD)
    with path.open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length - 20
    data[middle : middle + 8] = b"\xff" * 8
    path.write_bytes(bytes(data))
    reader = open_log(path)
    got = _got(reader)
    lost = [m for m in msgs if chunk.message_start_time <= m[0] <= chunk.message_end_time]
    assert got == [m for m in msgs if m not in lost]
    assert reader.skipped == {"corrupt_chunk": 1}
    assert f"MCAP chunk at byte {chunk.chunk_start_offset} skipped" in reader.warnings[0]
    list(reader.messages())
    assert reader.skipped == {"corrupt_chunk": 1}  # counted once


def test_ros1_encoded_channel_is_converted(tmp_path: Path) -> None:
    store = get_typestore()
    msgs = _packet_messages(10)
    ros1 = [(t, bytes(store.cdr_to_ros1(cdr, PACKET))) for t, cdr in msgs]
    text = "std_msgs/Header header\nuint8[4] sender_ip\nuint16 sender_port\nuint8[4] receiver_ip\nuint16 receiver_port\nuint8[] payload\n"
    path = tmp_path / "ros1.mcap"
    _write_mcap(
        path, ros1, encoding="ros1", schema=("ethernet_msgs/Packet", "ros1msg", text.encode())
    )
    reader = open_log(path)
    (s,) = reader.streams()
    assert (s.msgtype, s.serialization) == (PACKET, "ros1")
    assert _got(reader) == msgs
    batches = list(reader.datagram_batches(["/radar"]))
    assert [bytes(deserialize(PACKET, c).payload) for _, c in msgs] == [
        batches[0].data[batches[0].offsets[i] : batches[0].offsets[i + 1]].tobytes()
        for i in range(10)
    ]


def test_embedded_unknown_type_is_registered(tmp_path: Path) -> None:
    text = "uint16 receiver_port\nuint8[] payload\nstring note\n"
    store = get_typestore()
    assert "rdbev_test_msgs/msg/Blob" not in store.fielddefs
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys import get_typestore as fresh

    other = fresh(__import__("rosbags.typesys", fromlist=["Stores"]).Stores.EMPTY)
    other.register(get_types_from_msg(text, "rdbev_test_msgs/msg/Blob"))
    Blob = other.types["rdbev_test_msgs/msg/Blob"]
    msgs = [
        (
            10 + i,
            bytes(
                other.serialize_cdr(
                    Blob(receiver_port=7, payload=np.full(i, 3, np.uint8), note="n"),
                    "rdbev_test_msgs/msg/Blob",
                )
            ),
        )
        for i in range(5)
    ]
    path = tmp_path / "blob.mcap"
    _write_mcap(
        path, msgs, schema=("rdbev_test_msgs/msg/Blob", "ros2msg", text.encode()), topic="/blob"
    )
    reader = open_log(path)
    assert reader.streams()[0].kind is StreamKind.OTHER
    assert deserialize("rdbev_test_msgs/msg/Blob", msgs[2][1]).note == "n"
    (batch,) = reader.datagram_batches(["/blob"])
    assert batch.offsets.tolist() == [0, 0, 1, 3, 6, 10] and (batch.udp_port == 7).all()
    assert (batch.header_stamp_ns == -1).all()


def test_json_channel_is_raw(tmp_path: Path) -> None:
    path = tmp_path / "j.mcap"
    _write_mcap(
        path, [(5, b'{"a": 1}')], encoding="json", schema=("Thing", "jsonschema", b"{}"), topic="/j"
    )
    reader = open_log(path)
    (s,) = reader.streams()
    assert (s.serialization, s.kind, s.msgtype) == ("json", StreamKind.OTHER, "Thing")
    assert _got(reader) == [(5, b'{"a": 1}')]


def test_empty_and_bad_mcap(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    _write_mcap(path, [])
    reader = open_log(path)
    assert reader.streams()[0].count == 0 and list(reader.messages()) == []
    path.write_bytes(b"\x89MCA")
    with pytest.raises(SourceError, match="MCAP magic cut short at byte 4"):
        McapLogReader(path)
    path.write_bytes(b"\x89MCAP0\r\n")
    reader = McapLogReader(path)
    assert reader.streams() == [] and reader.truncated_at == 8
    path.write_bytes(b"PK\x03\x04" + bytes(40))
    with pytest.raises(UnsupportedFormatError, match="not an MCAP file"):
        McapLogReader(path)


def test_walk_kernel_matches_reference() -> None:
    import struct

    records = [(3, b"abc"), (5, b""), (6, bytes(300))]
    blob = b"".join(bytes([op]) + struct.pack("<Q", len(b)) + b for op, b in records)
    buf = np.frombuffer(blob + b"\x05\x10", np.uint8)
    op, body, length = np.empty(8, np.uint8), np.empty(8, np.int64), np.empty(8, np.int64)
    n, pos, status, need = walk_mcap_records(buf, 0, buf.shape[0], op, body, length)
    ref, p = [], 0
    while p + 9 <= len(blob):
        (ln,) = struct.unpack_from("<Q", blob, p + 1)
        ref.append((blob[p], p + 9, ln))
        p += 9 + ln
    assert [(int(op[i]), int(body[i]), int(length[i])) for i in range(n)] == ref
    assert (pos, status, need) == (len(blob), 1, 9)


def test_logwriter_mcap_many_chunks_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    big = bytes(1400)
    with LogWriter(path, "mcap", compression="none") as w:
        w.add_stream("/radar", PACKET)
        for i in range(4000):
            w.write("/radar", 10 * i, encode_packet_cdr(big, i))
    reader = open_log(path)
    assert reader.streams()[0].count == 4000
    assert sum(len(b) for b in reader.datagram_batches(["/radar"])) == 4000


def test_malformed_packet_messages_are_counted_once(tmp_path: Path) -> None:
    msgs = _packet_messages(10)
    broken = [
        (t, cdr[: len(cdr) // 2]) if i in (2, 7) else (t, cdr) for i, (t, cdr) in enumerate(msgs)
    ]
    path = tmp_path / "x.mcap"
    _write_mcap(path, broken)
    reader = open_log(path)
    for _ in range(2):
        assert sum(len(b) for b in reader.datagram_batches(["/radar"])) == 8
        assert reader.skipped == {"malformed_message": 2}
    assert "could not be parsed (fields run past the message end)" in reader.warnings[0]
    reader = open_log(path)
    (batch,) = reader.datagram_batches(["/radar"], payload_field="sender_ip")
    assert len(batch) == 8 and reader.skipped == {"malformed_message": 2}
    assert "the deserializer refused them" in reader.warnings[0]
    assert batch.time_ns.tolist() == [t for i, (t, _) in enumerate(msgs) if i not in (2, 7)]
