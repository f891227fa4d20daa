"""The assembler never crashes on damaged input, and its counters stay consistent."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.radar import batch_of, make_frame, payload_of, rewrap, stream

from rdbev_data.errors import DecodeError
from rdbev_data.radar import (
    FRAME_REASONS,
    CubeAssembler,
    CubeHeader,
    encode_cube_header,
    parse_cube_header,
)
from rdbev_data.records import DatagramBatch

_FRAMES = [make_frame((1, 2, 5, 6), seed=k, frame_counter=k) for k in range(4)]
_DGS = [d for f in stream(_FRAMES, datagram_size=100) for d in f]


@st.composite
def damaged(draw):
    dgs = list(_DGS)
    for _ in range(draw(st.integers(0, 12))):
        i = draw(st.integers(0, len(dgs) - 1))
        kind = draw(st.sampled_from(["flip", "cut", "drop", "dup", "swap", "junk"]))
        d = bytearray(dgs[i])
        if kind == "flip" and d:  # anywhere: payload flips are not caught by any CRC
            d[draw(st.integers(0, len(d) - 1))] ^= 1 << draw(st.integers(0, 7))
            dgs[i] = bytes(d)
        elif kind == "cut":
            dgs[i] = bytes(d[: draw(st.integers(0, len(d)))])
        elif kind == "drop":
            del dgs[i]
        elif kind == "dup":
            dgs.insert(draw(st.integers(0, len(dgs))), bytes(d))
        elif kind == "swap":
            j = draw(st.integers(0, len(dgs) - 1))
            dgs[i], dgs[j] = dgs[j], dgs[i]
        else:
            dgs.insert(i, draw(st.binary(max_size=80)))
        if not dgs:
            dgs = [b""]
    return dgs, draw(st.integers(1, len(dgs)))


def _check_invariants(out, stats, n_datagrams, keep):
    s = stats.to_dict()["totals"]
    assert s["datagrams"] == n_datagrams
    assert sum(s["incomplete_by_reason"].values()) == s["frames_incomplete"]
    assert sum(s["frames_dropped"].values()) + s["frames_kept_incomplete"] == s["frames_incomplete"]
    assert set(s["frames_dropped"]) == set(FRAME_REASONS)
    assert len(out) == s["frames_complete"] + s["frames_kept_incomplete"]
    if not keep:
        assert s["frames_kept_incomplete"] == 0
    for f in out:
        assert f.cube.dtype == np.int16 and f.cube.ndim == 5 and f.cube.shape[-1] == 2
        assert 0.0 <= f.missing_fraction <= 1.0 and f.complete == (
            f.missing_fraction == 0.0 and f.complete
        )


@settings(max_examples=120, deadline=None)
@given(damaged(), st.booleans())
def test_damaged_streams_never_crash(case, keep):
    dgs, split = case
    assembler = CubeAssembler(keep_incomplete=keep, max_cube_bytes=1 << 20)
    out = (
        assembler.feed(batch_of(dgs[:split]))
        + assembler.feed(batch_of(dgs[split:]))
        + assembler.flush()
    )
    _check_invariants(out, assembler.stats, len(dgs), keep)


def test_huge_cube_header_is_a_bad_header():
    frame = make_frame((1, 1, 2, 2))
    dgs = stream([frame])[0]
    body = payload_of(dgs[0])
    h = parse_cube_header(body, 32)
    fields = {k: getattr(h, k) for k in h.__dataclass_fields__} | {
        "n_range": 32767,
        "n_doppler": 32767,
    }
    dgs[0] = rewrap(
        dgs[0], payload=body[:32] + encode_cube_header(CubeHeader(**fields)) + body[72:]
    )
    assembler = CubeAssembler(keep_incomplete=True)
    assert assembler.feed(batch_of(dgs)) + assembler.flush() == []
    assert assembler.stats.port(55555).frames_dropped["bad_header"] == 1
    with pytest.raises(ValueError, match=r"max_cube_bytes 0 must be > 0"):
        CubeAssembler(max_cube_bytes=0)


@pytest.mark.parametrize(
    "offsets",
    [[0, 5, 3], [0, 99], [-1, 2], []],
    ids=["decreasing", "past end", "negative", "empty"],
)
def test_inconsistent_batch_offsets(offsets):
    batch = DatagramBatch(
        data=np.zeros(10, np.uint8),
        offsets=np.array(offsets, dtype=np.int64),
        time_ns=np.zeros(max(len(offsets) - 1, 0), np.int64),
        udp_port=np.zeros(max(len(offsets) - 1, 0), np.int32),
    )
    with pytest.raises(
        DecodeError, match=r"datagram batch offsets .* do not index a 10-byte buffer"
    ):
        CubeAssembler().feed(batch if len(offsets) else _with_len(batch))


def _with_len(batch):
    # an empty offsets array has len() -1: call the parser directly
    from rdbev_data.radar import parse_datagrams

    parse_datagrams(batch.data, batch.offsets)
