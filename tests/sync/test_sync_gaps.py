"""gap_report: where a sensor sent nothing for a while."""

from __future__ import annotations

import numpy as np
import pytest

from rdbev_data.errors import ConfigError
from rdbev_data.sync import SyncError, TimeGap, gap_report

PERIOD = 100_000_000  # 10 Hz


def test_regular_stream_has_no_gaps() -> None:
    times = np.arange(50) * PERIOD + np.random.default_rng(0).integers(-5, 5, 50) * 1_000_000
    assert gap_report(times, PERIOD) == []


def test_interior_gap_counts_missing_frames() -> None:
    times = np.concatenate([np.arange(10), np.arange(14, 20)]) * PERIOD  # frames 10..13 missing
    assert gap_report(times, PERIOD) == [TimeGap(9 * PERIOD, 14 * PERIOD, 4)]


def test_threshold_is_one_and_a_half_periods() -> None:
    assert gap_report(np.array([0, 3 * PERIOD // 2]), PERIOD) == []
    assert gap_report(np.array([0, 3 * PERIOD // 2 + 1]), PERIOD) == [
        TimeGap(0, 3 * PERIOD // 2 + 1, 1)
    ]


def test_unsorted_input_is_sorted_first() -> None:
    times = np.array([5, 0, 1, 6, 2]) * PERIOD
    assert gap_report(times, PERIOD) == [TimeGap(2 * PERIOD, 5 * PERIOD, 2)]


def test_late_start_and_early_end_against_log_span() -> None:
    times = np.arange(30, 70) * PERIOD  # the log runs 0 .. 100 periods
    gaps = gap_report(times, PERIOD, start_ns=0, end_ns=100 * PERIOD)
    assert gaps == [TimeGap(0, 30 * PERIOD, 30), TimeGap(69 * PERIOD, 100 * PERIOD, 31)]
    assert gaps[0].duration_s == pytest.approx(3.0)
    assert gaps[0].to_dict() == {
        "start_ns": 0,
        "end_ns": 30 * PERIOD,
        "missing_frames": 30,
        "duration_s": 3.0,
    }
    # a start within half a period of the first frame is no gap
    assert gap_report(times, PERIOD, start_ns=30 * PERIOD - PERIOD // 2 + 1) == []


def test_sensor_absent_for_the_whole_log() -> None:
    empty = np.array([], dtype=np.int64)
    assert gap_report(empty, PERIOD, start_ns=0, end_ns=10 * PERIOD) == [
        TimeGap(0, 10 * PERIOD, 10)
    ]
    assert gap_report(empty, PERIOD) == []


@pytest.mark.parametrize(
    ("args", "error", "match"),
    [
        ((np.array([0.0, 1.0]), PERIOD), SyncError, "time_ns has dtype float64"),
        ((np.zeros((2, 2), np.int64), PERIOD), SyncError, "time_ns must be 1-D"),
        ((np.array([0, 1]), 0), ConfigError, "expected_period_ns = 0 must be > 0"),
        ((np.array([0, 1]), 0.1), ConfigError, "expected_period_ns = 0.1 must be an integer"),
    ],
)
def test_errors(args: tuple, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        gap_report(*args)
