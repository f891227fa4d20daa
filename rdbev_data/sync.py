"""Radar-LiDAR frame pairing and sensor gap reports.

Pairing rule (:func:`pair_frames`): a frame of either sensor is used at most once, and a
pair's ``|offset|`` is at most ``max_offset_ns``.

1. Which frames are paired is decided greedily, closest first: the closest candidate pair
   of the whole log is taken, then the closest of what is left, and so on.  So when two
   anchor frames want the same partner the closer one wins and the other takes its
   next-nearest free partner within tolerance, or stays unpaired.
2. The paired frames are then put in time order: the k-th paired anchor frame (by time)
   with the k-th paired partner frame.  This changes nothing unless step 1 produced
   "crossed" pairs, which needs two frames of *each* sensor less than 2 x max_offset
   apart (never with the default tolerance of half a radar period and a LiDAR slower
   than the radar).  Uncrossing keeps every ``|offset|`` within tolerance and never
   raises the largest or the summed ``|offset|`` (the sorted matching of two sets on a
   line minimises both), and it keeps both sensors' frames in order along the pairs.

The result is the same whichever sensor is the anchor, except for how exact ties are
broken.

Ties (equal ``|offset|``) are broken by a fixed total order: frames are merged into one
time-sorted list in which, at equal times, the two sensors alternate in input order
(1st anchor, 1st partner, 2nd anchor, ...), and of two equally close candidate pairs
the one whose frames lie nearer each other in that list wins, then the earlier one.
So frames with duplicate timestamps pair in input order.

Implementation: rounds of "mutual best" matching, each vectorised with searchsorted
(every free frame finds its best free partner within tolerance; pairs that choose each
other are certainly in the greedy result and are taken together).  Real sensor timing
settles in a few rounds (two for jittered 10 Hz LiDAR against 18 Hz radar); if rounds stop making progress (long chains of steadily
growing offsets), a heap over neighbours in the merged list finishes the job, in
O(n log n) overall.  Both stages implement the same rule; the tests compare them with
a plain all-pairs reference.
"""

from __future__ import annotations

import heapq
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from .errors import ConfigError, RdbevError
from .records import PairResult

__all__ = ["SyncError", "TimeGap", "gap_report", "on_lidar_clock", "pair_frames"]

ANCHORS = ("lidar", "radar")
# Vectorised rounds continue while each one pairs at least this fraction of the frames
# that still have a candidate partner; below that the heap stage is cheaper.
_MIN_ROUND_YIELD = 0.05
_INT64_MAX = np.iinfo(np.int64).max


class SyncError(RdbevError, ValueError):
    """Timestamps given to pairing or gap analysis are not usable (shape, dtype)."""


def on_lidar_clock(radar_time_ns: np.ndarray, time_offset_ns: int) -> np.ndarray:
    """Radar frame times (int64 ns) on the LiDAR's clock: ``time_offset_ns`` (how much
    later the radar's stamps are than the LiDAR's for the same instant, the rig's
    ``radar.time_offset_ms``) taken off every one."""
    times = _parse_times(radar_time_ns, "radar_time_ns")
    if isinstance(time_offset_ns, bool) or not isinstance(time_offset_ns, int | np.integer):
        raise ConfigError(f"time_offset_ns = {time_offset_ns!r} must be an integer (nanoseconds)")
    return times - np.int64(time_offset_ns)


def pair_frames(
    radar_time_ns: np.ndarray,
    lidar_time_ns: np.ndarray,
    max_offset_ns: int,
    anchor: str = "lidar",
) -> PairResult:
    """Pair radar and LiDAR frames by nearest time within ``max_offset_ns`` (see the
    module docstring for the rule).

    Inputs are int64 nanosecond arrays in any order (clock jumps are fine); indices in the
    result refer to the input order.  Pairs are in time order for both sensors.  ``stats``
    holds ``pairs``, ``mean_abs_offset_ms``, ``p95_abs_offset_ms`` and
    ``max_abs_offset_ms`` (0.0 when there are no pairs).
    """
    radar = _parse_times(radar_time_ns, "radar_time_ns")
    lidar = _parse_times(lidar_time_ns, "lidar_time_ns")
    if isinstance(max_offset_ns, bool) or not isinstance(max_offset_ns, int | np.integer):
        raise ConfigError(f"max_offset_ns = {max_offset_ns!r} must be an integer (nanoseconds)")
    if max_offset_ns < 0:
        raise ConfigError(f"max_offset_ns = {max_offset_ns!r} must be >= 0")
    if anchor not in ANCHORS:
        raise ConfigError(f"anchor = {anchor!r} is invalid: expected 'lidar' or 'radar'")
    anchor_t, partner_t = (lidar, radar) if anchor == "lidar" else (radar, lidar)
    anchor_order = np.argsort(anchor_t, kind="stable")
    partner_order = np.argsort(partner_t, kind="stable")
    a_sorted, p_sorted = match_sorted(
        anchor_t[anchor_order], partner_t[partner_order], int(max_offset_ns)
    )
    a_idx = anchor_order[a_sorted]
    p_idx = partner_order[np.sort(p_sorted)]  # the k-th paired anchor gets the k-th partner
    radar_idx, lidar_idx = (p_idx, a_idx) if anchor == "lidar" else (a_idx, p_idx)
    offset_ns = radar[radar_idx] - lidar[lidar_idx]
    return PairResult(
        radar_index=radar_idx.astype(np.int64),
        lidar_index=lidar_idx.astype(np.int64),
        offset_ns=offset_ns.astype(np.int64),
        unpaired_radar=int(radar.size - radar_idx.size),
        unpaired_lidar=int(lidar.size - lidar_idx.size),
        stats=_offset_stats(offset_ns),
    )


def match_sorted(
    anchor_ns: np.ndarray,
    partner_ns: np.ndarray,
    max_offset_ns: int,
    method: Literal["auto", "rounds", "heap"] = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """The pairing rule on two sorted int64 arrays: (anchor positions, partner
    positions), ordered by anchor position.

    ``method`` "auto" runs vectorised rounds until they stop paying, then the heap;
    "rounds" and "heap" run one stage alone (same result; for tests and benchmarks)."""
    n_a, n_p = anchor_ns.size, partner_ns.size
    rank = _merged_rank(anchor_ns, partner_ns)
    partner_of = np.full(n_a, -1, dtype=np.int64)
    free_a, free_p = np.arange(n_a), np.arange(n_p)
    settled = False
    if method != "heap":
        free_a, free_p, settled = _match_rounds(
            anchor_ns, partner_ns, rank, max_offset_ns, partner_of, stop_early=method == "auto"
        )
    if not settled:
        _heap_match(free_a, free_p, anchor_ns, partner_ns, rank, max_offset_ns, partner_of)
    a_pos = np.flatnonzero(partner_of >= 0)
    return a_pos, partner_of[a_pos]


def _merged_rank(anchor_ns: np.ndarray, partner_ns: np.ndarray) -> np.ndarray:
    """Position of every frame (anchors, then partners) in the merged list: by time; at
    equal times the two sensors alternate (1st anchor, 1st partner, 2nd anchor, ...), so
    frames with equal times pair in input order."""
    times = np.concatenate([anchor_ns, partner_ns])
    occurrence = np.concatenate([_occurrence(anchor_ns), _occurrence(partner_ns)])
    merged = np.lexsort((occurrence, times))  # stable: the anchor first on a full tie
    rank = np.empty(times.size, dtype=np.int64)
    rank[merged] = np.arange(times.size)
    return rank


def _occurrence(sorted_ns: np.ndarray) -> np.ndarray:
    """0 for the first frame of each run of equal times, 1 for the second, ..."""
    return np.arange(sorted_ns.size) - np.searchsorted(sorted_ns, sorted_ns, side="left")


def _match_rounds(
    anchor_ns: np.ndarray,
    partner_ns: np.ndarray,
    rank: np.ndarray,
    max_offset_ns: int,
    partner_of: np.ndarray,
    stop_early: bool,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Pair mutual best partners, round after round; fills ``partner_of`` and returns the
    still free (anchor, partner) positions and whether no candidate pair is left.

    A pair whose frames are each other's best free choice precedes, in the pairing
    order, every other candidate pair of either frame, so the greedy rule takes it."""
    n_a = anchor_ns.size
    a_rank, p_rank = rank[:n_a], rank[n_a:]
    free_a, free_p = np.arange(n_a), np.arange(partner_ns.size)
    while free_a.size and free_p.size:
        best_p = _best_partner(
            anchor_ns[free_a], a_rank[free_a], partner_ns[free_p], p_rank[free_p], max_offset_ns
        )
        best_a = _best_partner(
            partner_ns[free_p], p_rank[free_p], anchor_ns[free_a], a_rank[free_a], max_offset_ns
        )
        has = best_p >= 0
        candidates = int(np.count_nonzero(has))
        if candidates == 0:
            break
        mutual = np.zeros(free_a.size, dtype=bool)
        mutual[has] = best_a[best_p[has]] == np.flatnonzero(has)
        partner_of[free_a[mutual]] = free_p[best_p[mutual]]
        taken_p = np.zeros(free_p.size, dtype=bool)
        taken_p[best_p[mutual]] = True
        free_a, free_p = free_a[~mutual], free_p[~taken_p]
        if stop_early and np.count_nonzero(mutual) < _MIN_ROUND_YIELD * candidates:
            return free_a, free_p, False
    return free_a, free_p, True


def _best_partner(
    own_ns: np.ndarray,
    own_rank: np.ndarray,
    other_ns: np.ndarray,
    other_rank: np.ndarray,
    max_offset_ns: int,
) -> np.ndarray:
    """For each frame, the position in ``other`` of its best partner under the pairing
    order (|offset|, distance in the merged list, earlier pair), or -1 when none lies
    within ``max_offset_ns``.  Both inputs are sorted by merged rank, so the best one
    is the nearest other frame before or after it in the merged list."""
    right = np.searchsorted(other_rank, own_rank)
    left = right - 1
    n_other = other_ns.size
    has_left = left >= 0
    has_right = right < n_other
    left_c = np.clip(left, 0, n_other - 1)
    right_c = np.clip(right, 0, n_other - 1)
    dt_left = np.where(has_left, own_ns - other_ns[left_c], _INT64_MAX)
    dt_right = np.where(has_right, other_ns[right_c] - own_ns, _INT64_MAX)
    span_left = own_rank - other_rank[left_c]
    span_right = other_rank[right_c] - own_rank
    # Equal |offset| and span: the left pair starts earlier in the merged list and wins.
    take_right = (dt_right < dt_left) | ((dt_right == dt_left) & (span_right < span_left))
    best = np.where(take_right, right, left)
    best_dt = np.where(take_right, dt_right, dt_left)
    return np.where(best_dt <= max_offset_ns, best, -1)


def _heap_match(
    free_a: np.ndarray,
    free_p: np.ndarray,
    anchor_ns: np.ndarray,
    partner_ns: np.ndarray,
    rank: np.ndarray,
    max_offset_ns: int,
    partner_of: np.ndarray,
) -> None:
    """Finish the greedy matching of the free frames with a heap over neighbours in the
    merged list: under the pairing order the closest free pair is always adjacent there
    (any frame between two paired frames would form a closer pair with one of them)."""
    n_a = anchor_ns.size
    ids = np.concatenate([free_a, free_p + n_a])  # global id: anchors 0..n_a-1, then partners
    ids = ids[np.argsort(rank[ids], kind="stable")].tolist()
    times = np.concatenate([anchor_ns, partner_ns]).tolist()
    ranks = rank.tolist()
    prev = [-1, *range(len(ids) - 1)]
    nxt = [*range(1, len(ids)), -1]
    alive = [True] * len(ids)
    heap: list[tuple[int, int, int, int, int]] = []

    def push(i: int) -> None:
        j = nxt[i]
        a, b = ids[i], ids[j]
        if (a < n_a) != (b < n_a) and times[b] - times[a] <= max_offset_ns:
            heapq.heappush(heap, (times[b] - times[a], ranks[b] - ranks[a], ranks[a], i, j))

    for i in range(len(ids) - 1):
        push(i)
    while heap:
        *_, i, j = heapq.heappop(heap)
        if not (alive[i] and alive[j]):
            continue  # stale: one of the two was paired (two live frames stay neighbours)
        a, b = ids[i], ids[j]
        anchor_id, partner_id = (a, b) if a < n_a else (b, a)
        partner_of[anchor_id] = partner_id - n_a
        alive[i] = alive[j] = False
        before, after = prev[i], nxt[j]
        if before >= 0:
            nxt[before] = after
        if after >= 0:
            prev[after] = before
        if before >= 0 and after >= 0:
            push(before)


def _offset_stats(offset_ns: np.ndarray) -> dict[str, float]:
    if offset_ns.size == 0:
        return {
            "pairs": 0,
            "mean_abs_offset_ms": 0.0,
            "p95_abs_offset_ms": 0.0,
            "max_abs_offset_ms": 0.0,
        }
    abs_ms = np.abs(offset_ns).astype(np.float64) * 1e-6
    return {
        "pairs": int(offset_ns.size),
        "mean_abs_offset_ms": float(abs_ms.mean()),
        "p95_abs_offset_ms": float(np.percentile(abs_ms, 95)),
        "max_abs_offset_ms": float(abs_ms.max()),
    }


def _parse_times(values: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise SyncError(f"{name} must be 1-D, got shape {arr.shape!r}")
    if arr.size == 0:
        return arr.astype(np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise SyncError(
            f"{name} has dtype {arr.dtype}; pass integer nanoseconds (int64), not seconds"
        )
    return arr.astype(np.int64, copy=False)


@dataclass(frozen=True)
class TimeGap:
    """A stretch where a sensor sent nothing: from the frame (or log start) at
    ``start_ns`` to the next frame (or log end) at ``end_ns``, with about
    ``missing_frames`` frames absent at the expected rate."""

    start_ns: int
    end_ns: int
    missing_frames: int

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def to_dict(self) -> dict[str, int | float]:
        return {**asdict(self), "duration_s": self.duration_s}


def gap_report(
    time_ns: np.ndarray,
    expected_period_ns: int,
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> list[TimeGap]:
    """Gaps in a sensor's frame times (any order; sorted here) where at least one frame
    is missing at the expected period: consecutive frames more than 1.5 periods apart,
    estimated ``round(dt / period) - 1`` frames missing.  With ``start_ns``/``end_ns``
    (the log's span, e.g. the other sensor's first and last frame), a late start or
    early end is reported too (``round(dt / period)`` missing).  A sensor with no frames
    at all gives one gap over the whole span."""
    times = np.sort(_parse_times(time_ns, "time_ns"), kind="stable")
    if isinstance(expected_period_ns, bool) or not isinstance(expected_period_ns, int | np.integer):
        raise ConfigError(f"expected_period_ns = {expected_period_ns!r} must be an integer")
    if expected_period_ns <= 0:
        raise ConfigError(f"expected_period_ns = {expected_period_ns!r} must be > 0")
    period = int(expected_period_ns)
    if times.size == 0:
        if start_ns is None or end_ns is None or end_ns <= start_ns:
            return []
        return [TimeGap(int(start_ns), int(end_ns), _missing(end_ns - start_ns, period, edge=True))]
    gaps: list[TimeGap] = []
    if start_ns is not None and _missing(int(times[0]) - start_ns, period, edge=True) > 0:
        gaps.append(
            TimeGap(int(start_ns), int(times[0]), _missing(int(times[0]) - start_ns, period, True))
        )
    dt = np.diff(times)
    for k in np.flatnonzero(2 * dt > 3 * period).tolist():
        gaps.append(TimeGap(int(times[k]), int(times[k + 1]), _missing(int(dt[k]), period, False)))
    if end_ns is not None and _missing(end_ns - int(times[-1]), period, edge=True) > 0:
        gaps.append(
            TimeGap(int(times[-1]), int(end_ns), _missing(end_ns - int(times[-1]), period, True))
        )
    return gaps


def _missing(span_ns: int, period_ns: int, edge: bool) -> int:
    """Frames missing in a span: between two frames ``round(span / period) - 1``; at the
    log's start or end (no frame on that side) ``round(span / period)``."""
    if span_ns <= 0:
        return 0
    frames = (2 * span_ns + period_ns) // (2 * period_ns)  # round half up, exact in ints
    return int(frames if edge else frames - 1)
