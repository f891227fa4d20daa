"""Radar streams with injected faults: every complete frame survives bit-exact, every
broken one is counted under the reason it broke for, and the counters add up to what
was injected.  Also frame counter jumps and wraps, message counter wraps, cube headers
that announce the wrong size, and excess bytes after the cube."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import support.hardening as hl
from support.radar import payload_of, rewrap

from rdbev_data.radar import (
    FRAME_REASONS,
    MAX_CUBE_BYTES,
    CubeAssembler,
    FaultSpec,
    encode_cube_header,
    encode_frame_datagrams,
    inject_faults,
    make_datagram_batch,
    parse_cube_header,
)
from rdbev_data.records import CubeFrame

SHAPE = (2, 2, 6, 4)  # chirp, rx, range, doppler: 384 bytes, 5 datagrams of 120 bytes
_CUBE_AT = 8 + 24  # debug header + port header, in the start-of-frame payload


def _frames(n: int, counter0: int = 100, seed: int = 0) -> list[CubeFrame]:
    rng = np.random.default_rng(seed)
    return [
        CubeFrame(
            cube=rng.integers(-2000, 2000, size=(*SHAPE, 2), dtype=np.int16),
            frame_counter=(counter0 + k) & 0xFFFFFFFF,
            sensor_time=(k + 1) << 32,
            time_ns=k * 55_555_555,
        )
        for k in range(n)
    ]


def _encode(frames: list[CubeFrame], counter: int = 0, **kw) -> list[list[bytes]]:
    out = []
    for f in frames:
        dgs = encode_frame_datagrams(f, message_counter=counter, datagram_size=120, **kw)
        counter = (counter + len(dgs)) % 65536
        out.append(dgs)
    return out


def _assemble(datagrams: list[bytes], *, batch: int = 7, keep: bool = False):
    assembler = CubeAssembler(keep_incomplete=keep)
    out = []
    for a in range(0, len(datagrams), batch):
        part = datagrams[a : a + batch]
        out += assembler.feed(make_datagram_batch(part, np.arange(a, a + len(part)), 55555))
    out += assembler.flush()
    return out, assembler.stats.to_dict()["totals"]


def _expected_reason(frame_dgs: list[bytes], arrived: set[bytes]) -> str | None:
    """Why a frame cannot be complete (the assembler's first reason), None if it can."""
    start, *data, footer = frame_dgs
    if start not in arrived:
        return "missing_start"
    if any(d not in arrived for d in data):
        return "missing_data"
    if footer not in arrived:
        return "missing_footer"
    return None


@pytest.mark.parametrize("seed", range(6))
def test_faults_complete_frames_bit_exact_broken_ones_counted_by_reason(seed) -> None:
    frames = _frames(40, seed=seed)
    per_frame = _encode(frames)
    guard_head, *middle, guard_tail = per_frame  # undamaged ends: lost frames are counted
    spec = FaultSpec(drop=0.03, duplicate=0.05, reorder=0.05, corrupt=0.03, truncate=0.03)
    damaged, injected = inject_faults(
        [d for f in middle for d in f], spec, np.random.default_rng(100 + seed)
    )
    stream = guard_head + damaged + guard_tail
    out, totals = _assemble(stream)

    arrived = set(stream)
    reasons = [_expected_reason(f, arrived) for f in per_frame]
    gone = [k for k, f in enumerate(per_frame) if not any(d in arrived for d in f)]
    assert injected["frames_damaged"] == sum(r is not None for r in reasons)

    # complete frames: exactly the undamaged ones, bit-exact, in order
    assert [f.frame_counter for f in out] == [
        frames[k].frame_counter for k, r in enumerate(reasons) if r is None
    ]
    for f in out:
        want = frames[f.frame_counter - 100]
        np.testing.assert_array_equal(f.cube, want.cube)
        assert f.sensor_time == want.sensor_time and f.complete
    # broken frames by reason; frames with no datagram left are counted as lost
    expected = dict.fromkeys(FRAME_REASONS, 0)
    for k, r in enumerate(reasons):
        if r is not None and k not in gone:
            expected[r] += 1
    assert totals["incomplete_by_reason"] == expected
    assert totals["frames_dropped"] == expected
    assert totals["frames_complete"] == len(out)
    stats_port = totals  # one port
    assert stats_port["frames_incomplete"] + len(gone) == injected["frames_damaged"]
    # datagrams: every bad one was corrupted or truncated on purpose
    assert totals["datagrams"] == len(stream)
    assert totals["bad_datagrams"] == injected["corrupted"] + injected["truncated"]
    assert totals["bad_by_reason"]["length"] >= injected["truncated"]


@pytest.mark.parametrize("seed", range(3))
def test_duplicates_and_reordering_lose_nothing(seed) -> None:
    frames = _frames(30, seed=seed)
    spec = FaultSpec(duplicate=0.2, reorder=0.2, max_reorder_distance=3)
    stream, injected = inject_faults(
        [d for f in _encode(frames) for d in f], spec, np.random.default_rng(seed)
    )
    assert injected["duplicated"] > 0 and injected["reordered"] > 0
    out, totals = _assemble(stream, batch=5)
    assert [f.frame_counter for f in out] == [f.frame_counter for f in frames]
    for got, want in zip(out, frames, strict=True):
        np.testing.assert_array_equal(got.cube, want.cube)
    assert totals["bad_datagrams"] == 0 and totals["frames_incomplete"] == 0
    assert totals["duplicate_datagrams"] + totals["late_datagrams"] == injected["duplicated"]


def test_keep_incomplete_fills_only_what_is_missing() -> None:
    frames = _frames(12, seed=9)
    per_frame = _encode(frames)
    stream = [d for k, f in enumerate(per_frame) for j, d in enumerate(f) if (k, j) != (5, 2)]
    out, totals = _assemble(stream, keep=True)
    assert totals["frames_kept_incomplete"] == 1
    assert totals["incomplete_by_reason"]["missing_data"] == 1
    broken = [f for f in out if not f.complete]
    assert [f.frame_counter for f in broken] == [105]
    (f,) = broken
    missing = (f.cube[..., 0] == 32767) & (f.cube[..., 1] == 32767)
    assert 0 < f.missing_fraction == pytest.approx(missing.mean())
    np.testing.assert_array_equal(f.cube[~missing], frames[5].cube[~missing])
    for g in out:
        if g.complete:
            np.testing.assert_array_equal(g.cube, frames[g.frame_counter - 100].cube)


@pytest.mark.parametrize(
    ("counters", "lost", "resets"),
    [
        ([2**32 - 2, 2**32 - 1, 0, 1], 0, 0),  # frame counter wraps
        ([10, 11, 21, 22], 9, 0),  # a forward jump: 9 frames never seen
        ([10, 11, 50_000, 50_001], 0, 1),  # a jump too far to be losses: a reset
        ([500, 501, 3, 4], 0, 1),  # backwards with a start of frame: the sensor restarted
    ],
)
def test_frame_counter_jumps_and_wraps(counters, lost, resets) -> None:
    frames = [
        dataclasses.replace(f, frame_counter=c)
        for f, c in zip(_frames(len(counters)), counters, strict=True)
    ]
    out, totals = _assemble([d for f in _encode(frames, counter=65530) for d in f])
    assert [f.frame_counter for f in out] == counters
    for got, want in zip(out, frames, strict=True):
        np.testing.assert_array_equal(got.cube, want.cube)
    port = totals
    assert port["frames_complete"] == len(counters) and port["frames_incomplete"] == 0
    stats = CubeAssembler()
    for f in _encode(frames):
        stats.feed(make_datagram_batch(f, 0, 7))
    stats.flush()
    assert stats.stats.ports[7].frames_lost == lost
    assert stats.stats.ports[7].frame_counter_resets == resets


def _with_cube_header(start: bytes, **changes) -> bytes:
    payload = payload_of(start)
    header = parse_cube_header(payload, _CUBE_AT)
    raw = encode_cube_header(dataclasses.replace(header, **changes))
    return rewrap(start, payload=payload[:_CUBE_AT] + raw + payload[_CUBE_AT + len(raw) :])


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"n_range": SHAPE[2] + 1}, "missing_data"),  # announces more than was sent
        ({"n_range": 32767, "n_doppler": 32767, "n_rx": 127, "n_chirp": 127}, "bad_header"),
        ({"n_range": 0}, "bad_header"),
        ({"element_size": 3}, "bad_header"),
    ],
)
def test_wrong_cube_header_sizes_are_counted_never_allocated(changes, reason) -> None:
    frames = _frames(5)
    per_frame = _encode(frames)
    per_frame[2][0] = _with_cube_header(per_frame[2][0], **changes)
    if reason == "bad_header" and "n_chirp" in changes:
        h = parse_cube_header(payload_of(per_frame[2][0]), _CUBE_AT)
        assert h.volume_bytes > MAX_CUBE_BYTES
    out, totals = _assemble([d for f in per_frame for d in f])
    assert [f.frame_counter for f in out] == [100, 101, 103, 104]
    assert totals["frames_dropped"][reason] == 1 and totals["frames_incomplete"] == 1


def test_smaller_header_volume_means_excess_bytes_which_are_ignored() -> None:
    """A header announcing fewer range gates than sent: the frame decodes from the bytes
    the header covers, the rest is excess (as the wire format says)."""
    frames = _frames(3, seed=4)
    per_frame = _encode(frames, excess_bytes=300)
    out, totals = _assemble([d for f in per_frame for d in f])
    assert totals["frames_complete"] == 3
    for got, want in zip(out, frames, strict=True):
        np.testing.assert_array_equal(got.cube, want.cube)


def test_message_counter_wrapping_inside_a_frame() -> None:
    frames = _frames(4, seed=5)
    per_frame = _encode(frames, counter=65533)  # the counter wraps inside frame 0
    out, totals = _assemble([d for f in per_frame for d in f])
    assert totals["frames_complete"] == 4
    for got, want in zip(out, frames, strict=True):
        np.testing.assert_array_equal(got.cube, want.cube)


def test_ingest_report_counts_match_the_injected_faults(tmp_path) -> None:
    """Through the whole tool: the ``rdbev ingest --json`` report's radar totals match
    what was injected, and every stored frame is bit-exact."""
    faults = FaultSpec(drop=0.03, corrupt=0.03, truncate=0.02, duplicate=0.03)
    log = hl.write_log(tmp_path / "faulty.mcap", "mcap", seconds=2.0, faults=faults, seed=11)
    rig = hl.write_rig(tmp_path / "rig.toml")
    out = tmp_path / "ds.zarr"
    result = hl.invoke(
        ["ingest", str(log.path), "-o", str(out), "--rig", str(rig), "--json", "-"], expect=(0,)
    )
    report = json.loads(result.stdout)
    totals = report["recordings"][0]["radar"]["totals"]
    assert totals["bad_datagrams"] == log.injected["corrupted"] + log.injected["truncated"]
    assert totals["frames_incomplete"] == log.injected["frames_damaged"]
    assert totals["frames_complete"] == len(log.cubes) - log.injected["frames_damaged"]
    assert hl.check_dataset_matches_log(out, log) == report["frames"] > 0
