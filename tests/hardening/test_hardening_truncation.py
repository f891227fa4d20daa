"""Logs cut short at many byte offsets: ``rdbev inspect`` and ``rdbev ingest`` either take
the complete part and say where the log stopped, or fail with one error line (exit 1);
never a traceback.  Every container that allows partial delivery (pcap, pcapng, MCAP with
and without chunks, uncompressed or compressed) must ingest the frames before the cut,
bit-exact, and report where it stopped: at or before the cut, no earlier than the last
record complete before it, with every message before that offset delivered."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import support.hardening as hl
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from support.captures import (
    Unit,
    check_cut_report,
    ref_mcap_units,
    ref_pcap_units,
    ref_pcapng_units,
)

from rdbev_data.sync import pair_frames

pytestmark = pytest.mark.slow

_TOLERANCE_NS = int(round(500 / 18 * 1e6))  # the ingest default: half a radar period
_CHUNK_BYTES = 16 << 10  # small chunks: a cut leaves whole chunks before it
# MCAP layouts the rdbev writer does not make: (compression, chunked)
_MCAP_LAYOUTS = {
    "mcap-chunks": (CompressionType.NONE, True),
    "mcap-unchunked": (CompressionType.NONE, False),
    "mcap-lz4": (CompressionType.LZ4, True),
}


def _rewrite_mcap(src: Path, dst: Path, compression: CompressionType, chunked: bool) -> None:
    """The records of the MCAP ``src`` written again in another layout."""
    with src.open("rb") as fi, dst.open("wb") as fo:
        reader = make_reader(fi)
        w = Writer(fo, chunk_size=_CHUNK_BYTES, compression=compression, use_chunking=chunked)
        w.start(profile="ros2", library="rdbev tests")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                sid = schemas[schema.id] if schema is not None else 0
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, sid
                )
            w.add_message(
                channels[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        w.finish()


def _build(kind: str, root: Path) -> tuple[hl.SynthLog, Path]:
    """(log, the file of it that gets cut)."""
    root.mkdir(parents=True, exist_ok=True)
    if kind == "pcap":
        log = hl.write_log(root / "drive_pcap", "pcap", seconds=0.5, seed=1)
        return log, log.path / "radar.pcap"
    if kind == "pcapng":
        log = hl.write_pcapng_log(root / "drive_pcapng", seconds=0.5, seed=2)
        return log, log.path / "radar.pcapng"
    if kind == "mcap":
        log = hl.write_uncompressed_mcap_log(root / "drive.mcap", seconds=0.5, seed=3)
        return log, log.path
    if kind == "mcap-zstd":
        log = hl.write_log(root / "drive_zstd.mcap", "mcap", seconds=0.5, seed=4)
        return log, log.path
    if kind in _MCAP_LAYOUTS:
        log = hl.write_log(root / "zstd.mcap", "mcap", seconds=0.5, seed=7)
        path = root / f"drive_{kind}.mcap"
        _rewrite_mcap(log.path, path, *_MCAP_LAYOUTS[kind])
        log.path.unlink()
        log.path = path
        return log, path
    if kind == "rosbag1":
        log = hl.write_log(root / "drive.bag", "rosbag1", seconds=0.5, seed=5)
        return log, log.path
    fmt, folder = {
        "rosbag2-mcap": ("rosbag2", "drive_bag"),
        "rosbag2-sqlite3": ("rosbag2-sqlite3", "drive_sqlite"),
    }[kind]
    log = hl.write_log(root / folder, fmt, seconds=0.5, seed=6)
    (storage,) = [p for p in log.path.iterdir() if p.suffix in (".mcap", ".db3")]
    return log, storage


def _units(kind: str, data: bytes) -> list[Unit]:
    """What a reader can take of the cut file, record by record ([] where the container
    promises nothing for a cut file)."""
    if kind == "pcap":
        return ref_pcap_units(data)
    if kind == "pcapng":
        return ref_pcapng_units(data)
    if kind.startswith("mcap") or kind == "rosbag2-mcap":
        return ref_mcap_units(data)
    return []


def _message_ends(units: list[Unit]) -> list[int]:
    return [u.end for u in units if u.messages]


def _cuts(kind: str, data: bytes) -> list[int]:
    """Offsets to cut at: inside the magic and header, inside a record header, a
    datagram or a chunk, exactly at a record boundary, inside the summary."""
    size = len(data)
    cuts = {0, 3, 20, size // 7, size // 3 + 5, size // 2, (3 * size) // 4 + 1, size - 30, size - 1}
    ends = _message_ends(_units(kind, data))
    if ends:
        cuts |= {ends[0] - 5, ends[len(ends) // 3] + 7, ends[len(ends) // 2], ends[-1] - 40}
    return sorted(c for c in cuts if 0 <= c < size)


def _cut_copy(log: hl.SynthLog, cut_file: Path, offset: int, dst: Path) -> tuple[Path, Path]:
    """A copy of the log (file or folder) with ``cut_file`` cut at ``offset``: (the
    copy, its cut file)."""
    if log.path.is_dir():
        shutil.copytree(log.path, dst)
        target = dst / cut_file.relative_to(log.path)
    else:
        dst = dst.with_suffix(log.path.suffix)
        shutil.copy(log.path, dst)
        target = dst
    with target.open("r+b") as fh:
        fh.truncate(offset)
    return dst, target


def _check_reported_stop(kind: str, data: bytes, offset: int, target: Path, src: dict) -> None:
    """The report's ``truncated_at`` for the cut file is the reader's and tight (see
    :func:`check_cut_report`), checked against the messages a reader delivers from it."""
    reader = hl.open_log(target)
    got = sum(1 for _ in reader.messages())
    assert src["truncated_at"] == reader.truncated_at, (src, reader.warnings)
    check_cut_report(_units(kind, data), offset, src["truncated_at"], got)


def _expected_frames(kind: str, log: hl.SynthLog, data: bytes, offset: int) -> int | None:
    """Frames a partial reader must deliver from the log cut at ``offset`` (None where
    the container does not promise partial delivery)."""
    units = _units(kind, data)
    if not units:
        return None
    complete = sum(u.messages for u in units if u.end <= offset)
    if kind not in ("pcap", "pcapng"):
        order = [m.stream for m in hl.open_log(log.path).messages()]
        head = order[:complete]
        got = hl.delivered_before(log, head.count(hl.RADAR_TOPIC), head.count(hl.LIDAR_TOPIC))
    else:  # the radar capture is cut, lidar.mcap beside it is whole
        got = hl.delivered_before(log, complete, None)
    if not got.radar or not got.lidar:
        return 0
    pairs = pair_frames(
        np.array(log.radar_times)[got.radar], np.array(log.lidar_times)[got.lidar], _TOLERANCE_NS
    )
    return len(pairs)


KINDS = [
    "pcap",
    "pcapng",
    "mcap",
    *_MCAP_LAYOUTS,
    "mcap-zstd",
    "rosbag1",
    "rosbag2-mcap",
    "rosbag2-sqlite3",
]


@pytest.mark.parametrize("kind", KINDS)
def test_cut_logs_ingest_their_complete_part_or_fail_in_one_line(tmp_path, kind) -> None:
    log, cut_file = _build(kind, tmp_path / "logs")
    rig = hl.write_rig(tmp_path / "rig.toml")
    data = cut_file.read_bytes()
    outcomes = []
    for offset in _cuts(kind, data):
        where, target = _cut_copy(log, cut_file, offset, tmp_path / f"cut{offset}")
        inspected = hl.invoke(["inspect", str(where), "--json", "-"])
        out = tmp_path / f"cut{offset}.zarr"
        result = hl.invoke(["ingest", str(where), "-o", str(out), "--rig", str(rig), "--json", "-"])
        expected = _expected_frames(kind, log, data, offset)
        outcomes.append((offset, result.exit_code))
        if result.exit_code == 1:
            assert not expected, (
                f"{kind} cut at {offset}: {expected} frames lie before the cut but ingest "
                f"failed: {result.stderr}"
            )
            continue
        report = json.loads(result.stdout)
        assert hl.check_dataset_matches_log(out, log) == report["frames"]
        assert hl.invoke(["validate", str(out)], expect=(0,))
        if expected is not None:
            assert report["frames"] == expected, f"{kind} cut at {offset}"
        if offset < len(data) and expected is not None:
            # the report says where the cut log stopped (a cut on a record boundary of a
            # capture cannot be told from a whole file)
            (src,) = [
                s
                for s in report["recordings"][0]["log"]["sources"]
                if Path(s["path"]).name == where.name or Path(s["path"]).suffix == cut_file.suffix
            ]
            units = _units(kind, data)
            ends = _message_ends(units)
            _check_reported_stop(kind, data, offset, target, src)
            if kind not in ("pcap", "pcapng") and offset >= ends[-1]:
                # every message was read; only the summary is gone, and the report says so
                assert any("no MCAP footer" in w for w in src["warnings"]), src
            elif offset not in {u.end for u in units}:
                assert any("cut short" in w for w in src["warnings"]), src
            inspected_src = [
                s for s in json.loads(inspected.stdout)["sources"] if s["path"] == src["path"]
            ]
            if inspected.exit_code == 0 and src["truncated_at"] is not None:
                assert inspected_src[0]["truncated_at"] == src["truncated_at"]
    # the cuts exercised both outcomes where the container allows partial delivery
    codes = {code for _, code in outcomes}
    if kind in ("pcap", "pcapng", "mcap", *_MCAP_LAYOUTS):
        assert codes == {0, 1}, outcomes


@pytest.mark.parametrize("kind", ["mcap", "mcap-unchunked"])
def test_the_human_ingest_report_says_where_a_cut_log_stopped(tmp_path, kind) -> None:
    log, cut_file = _build(kind, tmp_path / "logs")
    rig = hl.write_rig(tmp_path / "rig.toml")
    data = cut_file.read_bytes()
    offset = (3 * len(data)) // 4 + 1
    where, target = _cut_copy(log, cut_file, offset, tmp_path / "cut")
    args = ["ingest", str(where), "--rig", str(rig)]
    report = json.loads(hl.invoke([*args, "-o", str(tmp_path / "a.zarr"), "--json", "-"]).stdout)
    (src,) = report["recordings"][0]["log"]["sources"]
    assert src["truncated_at"] is not None
    _check_reported_stop(kind, data, offset, target, src)  # near the cut, not at the chunk
    human = hl.invoke([*args, "-o", str(tmp_path / "b.zarr")], expect=(0,)).stdout
    assert (
        f"    log cut short: reading {where} stopped at byte {src['truncated_at']} of "
        f"{src['size_bytes']}\n"
    ) in human
    whole = hl.invoke(["ingest", str(log.path), "--rig", str(rig), "-o", str(tmp_path / "c.zarr")])
    assert "cut short" not in whole.stdout


@pytest.mark.parametrize("kind", ["pcap", "pcapng", "mcap", *_MCAP_LAYOUTS, "mcap-zstd"])
def test_the_reported_stop_is_a_file_offset_across_read_windows(
    tmp_path, monkeypatch, kind
) -> None:
    """Readers walk a file in windows; with 4 KiB ones a log of ~100 KiB spans many, and
    the offset reported for a cut must still be the file's, tight (``check_cut_report``)."""
    from rdbev_data.sources._window import Window

    monkeypatch.setattr(Window.__init__, "__defaults__", (4096,))
    log, cut_file = _build(kind, tmp_path / "logs")
    data = cut_file.read_bytes()
    units = _units(kind, data)
    path = tmp_path / f"cut{cut_file.suffix}"
    for cut in range(len(data) // 10, len(data), len(data) // 23):
        path.write_bytes(data[:cut])
        reader = hl.open_log(path)
        got = sum(1 for _ in reader.messages())
        check_cut_report(units, cut, reader.truncated_at, got)
