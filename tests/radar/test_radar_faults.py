"""Fault injection: counts are what was injected, and the assembler's report matches."""

from __future__ import annotations

import numpy as np
import pytest
from support.radar import batch_of, make_frame, stream

from rdbev_data.errors import SimError
from rdbev_data.radar import FAULT_COUNTS, CubeAssembler, FaultSpec, inject_faults


def _stream(n_frames=30, seed=0):
    frames = [
        make_frame((1, 2, 6, 8), seed=seed + k, frame_counter=k, udp_port=55555)
        for k in range(n_frames)
    ]
    per_frame = stream(frames, datagram_size=100)
    return frames, [d for f in per_frame for d in f]


def _assemble(datagrams, **kw):
    assembler = CubeAssembler(**kw)
    out = assembler.feed(batch_of(datagrams, time_ns=np.arange(len(datagrams))))
    out += assembler.flush()
    return out, assembler.stats.port(55555)


def test_no_faults_is_identity():
    _, dgs = _stream(3)
    out, counts = inject_faults(dgs, FaultSpec(), np.random.default_rng(0))
    assert out == dgs and counts == dict.fromkeys(FAULT_COUNTS, 0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_drops_account_exactly(seed):
    frames, dgs = _stream(seed=seed)
    faulted, counts = inject_faults(dgs, FaultSpec(drop=0.02), np.random.default_rng(seed))
    assert counts["dropped"] > 0 and len(faulted) == len(dgs) - counts["dropped"]
    out, s = _assemble(faulted)
    assert s.frames_incomplete == counts["frames_damaged"] > 0
    assert s.frames_complete == len(frames) - counts["frames_damaged"]
    assert sum(s.frames_dropped.values()) == counts["frames_damaged"]
    for got in out:  # every surviving frame is intact
        assert np.array_equal(got.cube, frames[got.frame_counter].cube)


def test_corrupt_and_truncate_are_bad_datagrams():
    frames, dgs = _stream(seed=9)
    spec = FaultSpec(corrupt=0.02, truncate=0.02)
    faulted, counts = inject_faults(dgs, spec, np.random.default_rng(9))
    assert counts["corrupted"] > 0 and counts["truncated"] > 0 and len(faulted) == len(dgs)
    out, s = _assemble(faulted)
    assert s.bad_datagrams == counts["corrupted"] + counts["truncated"]
    assert s.bad_by_reason["length"] >= counts["truncated"]
    assert s.frames_incomplete == counts["frames_damaged"]
    for got in out:
        assert np.array_equal(got.cube, frames[got.frame_counter].cube)


def test_duplicates_and_reorder_are_harmless():
    frames, dgs = _stream(seed=4)
    spec = FaultSpec(duplicate=0.05, reorder=0.05, max_reorder_distance=3)
    faulted, counts = inject_faults(dgs, spec, np.random.default_rng(4))
    assert counts["duplicated"] > 0 and counts["reordered"] > 0 and counts["frames_damaged"] == 0
    assert len(faulted) == len(dgs) + counts["duplicated"]
    out, s = _assemble(faulted)
    assert s.frames_complete == len(frames) and s.frames_incomplete == 0
    assert s.duplicate_datagrams + s.late_datagrams == counts["duplicated"]
    for got, want in zip(out, frames, strict=True):
        assert np.array_equal(got.cube, want.cube)


def test_everything_at_once():
    frames, dgs = _stream(seed=7)
    spec = FaultSpec(drop=0.01, duplicate=0.03, reorder=0.03, corrupt=0.01, truncate=0.01)
    faulted, counts = inject_faults(dgs, spec, np.random.default_rng(7))
    out, s = _assemble(faulted, keep_incomplete=True)
    assert s.bad_datagrams == counts["corrupted"] + counts["truncated"]
    assert s.frames_incomplete == counts["frames_damaged"] > 0
    assert s.frames_complete + s.frames_incomplete == len(frames)
    assert len(out) == s.frames_complete + s.frames_kept_incomplete
    assert sum(f.complete for f in out) == s.frames_complete
    for got in out:
        want = frames[got.frame_counter].cube
        ok = (got.cube != 32767).any(axis=-1)
        if got.complete:
            assert got.missing_fraction == 0 and np.array_equal(got.cube, want)
        else:
            assert np.array_equal(got.cube[ok], want[ok])


def test_injection_is_reproducible():
    _, dgs = _stream(5)
    spec = FaultSpec(drop=0.1, duplicate=0.1, reorder=0.1, corrupt=0.1, truncate=0.1)
    one = inject_faults(dgs, spec, np.random.default_rng(3))
    two = inject_faults(dgs, spec, np.random.default_rng(3))
    assert one == two


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"drop": -0.1}, r"fault rate drop=-0.1 must be a probability in \[0, 1\]"),
        ({"reorder": 2}, r"fault rate reorder=2 must be a probability"),
        ({"corrupt": "x"}, r"fault rate corrupt='x'"),
        ({"drop": 0.6, "truncate": 0.6}, r"drop \+ corrupt \+ truncate = 1.2 exceeds 1"),
        ({"max_reorder_distance": 0}, r"max_reorder_distance 0 must be an int >= 1"),
    ],
)
def test_fault_spec_errors(kwargs, match):
    with pytest.raises(SimError, match=match):
        FaultSpec(**kwargs)


@pytest.mark.parametrize("keep_incomplete", [False, True])
@pytest.mark.parametrize("seed", [7, 8])
def test_times_only_gives_the_frames_and_counts_of_decoding(keep_incomplete, seed):
    """Pass 1 of an ingest assembles without decoding: the same frames, in the same
    order, with the same times and completeness, and the same statistics."""
    _, dgs = _stream(seed=seed)
    spec = FaultSpec(drop=0.02, duplicate=0.03, reorder=0.03, corrupt=0.01, truncate=0.01)
    faulted, _ = inject_faults(dgs, spec, np.random.default_rng(seed))
    halves = [faulted[: len(faulted) // 2], faulted[len(faulted) // 2 :]]  # two batches
    decoding, times = (
        CubeAssembler(keep_incomplete),
        CubeAssembler(keep_incomplete, times_only=True),
    )
    stamps = np.arange(len(faulted))
    got, want = [], []
    for k, part in enumerate(halves):
        batch = batch_of(part, time_ns=stamps[k * len(halves[0]) :][: len(part)])
        want += decoding.feed(batch)
        got += times.feed_times(batch)
    want += decoding.flush()
    got += times.flush_times()
    assert len(got) == len(want) > 0 and any(not f.complete for f in want) == keep_incomplete
    for a, b in zip(got, want, strict=True):
        assert (a.frame_counter, a.sensor_time, a.time_ns, a.header_stamp_ns) == (
            b.frame_counter,
            b.sensor_time,
            b.time_ns,
            b.header_stamp_ns,
        )
        assert (a.complete, a.udp_port) == (b.complete, b.udp_port)
    assert times.stats.to_dict() == decoding.stats.to_dict()
    with pytest.raises(ValueError, match="times_only=True: use feed_times/flush_times"):
        times.feed(batch)
    with pytest.raises(ValueError, match="times_only=False: use feed/flush"):
        decoding.flush_times()
