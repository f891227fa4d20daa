"""Fuzzing (hypothesis, bounded for CI) of every decoder that reads untrusted bytes.

Only the project's own errors (:class:`~rdbev_data.errors.RdbevError`) may escape; the
targets live in ``support.fuzz_targets`` (shared with ``benchmarks/bench_fuzz.py``,
which runs them for 100,000 inputs each).  Below the properties: regression tests for
each crash the fuzzers found, with the exact input.
"""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import support.fuzz_targets as ft
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import child_env

from rdbev_data.config import load_rig, rig_from_dict
from rdbev_data.errors import ConfigError

FUZZ = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
ops = st.lists(
    st.tuples(st.integers(0, 63), st.integers(0, 2**31 - 1), st.integers(0, 2**31 - 1)),
    min_size=1,
    max_size=8,
)

SMS_SEEDS = ft.sms_seeds()
PC2_SEEDS = ft.pointcloud2_seeds()
CUBE_SEEDS = ft.radar_cube_seeds()


@pytest.fixture(scope="module")
def log_seeds(tmp_path_factory) -> tuple[dict[str, bytes], Path]:
    folder = tmp_path_factory.mktemp("fuzz-logs")
    return ft.log_file_seeds(folder / "seeds"), folder


@FUZZ
@given(
    st.sampled_from(range(len(SMS_SEEDS))),
    ops,
    st.integers(1, 4),
    st.booleans(),
    st.booleans(),
)
def test_sms_assembly_survives_damaged_streams(seed, mutations, n_batches, keep, two_ports):
    dgs = ft.mutate_datagrams(SMS_SEEDS[seed], mutations)
    ft.run_sms(dgs, n_batches, keep, two_ports)


def test_sms_target_decodes_its_seeds() -> None:
    """The seeds are valid: every frame comes out (the fuzzer mutates real streams)."""
    from rdbev_data.radar import CubeAssembler, make_datagram_batch

    for dgs in SMS_SEEDS:
        assembler = CubeAssembler()
        frames = assembler.feed(make_datagram_batch(dgs, 0, 55555)) + assembler.flush()
        assert len(frames) == 3 and assembler.stats.bad_datagrams == 0


@FUZZ
@given(st.sampled_from(range(len(PC2_SEEDS))), ops)
def test_pointcloud2_survives_mutations(seed, mutations):
    ft.run_pointcloud2(ft.mutate_bytes(PC2_SEEDS[seed], mutations))


@FUZZ
@given(st.sampled_from(range(len(CUBE_SEEDS))), ops)
def test_radar_cube_msg_survives_mutations(seed, mutations):
    ft.run_radar_cube(ft.mutate_bytes(CUBE_SEEDS[seed], mutations))


def test_byte_seeds_decode() -> None:
    for cdr in PC2_SEEDS:
        assert ft.decode_pointcloud2(cdr, 0).points.shape[0] > 0
    for cdr in CUBE_SEEDS:
        assert ft.decode_radar_cube_msg(cdr, 0).cube.ndim == 5
    for cdr in ft.velodyne_seeds():
        assert ft.decode_velodyne_scan(cdr, 0).points.shape[0] > 0


@pytest.mark.parametrize("fmt", ["pcap", "pcapng", "mcap", "rosbag1"])
def test_log_file_seeds_read(log_seeds, fmt) -> None:
    seeds, folder = log_seeds
    path = folder / f"ok.{fmt}"
    path.write_bytes(seeds[fmt])
    reader = ft.open_log(path)
    assert reader.format == fmt
    assert sum(1 for _ in reader.messages()) > 0 and reader.truncated_at is None


@pytest.mark.parametrize("fmt", ["pcap", "pcapng", "mcap"])
def test_log_files_survive_mutations(log_seeds, fmt) -> None:
    seeds, folder = log_seeds

    @FUZZ
    @given(ops)
    def check(mutations):
        ft.run_log_file(ft.mutate_bytes(seeds[fmt], mutations), fmt, folder)

    check()


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 9), st.integers(0, 2**16), st.integers(0, 2**16))))
def test_rig_dicts(mutations):
    ft.run_rig_dict(ft.mutate_rig_dict(ft.rig_dict_seed(), mutations))


@FUZZ
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(),
        lambda inner: st.lists(inner) | st.dictionaries(st.text(), inner),
        max_leaves=12,
    )
)
def test_rig_from_arbitrary_json_values(value):
    data = value if isinstance(value, dict) else {"radar": {"chirp_tx": value}}
    ft.run_rig_dict(data)


def test_rig_texts(tmp_path) -> None:
    seed = ft.rig_text_seed()

    @FUZZ
    @given(ops)
    def check(mutations):
        ft.run_rig_text(ft.mutate_bytes(seed, mutations), tmp_path)

    check()


def test_velodyne_in_a_child_process() -> None:
    """velodyne-decoder is C++: a crash would kill the runner, so the target runs in a
    child (the fuzz loop of ``support.fuzz_targets``); it must exit cleanly and report
    no failure."""
    proc = subprocess.run(
        [sys.executable, "-m", "support.fuzz_targets", "velodyne", "--inputs", "300"],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, (
        f"velodyne fuzz child died with code {proc.returncode} (negative = signal): "
        f"{proc.stderr[-2000:]}"
    )
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["inputs"] == 300 and result["failures"] == {}


# -- regressions found by the fuzzers ---------------------------------------------------------


def test_rig_file_that_is_not_utf8_is_a_config_error(tmp_path) -> None:
    path = tmp_path / "rig.toml"
    path.write_bytes(b"name = 'caf\xe9'\n")
    with pytest.raises(ConfigError, match=r"rig.toml: not UTF-8 text \(byte 11"):
        load_rig(path)


def test_rig_number_beyond_float_range_is_a_config_error(tmp_path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text("[radar]\nx_m = 1" + "0" * 400 + "\n")
    with pytest.raises(ConfigError, match=r"radar.x_m = 10+ is too large for a number"):
        load_rig(path)


@pytest.mark.parametrize("entry", ["a", None, 1.5, True])
def test_rig_chirp_tx_entries_must_be_integers(entry) -> None:
    with pytest.raises(ConfigError, match=r"radar.chirp_tx\[1\]\[0\] = .* must be an integer"):
        rig_from_dict({"radar": {"chirp_tx": [[0], [entry]]}})


def _pcapng_with_idb(idb_body: bytes) -> tuple[bytes, int]:
    """A section header, one (possibly hostile) interface block, one good packet after it;
    returns the bytes and the offset of the interface block."""
    shb = ft.build_pcapng([ft.Section()])
    n = 12 + len(idb_body)
    idb = struct.pack("<II", 1, n) + idb_body + struct.pack("<I", n)
    return shb + idb, len(shb)


def _idb_body(*options: tuple[int, bytes], declared: int | None = None) -> bytes:
    body = struct.pack("<HHI", 1, 0, 0)
    for code, value in options:
        length = len(value) if declared is None else declared
        body += struct.pack("<HH", code, length) + value + b"\0" * (-len(value) % 4)
    return body


@pytest.mark.parametrize(
    ("body", "why"),
    [
        (b"", r"12 bytes long, less than 20"),
        (_idb_body((9, b"\x7f")), r"timestamp resolution 10\^-127 s"),
        (_idb_body((9, b"\xff")), r"timestamp resolution 2\^-127 s"),
        (_idb_body((14, struct.pack("<q", -(2**62)))), r"timestamp offset -4611686018427387904 s"),
        (_idb_body((2, b"eth0"), declared=200), r"option 2 of 200 bytes running past"),
    ],
)
def test_pcapng_unusable_interface_block_stops_reading_there(tmp_path, body, why) -> None:
    data, at = _pcapng_with_idb(body)
    path = tmp_path / "bad.pcapng"
    path.write_bytes(data)
    reader = ft.open_log(path)
    assert reader.streams() == []
    assert reader.truncated_at == at
    assert re.search(f"interface description block unusable \\({why}", reader.warnings[0])


def test_pcapng_packet_block_shorter_than_its_header_is_corrupt(tmp_path) -> None:
    good = ft.build_pcapng([ft.Section(interfaces=[(1, None, 0)])])
    path = tmp_path / "short-epb.pcapng"
    path.write_bytes(good + struct.pack("<IIIII", 6, 20, 0, 0, 20))
    reader = ft.open_log(path)
    assert reader.streams() == [] and reader.truncated_at == len(good)
    assert "pcapng block with an impossible length" in reader.warnings[0]


def _mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset of the record, body length) of every top-level MCAP record."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((op, pos, length))
        pos += 9 + length
    return out


def test_mcap_damaged_message_index_falls_back_to_scanning(log_seeds, tmp_path) -> None:
    seeds, _ = log_seeds
    data = bytearray(seeds["mcap"])
    index = [r for r in _mcap_records(bytes(data)) if r[0] == 0x07]
    assert index, "the seed MCAP has message index records"
    _, at, _ = index[0]
    struct.pack_into("<I", data, at + 9 + 2, 7)  # entries length: not a multiple of 16
    path = tmp_path / "bad-index.mcap"
    path.write_bytes(bytes(data))
    reader = ft.open_log(path)
    counts = {s.name: s.count for s in reader.streams()}
    assert counts == {"/radar/packets": 6, "/lidar/points": 2}
    assert sum(1 for _ in reader.messages()) == 8


def test_mcap_chunk_declaring_a_huge_uncompressed_size_is_skipped(log_seeds, tmp_path) -> None:
    seeds, _ = log_seeds
    data = bytearray(seeds["mcap"])
    chunks = [r for r in _mcap_records(bytes(data)) if r[0] == 0x06]
    _, at, _ = chunks[0]
    struct.pack_into("<Q", data, at + 9 + 16, 2**63)  # uncompressed_size
    path = tmp_path / "bomb.mcap"
    path.write_bytes(bytes(data))
    reader = ft.open_log(path)
    assert sum(1 for _ in reader.messages()) == 0
    assert reader.skipped == {"corrupt_chunk": 1}
    assert re.search(
        r"chunk at byte \d+ skipped: chunk declares 9223372036854775808", reader.warnings[-1]
    )


def _mcap_with_one_zstd_chunk(records: bytes, declared: int, content_size: bool) -> bytes:
    """Magic, header, one zstd chunk holding ``records`` that declares ``declared``
    uncompressed bytes, data end; no summary or footer (the reader scans)."""
    import zstandard

    compressed = zstandard.ZstdCompressor(write_content_size=content_size).compress(records)
    body = (
        struct.pack("<QQQI", 0, 0, declared, 0)
        + struct.pack("<I", 4)
        + b"zstd"
        + struct.pack("<Q", len(compressed))
        + compressed
    )
    header = struct.pack("<I", 4) + b"ros2" + struct.pack("<I", 0)
    return (
        b"\x89MCAP0\r\n"
        + bytes([0x01])
        + struct.pack("<Q", len(header))
        + header
        + bytes([0x06])
        + struct.pack("<Q", len(body))
        + body
        + bytes([0x0F])
        + struct.pack("<Q", 4)
        + b"\0\0\0\0"
    )


def _chunk_records(data: bytes) -> bytes:
    import zstandard

    ((_, at, _),) = [r for r in _mcap_records(data) if r[0] == 0x06][:1]
    body = at + 9
    (clen,) = struct.unpack_from("<I", data, body + 28)
    (rlen,) = struct.unpack_from("<Q", data, body + 32 + clen)
    start = body + 32 + clen + 8
    return zstandard.ZstdDecompressor().decompress(data[start : start + rlen])


def test_mcap_zstd_chunk_declaring_gigabytes_allocates_nothing_of_it(log_seeds, tmp_path) -> None:
    """A zstd frame without a content size and a chunk claiming 4 GiB: zstandard's
    decompress(max_output_size=) would allocate the claim; the reader (in a child limited
    to 2 GiB of address space) skips the chunk as corrupt instead."""
    seeds, _ = log_seeds
    records = _chunk_records(seeds["mcap"])
    path = tmp_path / "claim.mcap"
    path.write_bytes(_mcap_with_one_zstd_chunk(records, 1 << 32, content_size=False))
    child = (
        "import resource, sys, json; resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))\n"
        "from rdbev_data.sources import open_log\n"
        "r = open_log(sys.argv[1]); n = sum(1 for _ in r.messages())\n"
        "print(json.dumps([n, r.skipped, r.warnings]))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", child, str(path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    n, skipped, warnings = json.loads(proc.stdout)
    assert n == 0 and skipped == {"corrupt_chunk": 1}
    assert any(f"inflates to {len(records)} bytes; it declares 4294967296" in w for w in warnings)


@pytest.mark.parametrize("content_size", [True, False])
def test_mcap_zstd_chunk_with_the_true_size_reads(log_seeds, tmp_path, content_size) -> None:
    seeds, _ = log_seeds
    records = _chunk_records(seeds["mcap"])
    path = tmp_path / "ok.mcap"
    path.write_bytes(_mcap_with_one_zstd_chunk(records, len(records), content_size))
    reader = ft.open_log(path)
    assert sum(1 for _ in reader.messages()) == 8 and reader.skipped == {}


def test_pointcloud2_signalling_nan_is_dropped_without_a_warning() -> None:
    """float64 fields holding a signalling NaN (found by bench_fuzz: numpy warned
    'invalid value encountered in cast' on stderr)."""
    cdr = bytearray(ft._generic_cloud(False, False))
    row_step_at = cdr.index(struct.pack("<I", 5 * 32))  # row_step, then the data length
    data_at = cdr.index(struct.pack("<I", 5 * 32), row_step_at + 4) + 4
    cdr[data_at : data_at + 8] = struct.pack("<Q", 0x7FF0000000000001)  # x of point 0
    ft.run_pointcloud2(bytes(cdr))
    frame = ft.decode_pointcloud2(bytes(cdr), 0)
    assert frame.points.shape == (4, 4) and frame.dropped_nonfinite == 1
