"""pair_frames against a plain all-pairs greedy reference, plus its properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rdbev_data.errors import ConfigError
from rdbev_data.sync import SyncError, match_sorted, pair_frames

MS = 1_000_000


def reference_pairs(
    radar, lidar, max_offset_ns: int, anchor: str = "lidar", greedy_only: bool = False
) -> list[tuple[int, int]]:
    """(anchor index, partner index) by the documented rule, the slow obvious way:
    every candidate pair, sorted by (|offset|, distance in the merged list, position of
    its earlier frame), taken greedily; then the k-th paired anchor (merged order) is
    paired with the k-th paired partner.  The merged
    list is sorted by time, frames of equal time alternating between the sensors."""
    anchors, partners = (lidar, radar) if anchor == "lidar" else (radar, lidar)

    def keyed(values, kind):  # (time, how many earlier frames share the time, kind, index)
        return [
            (int(t), sum(1 for u in values[:i] if u == t), kind, i) for i, t in enumerate(values)
        ]

    merged = sorted(keyed(list(anchors), 0) + keyed(list(partners), 1))
    rank = {(kind, i): r for r, (_, _, kind, i) in enumerate(merged)}
    candidates = []
    for i, ta in enumerate(anchors):
        for j, tp in enumerate(partners):
            offset = abs(int(ta) - int(tp))
            if offset <= max_offset_ns:
                ra, rp = rank[(0, i)], rank[(1, j)]
                candidates.append((offset, abs(ra - rp), min(ra, rp), i, j))
    used_a: set[int] = set()
    used_p: set[int] = set()
    pairs = []
    for *_, i, j in sorted(candidates):
        if i not in used_a and j not in used_p:
            used_a.add(i)
            used_p.add(j)
            pairs.append((i, j))
    if greedy_only:
        return pairs
    paired_a = sorted((i for i, _ in pairs), key=lambda i: rank[(0, i)])
    paired_p = sorted((j for _, j in pairs), key=lambda j: rank[(1, j)])
    return list(zip(paired_a, paired_p, strict=True))


def as_anchor_pairs(result, anchor: str) -> list[tuple[int, int]]:
    a, p = (
        (result.lidar_index, result.radar_index)
        if anchor == "lidar"
        else (result.radar_index, result.lidar_index)
    )
    return list(zip(a.tolist(), p.tolist(), strict=True))


def test_conflict_closer_anchor_wins_and_loser_takes_next_free() -> None:
    # lidar 0 at 0 ms and lidar 1 at 8 ms both want radar 0 at 10 ms; lidar 1 is closer.
    # lidar 0 then takes radar 1 at -15 ms (within 20 ms).
    result = pair_frames(np.array([10, -15]) * MS, np.array([0, 8]) * MS, 20 * MS)
    assert as_anchor_pairs(result, "lidar") == [(0, 1), (1, 0)]
    np.testing.assert_array_equal(result.offset_ns, np.array([-15, 2]) * MS)
    assert (result.unpaired_radar, result.unpaired_lidar) == (0, 0)


def test_loser_without_free_partner_stays_unpaired() -> None:
    result = pair_frames(np.array([10]) * MS, np.array([0, 8]) * MS, 20 * MS)
    assert as_anchor_pairs(result, "lidar") == [(1, 0)]
    assert (result.unpaired_radar, result.unpaired_lidar) == (0, 1)


def test_cascade_needs_more_than_one_round() -> None:
    # a naive "each anchor takes its nearest" would give radar 1 to lidar 1 and strand
    # lidar 2; the greedy rule pairs lidar 2 with radar 1 (1 ms) first.
    radar = np.array([0, 21, 60]) * MS
    lidar = np.array([11, 20, 40]) * MS
    result = pair_frames(radar, lidar, 25 * MS)
    assert as_anchor_pairs(result, "lidar") == reference_pairs(radar, lidar, 25 * MS)
    assert as_anchor_pairs(result, "lidar") == [(0, 0), (1, 1), (2, 2)]


def test_crossed_greedy_pairs_are_put_in_time_order() -> None:
    # greedy takes lidar 1 - radar 1 (0 ms) then lidar 0 - radar 0 (2 ms): crossed.
    # In time order: lidar 0 - radar 1 and lidar 1 - radar 0, both 1 ms.
    radar = np.array([0, -1]) * MS
    lidar = np.array([-2, -1]) * MS
    result = pair_frames(radar, lidar, 2 * MS)
    assert as_anchor_pairs(result, "lidar") == [(0, 1), (1, 0)]
    np.testing.assert_array_equal(result.offset_ns, [1 * MS, 1 * MS])


def test_unsorted_input_maps_back_to_original_indices() -> None:
    # the LiDAR clock jumped back: frames 3..5 precede 0..2 in time
    lidar = np.array([300, 400, 500, 0, 100, 200]) * MS
    radar = np.array([105, 2, 398, 203, 501, 299]) * MS
    result = pair_frames(radar, lidar, 10 * MS)
    pairs = as_anchor_pairs(result, "lidar")
    assert pairs == [(3, 1), (4, 0), (5, 3), (0, 5), (1, 2), (2, 4)]  # anchor time order
    np.testing.assert_array_equal(
        result.offset_ns, radar[result.radar_index] - lidar[result.lidar_index]
    )


def test_duplicate_timestamps_each_used_once() -> None:
    radar = np.array([100, 100, 100]) * MS
    lidar = np.array([100, 100]) * MS
    result = pair_frames(radar, lidar, 0)
    assert as_anchor_pairs(result, "lidar") == [(0, 0), (1, 1)]
    assert result.unpaired_radar == 1
    np.testing.assert_array_equal(result.offset_ns, [0, 0])


def test_empty_inputs() -> None:
    for radar, lidar in [([], []), ([1, 2], []), ([], [1, 2])]:
        result = pair_frames(np.array(radar, dtype=np.int64), np.array(lidar, dtype=np.int64), MS)
        assert len(result) == 0
        assert (result.unpaired_radar, result.unpaired_lidar) == (len(radar), len(lidar))
        assert result.radar_index.dtype == np.int64 and result.offset_ns.dtype == np.int64
        assert result.stats == {
            "pairs": 0,
            "mean_abs_offset_ms": 0.0,
            "p95_abs_offset_ms": 0.0,
            "max_abs_offset_ms": 0.0,
        }


def test_stats() -> None:
    lidar = np.arange(0, 2000, 100) * MS
    radar = lidar + np.arange(20) * MS  # offsets 0..19 ms
    result = pair_frames(radar, lidar, 50 * MS)
    assert result.stats["pairs"] == 20
    assert result.stats["mean_abs_offset_ms"] == pytest.approx(9.5)
    assert result.stats["p95_abs_offset_ms"] == pytest.approx(np.percentile(np.arange(20), 95))
    assert result.stats["max_abs_offset_ms"] == pytest.approx(19.0)


def test_realistic_rates() -> None:
    rng = np.random.default_rng(0)
    lidar = (np.arange(2000) * 100 * MS + rng.normal(0, 2 * MS, 2000)).astype(np.int64)
    radar = (np.arange(3600) * (1e9 / 18) + rng.normal(0, MS, 3600)).astype(np.int64)
    max_offset = 27_777_778
    result = pair_frames(radar, lidar, max_offset)
    assert result.unpaired_lidar < 50 and len(result) + result.unpaired_lidar == 2000
    assert as_anchor_pairs(result, "lidar") == as_anchor_pairs_from_heap(radar, lidar, max_offset)


def as_anchor_pairs_from_heap(radar, lidar, max_offset) -> list[tuple[int, int]]:
    a, p = match_sorted(np.sort(lidar), np.sort(radar), max_offset, method="heap")
    lo, ro = np.argsort(lidar, kind="stable"), np.argsort(radar, kind="stable")
    return list(zip(lo[a].tolist(), ro[p].tolist(), strict=True))


def test_long_chain_of_growing_offsets_falls_back_to_heap() -> None:
    # alternating frames with gaps 1, 2, 3, ...: each round can pair only the first two
    gaps = np.arange(1, 2001)
    pos = np.cumsum(gaps)
    anchors, partners = pos[0::2], pos[1::2]
    expected = (np.arange(1000), np.arange(1000))
    for method in ("auto", "heap", "rounds"):
        a, p = match_sorted(anchors, partners, 10**9, method=method)
        np.testing.assert_array_equal(a, expected[0])
        np.testing.assert_array_equal(p, expected[1])


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (
            {"radar_time_ns": np.zeros((2, 2), np.int64)},
            SyncError,
            r"radar_time_ns must be 1-D, got shape \(2, 2\)",
        ),
        (
            {"lidar_time_ns": np.array([0.5, 1.5])},
            SyncError,
            "lidar_time_ns has dtype float64; pass integer nanoseconds",
        ),
        ({"max_offset_ns": -1}, ConfigError, "max_offset_ns = -1 must be >= 0"),
        ({"max_offset_ns": 2.5}, ConfigError, "max_offset_ns = 2.5 must be an integer"),
        ({"max_offset_ns": True}, ConfigError, "max_offset_ns = True must be an integer"),
        (
            {"anchor": "camera"},
            ConfigError,
            "anchor = 'camera' is invalid: expected 'lidar' or 'radar'",
        ),
    ],
)
def test_errors(kwargs: dict, error: type, match: str) -> None:
    args = {
        "radar_time_ns": np.array([0, 1]),
        "lidar_time_ns": np.array([0, 1]),
        "max_offset_ns": 5,
        **kwargs,
    }
    with pytest.raises(error, match=match):
        pair_frames(**args)


times = st.lists(st.integers(-40, 40), max_size=14).map(lambda v: np.array(v, dtype=np.int64))


@settings(max_examples=400, deadline=None)
@given(times, times, st.integers(0, 12), st.sampled_from(["lidar", "radar"]))
def test_matches_reference_and_properties(radar, lidar, max_offset: int, anchor: str) -> None:
    result = pair_frames(radar, lidar, max_offset, anchor=anchor)
    pairs = as_anchor_pairs(result, anchor)
    assert pairs == reference_pairs(radar, lidar, max_offset, anchor)
    # each frame used at most once, every pair within tolerance, offsets as documented
    assert (
        len(set(result.radar_index.tolist()))
        == len(result)
        == len(set(result.lidar_index.tolist()))
    )
    np.testing.assert_array_equal(
        result.offset_ns, radar[result.radar_index] - lidar[result.lidar_index]
    )
    assert np.all(np.abs(result.offset_ns) <= max_offset)
    assert result.unpaired_radar == radar.size - len(result)
    assert result.unpaired_lidar == lidar.size - len(result)
    # pairs in time order, for both sensors (pairs never cross)
    assert np.all(np.diff(lidar[result.lidar_index]) >= 0)
    assert np.all(np.diff(radar[result.radar_index]) >= 0)
    # maximal: no unpaired radar frame lies within tolerance of an unpaired LiDAR frame
    free_r = np.setdiff1d(np.arange(radar.size), result.radar_index)
    free_l = np.setdiff1d(np.arange(lidar.size), result.lidar_index)
    if free_r.size and free_l.size:
        assert np.abs(radar[free_r][:, None] - lidar[free_l][None, :]).min() > max_offset
    # uncrossing the greedy pairs keeps the paired frames and never worsens the offsets
    greedy = reference_pairs(radar, lidar, max_offset, anchor, greedy_only=True)
    anchors, partners = (lidar, radar) if anchor == "lidar" else (radar, lidar)
    greedy_abs = np.array(
        [abs(int(anchors[i]) - int(partners[j])) for i, j in greedy], dtype=np.int64
    )
    assert sorted(i for i, _ in greedy) == sorted(i for i, _ in pairs)
    assert sorted(j for _, j in greedy) == sorted(j for _, j in pairs)
    assert np.abs(result.offset_ns).sum() <= greedy_abs.sum()
    assert np.abs(result.offset_ns).max(initial=0) <= greedy_abs.max(initial=0)
    # swapping the roles of the two sensors swaps the result exactly
    swapped = pair_frames(
        lidar, radar, max_offset, anchor="radar" if anchor == "lidar" else "lidar"
    )
    np.testing.assert_array_equal(swapped.radar_index, result.lidar_index)
    np.testing.assert_array_equal(swapped.lidar_index, result.radar_index)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 10**6), unique=True, max_size=30), st.data())
def test_anchor_choice_only_matters_for_ties(values: list[int], data) -> None:
    # distinct times with all pairwise gaps distinct: no ties, so both anchors agree
    split = data.draw(st.integers(0, len(values)))
    radar = np.array(values[:split], dtype=np.int64) * 1000 + np.arange(split)
    lidar = (
        np.array(values[split:], dtype=np.int64) * 1000 + 500 + np.arange(len(values) - split) * 37
    )
    gaps = np.abs(radar[:, None] - lidar[None, :]).ravel()
    if np.unique(gaps).size != gaps.size:
        return
    max_offset = data.draw(st.integers(0, 10**8))
    by_lidar = pair_frames(radar, lidar, max_offset, anchor="lidar")
    by_radar = pair_frames(radar, lidar, max_offset, anchor="radar")
    assert set(
        zip(by_lidar.radar_index.tolist(), by_lidar.lidar_index.tolist(), strict=True)
    ) == set(zip(by_radar.radar_index.tolist(), by_radar.lidar_index.tolist(), strict=True))


@settings(max_examples=200, deadline=None)
@given(times, times, st.integers(0, 12))
def test_all_methods_agree(anchors, partners, max_offset: int) -> None:
    anchors, partners = np.sort(anchors), np.sort(partners)
    results = [
        match_sorted(anchors, partners, max_offset, method=m) for m in ("auto", "rounds", "heap")
    ]
    for a, p in results[1:]:
        np.testing.assert_array_equal(a, results[0][0])
        np.testing.assert_array_equal(p, results[0][1])
