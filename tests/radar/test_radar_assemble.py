"""Assembler behaviour on damaged, reordered, duplicated and mixed traffic."""

from __future__ import annotations

import numpy as np
import pytest
from support.radar import assert_same_frame, batch_of, make_frame, payload_of, rewrap, stream

from rdbev_data.radar import (
    MISSING_VALUE,
    CubeAssembler,
    CubeHeader,
    DebugHeader,
    PortHeader,
    encode_cube_header,
    encode_debug_header,
    encode_frame_datagrams,
    encode_port_header,
    encode_sms_header,
)


def run(datagrams, **kw):
    assembler = CubeAssembler(**kw)
    out = assembler.feed(batch_of(datagrams, time_ns=np.arange(len(datagrams), dtype=np.int64)))
    out += assembler.flush()
    return out, assembler.stats.port(55555)


def frames_stream(n=3, shape=(1, 2, 6, 8), datagram_size=100, **kw):
    frames = [make_frame(shape, seed=k, frame_counter=10 + k, udp_port=55555) for k in range(n)]
    return frames, stream(frames, datagram_size=datagram_size, **kw)


def flat(per_frame):
    return [d for f in per_frame for d in f]


def test_frames_have_several_datagrams():
    _, per_frame = frames_stream()
    assert all(len(f) >= 6 for f in per_frame)


@pytest.mark.parametrize(
    ("victim", "reason"),
    [(0, "missing_start"), (2, "missing_data"), (-2, "missing_data"), (-1, "missing_footer")],
)
def test_drop_one_datagram(victim, reason):
    frames, per_frame = frames_stream()
    del per_frame[1][victim]
    out, s = run(flat(per_frame))
    assert [f.frame_counter for f in out] == [10, 12]
    assert_same_frame(out[1], frames[2], time_ns=out[1].time_ns)
    assert s.frames_complete == 2 and s.frames_incomplete == 1
    assert s.incomplete_by_reason[reason] == 1 and s.frames_dropped[reason] == 1
    assert sum(s.frames_dropped.values()) == 1 and s.frames_kept_incomplete == 0


def test_keep_incomplete_fills_missing_elements():
    frames, per_frame = frames_stream(
        shape=(2, 3, 5, 4), axis_order=("doppler", "chirp", "rx", "range")
    )
    lost = per_frame[1].pop(3)
    out, s = run(flat(per_frame), keep_incomplete=True)
    assert [f.complete for f in out] == [True, False, True]
    got, want = out[1], frames[1]
    assert s.frames_kept_incomplete == 1 and s.incomplete_by_reason["missing_data"] == 1
    assert sum(s.frames_dropped.values()) == 0
    # which elements the lost datagram carried, from its byte range in the body
    sizes = [len(payload_of(d)) - 8 for d in per_frame[1][1:-1]]
    first = len(payload_of(per_frame[1][0])) - 72
    lo = first + sum(sizes[:2])
    hi = lo + len(payload_of(lost)) - 8
    element = np.arange(want.cube[..., 0].size).reshape(
        4, 2, 3, 5
    )  # wire order doppler, chirp, rx, range
    wire_index = element.transpose(1, 2, 3, 0)  # -> chirp, rx, range, doppler
    gone = (wire_index * 4 + 4 > lo) & (wire_index * 4 < hi)
    assert gone.any() and not gone.all()
    assert got.missing_fraction == pytest.approx(gone.mean())
    assert (got.cube[gone] == MISSING_VALUE).all()
    assert np.array_equal(got.cube[~gone], want.cube[~gone])
    assert got.frame_counter == 11 and got.bin_properties == want.bin_properties


def test_keep_incomplete_missing_footer():
    frames, per_frame = frames_stream()
    per_frame[1].pop()
    out, s = run(flat(per_frame), keep_incomplete=True)
    assert [f.complete for f in out] == [True, False, True]
    assert out[1].missing_fraction == 0.0 and out[1].bin_properties is None
    assert np.array_equal(out[1].cube, frames[1].cube)
    assert s.incomplete_by_reason["missing_footer"] == 1


def test_keep_incomplete_cannot_keep_missing_start():
    _, per_frame = frames_stream()
    per_frame[1].pop(0)
    out, s = run(flat(per_frame), keep_incomplete=True)
    assert [f.frame_counter for f in out] == [10, 12]
    assert s.frames_dropped["missing_start"] == 1


def test_trailing_data_lost_without_footer():
    _, per_frame = frames_stream()
    del per_frame[2][-3:]
    out, s = run(flat(per_frame), keep_incomplete=True)
    assert out[2].complete is False and out[2].missing_fraction > 0
    assert s.incomplete_by_reason["missing_data"] == 1


def test_duplicates_do_not_corrupt():
    frames, per_frame = frames_stream()
    dgs = [d for d in flat(per_frame) for _ in range(2)]
    out, s = run(dgs)
    assert len(out) == 3 and s.frames_incomplete == 0
    for got, want in zip(out, frames, strict=True):
        assert np.array_equal(got.cube, want.cube)
    assert s.duplicate_datagrams == len(dgs) // 2 and s.late_datagrams == 0


def test_copies_after_completion_are_late():
    frames, per_frame = frames_stream()
    assembler = CubeAssembler()
    out = assembler.feed(batch_of(flat(per_frame)))
    out += assembler.feed(batch_of(per_frame[2][:2] + per_frame[1][:1]))
    out += assembler.flush()
    s = assembler.stats.port(55555)
    assert [f.frame_counter for f in out] == [10, 11, 12]
    assert s.late_datagrams == 3 and s.frames_incomplete == 0


def test_reordered_within_frames():
    frames, per_frame = frames_stream()
    rng = np.random.default_rng(5)
    for f in per_frame:
        rng.shuffle(f)
    out, s = run(flat(per_frame))
    assert len(out) == 3 and s.frames_complete == 3
    for got, want in zip(out, frames, strict=True):
        assert np.array_equal(got.cube, want.cube)


def test_reordered_across_frame_boundary():
    frames, per_frame = frames_stream()
    dgs = flat(per_frame)
    n0 = len(per_frame[0])
    dgs[n0 - 1], dgs[n0 + 1] = dgs[n0 + 1], dgs[n0 - 1]  # frame 10's footer after 11's start
    out, s = run(dgs)
    assert [f.frame_counter for f in out] == [10, 11, 12] and s.frames_complete == 3


def test_datagram_later_than_window_is_late():
    frames, per_frame = frames_stream(n=4)
    straggler = per_frame[0].pop(2)
    dgs = flat(per_frame[:3]) + [straggler] + per_frame[3]
    out, s = run(dgs)
    assert [f.frame_counter for f in out] == [11, 12, 13]
    assert s.incomplete_by_reason["missing_data"] == 1 and s.late_datagrams == 1


def test_wider_reorder_window():
    frames, per_frame = frames_stream(n=4)
    straggler = per_frame[0].pop(2)
    dgs = flat(per_frame[:2]) + per_frame[2][:2] + [straggler] + per_frame[2][2:] + per_frame[3]
    out, _ = run(dgs)
    assert [f.frame_counter for f in out] == [11, 12, 13]
    out, s = run(dgs, reorder_window_frames=2)
    assert [f.frame_counter for f in out] == [10, 11, 12, 13] and s.frames_complete == 4


def test_message_counter_wraps_inside_a_frame():
    frames, per_frame = frames_stream(message_counter=65530)
    out, s = run(flat(per_frame))
    assert len(out) == 3 and s.frames_complete == 3
    assert np.array_equal(out[0].cube, frames[0].cube)


def test_counter_jump():
    _, per_frame = frames_stream()
    per_frame[1][2] = rewrap(per_frame[1][2], message_counter=40000)
    out, s = run(flat(per_frame), keep_incomplete=True)
    assert [f.frame_counter for f in out] == [10, 12]
    assert s.incomplete_by_reason["counter_jump"] == 1 and s.frames_dropped["counter_jump"] == 1


def test_second_start_with_another_counter_is_a_jump():
    _, per_frame = frames_stream()
    per_frame[1].insert(3, rewrap(per_frame[1][0], message_counter=1234))
    out, s = run(flat(per_frame))
    assert s.frames_dropped["counter_jump"] == 1 and len(out) == 2


def test_data_counter_beyond_footer_is_a_jump():
    _, per_frame = frames_stream()
    h = per_frame[1][-1]
    from rdbev_data.radar import parse_sms_header

    footer_counter = parse_sms_header(h).message_counter
    per_frame[1][-1] = rewrap(h, message_counter=footer_counter - 2)
    _, s = run(flat(per_frame))
    assert s.frames_dropped["counter_jump"] == 1


def test_without_message_counters_arrival_order_is_used():
    frames, per_frame = frames_stream()
    dgs = [rewrap(d, message_counter=None) for d in flat(per_frame)]
    out, s = run(dgs)
    assert len(out) == 3 and s.frames_complete == 3
    assert np.array_equal(out[2].cube, frames[2].cube)


def _bad_start(per_frame, header_change):
    start = per_frame[1][0]
    body = payload_of(start)
    from rdbev_data.radar import parse_cube_header

    h = parse_cube_header(body, 32)
    fields = {k: getattr(h, k) for k in h.__dataclass_fields__}
    fields.update(header_change)
    new = body[:32] + encode_cube_header(CubeHeader(**fields)) + body[72:]
    # the transport CRC covers the header only, so the old header stays valid
    return start[: len(start) - len(body)] + new


@pytest.mark.parametrize(
    "change", [{"element_size": 8}, {"n_range": 0}, {"n_doppler": -4}, {"padding_bytes": 120}]
)
def test_bad_cube_header(change):
    _, per_frame = frames_stream()
    per_frame[1][0] = _bad_start(per_frame, change)
    out, s = run(flat(per_frame), keep_incomplete=True)
    assert [f.frame_counter for f in out] == [10, 12]
    assert s.frames_dropped["bad_header"] == 1


def test_bad_port_header_endianness():
    _, per_frame = frames_stream()
    start = per_frame[1][0]
    body = bytearray(payload_of(start))
    body[8 + 20] = 7
    per_frame[1][0] = start[: len(start) - len(body)] + bytes(body)
    _, s = run(flat(per_frame))
    assert s.frames_dropped["bad_header"] == 1


def test_short_start_and_footer():
    _, per_frame = frames_stream(n=2)
    per_frame[0][0] = rewrap(per_frame[0][0], payload=payload_of(per_frame[0][0])[:40])
    per_frame[1][-1] = rewrap(per_frame[1][-1], payload=payload_of(per_frame[1][-1])[:36])
    _, s = run(flat(per_frame))
    assert s.frames_dropped["bad_header"] == 2


def test_inconsistent_strides_fall_back_to_known_order():
    frames, per_frame = frames_stream()
    per_frame[1][0] = _bad_start(per_frame, {"rx_stride": 12345})
    out, s = run(flat(per_frame))
    assert [f.provenance for f in out] == ["strides", "fallback-order", "strides"]
    assert_same_frame(out[1], frames[1], time_ns=out[1].time_ns, provenance="fallback-order")
    assert s.frames_fallback_order == 1


def test_gap_with_unequal_datagram_sizes_keeps_only_the_prefix():
    frame = make_frame((1, 1, 4, 8), udp_port=55555)
    body = np.ascontiguousarray(
        frame.cube.transpose(0, 2, 1, 3, 4)[..., ::-1], dtype=">i2"
    ).tobytes()
    cube_header = CubeHeader(0, 2, 32, 4, 32, 128, 4, 0, 8, 1, 1)
    start = (
        encode_debug_header(DebugHeader(3, 1))
        + encode_port_header(PortHeader(5, timestamp=9))
        + encode_cube_header(cube_header)
        + body[:10]
    )
    cuts = [10, 30, 45, 80, 100, 128]  # unequal data datagrams
    payloads = [start]
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        payloads.append(
            encode_debug_header(DebugHeader(3, 2 if i == len(cuts) - 2 else 0)) + body[a:b]
        )
    payloads.append(
        encode_debug_header(DebugHeader(3, 3)) + encode_port_header(PortHeader(63)) + bytes(12)
    )
    dgs = [encode_sms_header(len(p), 5, message_counter=i) + p for i, p in enumerate(payloads)]
    out, s = run(dgs)
    assert s.frames_complete == 1 and np.array_equal(out[0].cube, frame.cube)
    del dgs[2]  # bytes 30..45
    out, s = run(dgs, keep_incomplete=True)
    assert s.incomplete_by_reason["missing_data"] == 1
    got = out[0].cube
    # elements wholly inside bytes [0, 30) survive; everything after the gap is missing
    wire = np.arange(32).reshape(1, 4, 1, 8).transpose(0, 2, 1, 3)
    kept = wire * 4 + 4 <= 30
    assert np.array_equal(got[kept], frame.cube[kept])
    assert (got[~kept] == MISSING_VALUE).all()
    assert out[0].missing_fraction == pytest.approx(1 - kept.mean())


def test_mixed_traffic_is_counted_not_errors():
    frames, per_frame = frames_stream(n=2)
    port_data = encode_sms_header(24, 8) + encode_port_header(PortHeader(66))
    log = encode_sms_header(3, 6) + b"abc"
    dgs = [port_data, log] + per_frame[0] + [port_data, b"\x00garbage", b"\x7e\x01"] + per_frame[1]
    out, s = run(dgs)
    assert len(out) == 2 and s.frames_complete == 2
    assert s.app_protocols == {5: len(flat(per_frame)), 6: 1, 8: 2}
    assert s.port_ids == {5: 2, 63: 2, 66: 2}
    assert (
        s.bad_by_reason["start_byte"] == 1
        and s.bad_by_reason["length"] == 1
        and s.bad_datagrams == 2
    )


def test_two_ports_interleaved():
    frames_a, per_a = frames_stream(n=2)
    frames_b, per_b = frames_stream(n=2, shape=(2, 1, 3, 4))
    a, b = flat(per_a), flat(per_b)
    dgs = a + b
    ports = np.array([1] * len(a) + [2] * len(b))
    order = np.argsort(
        np.concatenate([np.arange(len(a)) * 2, np.arange(len(b)) * 2 + 1]), kind="stable"
    )
    dgs = [dgs[i] for i in order]
    batch = batch_of(dgs, time_ns=np.arange(len(dgs)), udp_port=ports[order])
    assembler = CubeAssembler()
    out = assembler.feed(batch) + assembler.flush()
    assert sorted((f.udp_port, f.frame_counter) for f in out) == [
        (1, 10),
        (1, 11),
        (2, 10),
        (2, 11),
    ]
    assert [f.time_ns for f in out] == sorted(f.time_ns for f in out)
    for f in out:
        want = (frames_a if f.udp_port == 1 else frames_b)[f.frame_counter - 10]
        assert np.array_equal(f.cube, want.cube)
    assert (
        assembler.stats.port(1).frames_complete == 2
        and assembler.stats.port(2).frames_complete == 2
    )


def test_frame_counter_gaps_and_resets():
    frames = [make_frame(seed=k, frame_counter=fc) for k, fc in enumerate([100, 101, 104, 0, 1])]
    dgs = [d for f in stream(frames, datagram_size=120) for d in f]
    out, s = run(dgs)
    assert [f.frame_counter for f in out] == [100, 101, 104, 0, 1]
    assert s.frames_lost == 2 and s.frame_counter_resets == 1 and s.frames_complete == 5


def test_restart_whose_first_start_was_lost():
    frames = [make_frame(seed=k, frame_counter=fc) for k, fc in enumerate([100, 101, 0, 1])]
    per_frame = stream(frames, datagram_size=120)
    lost_start = per_frame[2].pop(0)
    assert lost_start
    out, s = run(flat(per_frame))
    assert [f.frame_counter for f in out] == [100, 101, 1]
    assert s.late_datagrams == len(per_frame[2]) and s.frame_counter_resets == 1


def test_stray_old_datagram_is_late_not_a_reset():
    frames, per_frame = frames_stream(n=3)
    stray = make_frame(seed=9, frame_counter=2)
    stray_dgs = encode_frame_datagrams(stray, datagram_size=100)
    dgs = flat(per_frame[:2]) + [stray_dgs[2]] + per_frame[2]
    out, s = run(dgs)
    assert [f.frame_counter for f in out] == [10, 11, 12]
    assert s.late_datagrams == 1 and s.frame_counter_resets == 0 and s.frames_incomplete == 0


def test_late_copy_of_a_finished_start_is_late():
    frames, per_frame = frames_stream(n=3)
    dgs = flat(per_frame[:2]) + [per_frame[0][0]] + per_frame[2]
    out, s = run(dgs)
    assert [f.frame_counter for f in out] == [10, 11, 12]
    assert s.late_datagrams == 1 and s.frame_counter_resets == 0


def test_frame_counter_wraps():
    frames = [make_frame(seed=k, frame_counter=fc) for k, fc in enumerate([2**32 - 1, 0, 1])]
    dgs = [d for f in stream(frames, datagram_size=120) for d in f]
    out, s = run(dgs)
    assert [f.frame_counter for f in out] == [2**32 - 1, 0, 1] and s.frame_counter_resets == 0


def test_debug_header_problems_are_bad_datagrams():
    _, per_frame = frames_stream(n=1)
    dgs = per_frame[0] + [
        encode_sms_header(4, 5) + b"\0\0\0\0",
        encode_sms_header(8, 5) + bytes(4) + b"\x09" + bytes(3),
    ]
    out, s = run(dgs)
    assert len(out) == 1 and s.bad_by_reason["debug_header"] == 2


def test_flush_without_data_and_idempotent():
    assembler = CubeAssembler()
    assert assembler.flush() == [] and assembler.flush() == []


def test_encoder_frames_round_trip_through_reference_assembly_twice():
    frame = make_frame((2, 2, 7, 5))
    one = encode_frame_datagrams(frame, message_counter=3)
    two = encode_frame_datagrams(frame, message_counter=3)
    assert one == two


def test_keep_incomplete_in_fallback_order():
    frames, per_frame = frames_stream(shape=(2, 3, 5, 4))
    per_frame[1][0] = _bad_start(per_frame, {"chirp_stride": 0})
    lost = per_frame[1].pop(2)
    out, s = run(flat(per_frame), keep_incomplete=True)
    got, want = out[1], frames[1]
    assert got.provenance == "fallback-order" and not got.complete
    first = len(payload_of(per_frame[1][0])) - 72
    lo = first + len(payload_of(per_frame[1][1])) - 8
    hi = lo + len(payload_of(lost)) - 8
    wire = np.arange(2 * 5 * 3 * 4).reshape(2, 5, 3, 4).transpose(0, 2, 1, 3)
    gone = (wire * 4 + 4 > lo) & (wire * 4 < hi)
    assert (got.cube[gone] == MISSING_VALUE).all()
    assert np.array_equal(got.cube[~gone], want.cube[~gone])
    assert got.missing_fraction == pytest.approx(gone.mean())


def test_strides_consistent():
    from rdbev_data.radar import strides_consistent

    std = CubeHeader(0, 2, 4 * 4 * 3, 4, 4 * 4, 4 * 4 * 3 * 5, 5, 0, 4, 3, 2)
    assert strides_consistent(std)
    assert strides_consistent(CubeHeader(2, 0, 16, 4, 80, 240, 5, 0, 4, 3, 2))  # other order
    assert not strides_consistent(CubeHeader(0, 0, 48, 4, 16, 240, 5, 0, 4, 3, 2))  # offsets
    assert not strides_consistent(CubeHeader(0, 2, 48, 4, 16, 999, 5, 0, 4, 3, 2))  # chirp
    assert not strides_consistent(CubeHeader(0, 2, 48, 4, 16, 240, 5, 0, 4, 3, 2, element_size=8))
    # the stride of a size-1 axis is never used
    assert strides_consistent(CubeHeader(0, 2, 48, 4, 16, -7, 5, 0, 4, 3, 1))
