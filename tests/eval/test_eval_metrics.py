"""Metrics: scikit-learn agreement, hand-computed edge cases, kernel vs numpy reference."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import average_precision_score

from rdbev_data.config import GridSpec, default_rig
from rdbev_data.errors import EvalError
from rdbev_data.eval import FLOAT16, FLOAT32, PAPER_BANDS, Band, EvalAccumulator, binning_for
from rdbev_data.eval._kernels import accumulate
from rdbev_data.eval.bands import band_bits, cell_polar
from rdbev_data.eval.metrics import (
    ap_error_bound,
    average_precision,
    best_f1_bin,
    iou_at,
    pr_curve,
)

from .reference import histograms_reference


def _row(values: list[float], dtype: type = np.float16) -> np.ndarray:
    return np.array(values, dtype=dtype)[None, None, :]


def _states(values: list[int]) -> np.ndarray:
    return np.array(values, dtype=np.uint8)[None, None, :]


def _acc(n: int, binning=FLOAT16) -> EvalAccumulator:  # type: ignore[no-untyped-def]
    return EvalAccumulator((1, n), binning=binning)


def _sklearn_ap(probs: np.ndarray, states: np.ndarray) -> float:
    m = states >= 2
    return float(average_precision_score(states[m] == 3, probs[m].astype(np.float64)))


# --- hand-computed cases -------------------------------------------------------------


def test_ties_hand_computed() -> None:
    # scores 0.875, 0.5, 0.5, 0.125 (exact in float16), labels occ, free, occ, free.
    # Thresholds: 0.875 -> TP 1 FP 0 (P 1, R .5); 0.5 (tie) -> TP 2 FP 1 (P 2/3, R 1).
    # AP = .5 * 1 + .5 * 2/3 = 5/6.  F1: 2/3, 4/5, 2/3 -> t* = 0.5, IoU = 2 / (1 + 2).
    # Unknown cells scored 0.625 and 0.25: one of two >= 0.5 -> UHR 0.5.
    acc = _acc(6)
    acc.update(_row([0.875, 0.5, 0.5, 0.125, 0.625, 0.25]), _states([3, 2, 3, 2, 1, 1]))
    r = acc.result()
    assert r.ap == pytest.approx(5 / 6, abs=1e-15)
    assert r.threshold == 0.5
    assert r.iou == pytest.approx(2 / 3, abs=1e-15)
    assert r.uhr == 0.5
    assert r.pos_frac == 0.5
    assert (r.cells, r.positives, r.unknown_cells, r.frames) == (4, 2, 2, 1)
    assert r.ap_error_bound == 0.0
    assert r.constant_scores is False


def test_all_tied_is_pos_frac() -> None:
    acc = _acc(5)
    acc.update(_row([0.25] * 5), _states([3, 2, 2, 2, 1]))
    r = acc.result()
    assert r.ap == pytest.approx(0.25)
    assert r.threshold == 0.25
    assert r.iou == pytest.approx(0.25)
    assert r.uhr == 1.0
    assert r.constant_scores is True


def test_f1_tie_takes_highest_threshold() -> None:
    # 0.75 occ, 0.5 free, 0.25 free, 0.125 occ (P = 2): F1 = 2/3, 1/2, 2/5, 2/3; the
    # maximum is reached twice and the higher threshold wins.
    acc = _acc(4)
    acc.update(_row([0.75, 0.5, 0.25, 0.125]), _states([3, 2, 2, 3]))
    assert acc.result().threshold == 0.75


def test_no_positives_gives_none() -> None:
    acc = _acc(3)
    acc.update(_row([0.5, 0.25, 0.75]), _states([2, 2, 1]))
    r = acc.result()
    assert r.ap is None and r.threshold is None and r.iou is None and r.uhr is None
    assert r.pos_frac == 0.0
    assert json.loads(json.dumps(r.to_dict()))["ap"] is None


def test_empty_everything() -> None:
    r = _acc(2).result()
    assert (r.ap, r.iou, r.threshold, r.uhr, r.pos_frac, r.cells, r.frames) == (
        None,
        None,
        None,
        None,
        None,
        0,
        0,
    )
    assert r.curve is None


def test_empty_band_reports_null() -> None:
    far = Band("far", "range_m", 500.0, 600.0, "500-600 m")
    grid = GridSpec(res_m=10.0)
    acc = EvalAccumulator.for_grid(grid, default_rig().radar, bands=(far,))
    rng = np.random.default_rng(0)
    acc.update(
        rng.random(grid.shape).astype(np.float16),
        rng.integers(1, 4, grid.shape).astype(np.uint8),
    )
    r = acc.result()
    band = r.band("far")
    assert (band.ap, band.iou, band.pos_frac, band.cells, band.curve) == (None, None, None, 0, None)
    assert r.ap is not None
    out = json.loads(json.dumps(r.to_dict()))
    assert out["bands"]["far"]["ap"] is None and out["bands"]["far"]["iou"] is None
    with pytest.raises(KeyError, match="no band 'near'"):
        r.band("near")


def test_band_without_positives_has_iou_zero_if_predicted() -> None:
    # A band with free cells only: AP undefined, IoU = 0 / (FP + 0) = 0 when FP > 0.
    pos = np.array([0, 0, 0], dtype=np.int64)
    neg = np.array([1, 0, 2], dtype=np.int64)
    assert average_precision(pos, neg) is None
    assert iou_at(pos, neg, 1) == 0.0
    assert iou_at(pos, np.zeros(3, np.int64), 1) is None
    assert iou_at(pos, neg, None) is None


def test_all_unknown_frames_only_change_uhr() -> None:
    rng = np.random.default_rng(1)
    probs = rng.random((3, 4, 5)).astype(np.float16)
    states = rng.integers(1, 4, (3, 4, 5)).astype(np.uint8)
    a = EvalAccumulator((4, 5))
    a.update(probs, states)
    b = EvalAccumulator((4, 5))
    b.update(probs, states)
    b.update(np.zeros((2, 4, 5), np.float16), np.ones((2, 4, 5), np.uint8))
    ra, rb = a.result(), b.result()
    assert (ra.ap, ra.iou, ra.threshold, ra.cells) == (rb.ap, rb.iou, rb.threshold, rb.cells)
    assert rb.unknown_cells == ra.unknown_cells + 40
    assert ra.threshold > 0  # type: ignore[operator]
    hallucinated = ra.uhr * ra.unknown_cells  # type: ignore[operator]
    assert rb.uhr == pytest.approx(hallucinated / rb.unknown_cells)
    only_unknown = EvalAccumulator((4, 5))
    only_unknown.update(np.ones((2, 4, 5), np.float16), np.ones((2, 4, 5), np.uint8))
    r = only_unknown.result()
    assert r.ap is None and r.uhr is None and r.unknown_cells == 40


def test_outside_hfov_is_ignored() -> None:
    acc = _acc(3)
    acc.update(_row([1.0, 0.0, 0.0]), _states([0, 3, 2]))
    r = acc.result()
    assert r.cells == 2 and r.unknown_cells == 0
    assert r.ap == 0.5  # one positive at the same (lowest) score as the negative


def test_negative_zero_counts_as_zero() -> None:
    acc = _acc(2, FLOAT32)
    acc.update(_row([-0.0, 0.0], np.float32), _states([3, 2]))
    r = acc.result()
    assert r.constant_scores and r.ap == 0.5 and r.threshold == 0.0


# --- scikit-learn agreement -----------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 400),
    levels=st.integers(1, 40),
    seed=st.integers(0, 2**32 - 1),
    dtype=st.sampled_from([np.float16, np.float32]),
)
def test_matches_sklearn_with_ties(n: int, levels: int, seed: int, dtype: type) -> None:
    rng = np.random.default_rng(seed)
    probs = (rng.integers(0, levels + 1, n) / levels).astype(dtype)
    states = rng.integers(1, 4, n).astype(np.uint8)
    acc = _acc(n, binning_for(dtype))
    acc.update(probs[None, None], states[None, None])
    r = acc.result()
    if not (states == 3).any():
        assert r.ap is None
        return
    ref = _sklearn_ap(probs, states)
    assert r.ap == pytest.approx(ref, abs=1e-12)
    assert abs(r.ap - ref) <= r.ap_error_bound + 1e-12  # type: ignore[operator]


def test_matches_sklearn_random_float16() -> None:
    rng = np.random.default_rng(2)
    probs = rng.random(300_000).astype(np.float16)
    states = rng.integers(1, 4, 300_000).astype(np.uint8)
    acc = _acc(300_000)
    acc.update(probs[None, None], states[None, None])
    assert acc.result().ap == pytest.approx(_sklearn_ap(probs, states), abs=1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_matches_sklearn_realistic_float32(dtype: type) -> None:
    # Logistic scores, 5 % positives, positives shifted up: the shape of a trained model.
    rng = np.random.default_rng(3)
    n = 400_000
    states = np.where(rng.random(n) < 0.05, 3, 2).astype(np.uint8)
    logits = rng.normal(-2.5, 1.5, n) + 2.0 * (states == 3)
    probs = (1.0 / (1.0 + np.exp(-logits))).astype(dtype)
    acc = _acc(n, binning_for(dtype))
    acc.update(probs[None, None], states[None, None])
    r = acc.result()
    ref = _sklearn_ap(probs.astype(np.float32), states)
    assert abs(r.ap - ref) < 1e-4  # type: ignore[operator]
    assert abs(r.ap - ref) <= r.ap_error_bound  # type: ignore[operator]
    assert 0 < r.ap_error_bound < 1e-3


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 2000), spread=st.floats(1e-6, 1.0))
def test_ap_error_bound_holds(seed: int, n: int, spread: float) -> None:
    # Scores crowded into a narrow interval, so many distinct float32 values share bins.
    rng = np.random.default_rng(seed)
    probs = (0.5 + spread * 0.49 * rng.random(n)).astype(np.float32)
    states = rng.integers(2, 4, n).astype(np.uint8)
    acc = _acc(n, FLOAT32)
    acc.update(probs[None, None], states[None, None])
    r = acc.result()
    if r.ap is None:
        return
    assert abs(r.ap - _sklearn_ap(probs, states)) <= r.ap_error_bound + 1e-12


def test_threshold_rule_reproduces_iou_and_uhr() -> None:
    rng = np.random.default_rng(4)
    for binning, dtype in ((FLOAT16, np.float16), (FLOAT32, np.float32)):
        probs = rng.random((5, 30, 40)).astype(dtype)
        states = rng.integers(0, 4, (5, 30, 40)).astype(np.uint8)
        probs = np.where(states == 3, np.sqrt(probs), probs).astype(dtype)
        acc = EvalAccumulator((30, 40), binning=binning)
        acc.update(probs, states)
        r = acc.result()
        pred = probs >= r.threshold
        tp = np.sum(pred & (states == 3))
        fp = np.sum(pred & (states == 2))
        fn = np.sum(~pred & (states == 3))
        assert r.iou == pytest.approx(tp / (tp + fp + fn), abs=1e-15)
        assert r.uhr == pytest.approx(np.sum(pred & (states == 1)) / np.sum(states == 1), abs=1e-15)


def test_blocks_equal_frame_by_frame() -> None:
    rng = np.random.default_rng(5)
    grid = GridSpec(res_m=4.0)
    probs = rng.random((7, *grid.shape)).astype(np.float16)
    states = rng.integers(0, 4, (7, *grid.shape)).astype(np.uint8)
    whole = EvalAccumulator.for_grid(grid, default_rig().radar)
    whole.update(probs, states)
    parts = EvalAccumulator.for_grid(grid, default_rig().radar)
    for i in range(7):
        parts.update(probs[i], states[i])
    assert np.array_equal(whole.hist, parts.hist)
    assert whole.result().to_dict(True) == parts.result().to_dict(True)


# --- kernel vs plain numpy reference --------------------------------------------------


@pytest.mark.parametrize("binning", [FLOAT16, FLOAT32])
def test_kernel_matches_numpy_reference(binning) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(6)
    grid = GridSpec(res_m=1.0)
    range_m, az = cell_polar(grid, default_rig().radar)
    cell_bands = band_bits(range_m, az, PAPER_BANDS)
    k = 4
    probs = rng.random((k, *grid.shape)) ** 3
    probs[0, :3, :3] = -0.0
    probs = probs.astype(binning.dtype)
    states = rng.integers(0, 4, (k, *grid.shape)).astype(np.uint8)
    acc = EvalAccumulator(grid.shape, bands=PAPER_BANDS, cell_bands=cell_bands, binning=binning)
    acc.update(probs, states)
    hist, mixed = histograms_reference(probs, states, cell_bands, len(PAPER_BANDS), binning)
    assert np.array_equal(acc.hist, hist)
    assert np.array_equal(acc.mixed, mixed)
    assert (binning is FLOAT32) == bool(mixed.any())


def test_kernel_reports_first_bad_cell() -> None:
    bits = np.array([[0x3000, 0x3C01, 0x7E00]], dtype=np.uint16)
    states = np.ones((1, 3), np.uint8)
    hist = np.zeros((3, FLOAT16.n_bins), np.int64)
    low = np.full(FLOAT16.n_bins, -1, np.int64)
    mixed = np.zeros(FLOAT16.n_bins, np.bool_)
    args = (0, FLOAT16.max_bin, FLOAT16.neg_zero_bits, hist, low, mixed)
    assert accumulate(bits, states, np.zeros(3, np.uint16), *args) == (1, 1)
    states[0, 0] = 9
    assert accumulate(bits, states, np.zeros(3, np.uint16), *args) == (0, 2)


# --- bad input ------------------------------------------------------------------------


@pytest.mark.parametrize("value", [np.nan, -0.25, 1.5, np.inf, -np.inf])
@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64])
def test_bad_scores_name_frame_and_cell(value: float, dtype: type) -> None:
    probs = np.full((4, 3, 5), 0.5, dtype=dtype)
    probs[2, 1, 3] = value
    acc = EvalAccumulator((3, 5), binning=binning_for(dtype))
    with pytest.raises(EvalError, match=r"sequence 's1' frame 12 cell \(row 1, col 3\).*\[0, 1\]"):
        acc.update(probs, np.full((4, 3, 5), 2, np.uint8), sequence="s1", first_frame=10)
    with pytest.raises(EvalError, match="saw bad input"):
        acc.result()


def test_bad_state() -> None:
    acc = _acc(3)
    with pytest.raises(EvalError, match=r"frame 0 cell \(row 0, col 2\): label state 4"):
        acc.update(_row([0.1, 0.2, 0.3]), _states([1, 2, 4]))


@pytest.mark.parametrize("value", [256, -1, 4])
def test_bad_wide_state_is_not_wrapped(value: int) -> None:
    states = np.full((2, 1, 3), 2, np.int64)
    states[1, 0, 1] = value
    with pytest.raises(EvalError, match=rf"frame 6 cell \(row 0, col 1\): label state {value}"):
        _acc(3).update(np.zeros((2, 1, 3), np.float16), states, first_frame=5)


def test_bad_shapes_and_dtypes() -> None:
    acc = _acc(3)
    with pytest.raises(EvalError, match=r"do not match the grid \(1, 3\)"):
        acc.update(np.zeros((1, 1, 4), np.float16), np.zeros((1, 1, 4), np.uint8))
    with pytest.raises(EvalError, match="float16 binning got 'float32'"):
        acc.update(np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8))
    with pytest.raises(EvalError, match="must be float, got dtype 'int64'"):
        acc.update(np.zeros((1, 3), np.int64), np.zeros((1, 3), np.uint8))
    with pytest.raises(EvalError, match="label states must be integers"):
        acc.update(np.zeros((1, 3), np.float16), np.zeros((1, 3), np.float32))
    with pytest.raises(EvalError, match="must be float16, float32 or float64"):
        binning_for("int8")
    with pytest.raises(EvalError, match="cell_bands shape"):
        EvalAccumulator((2, 2), cell_bands=np.zeros((3, 3), np.uint16))
    with pytest.raises(EvalError, match="bands given without cell_bands"):
        EvalAccumulator((2, 2), bands=PAPER_BANDS)
    with pytest.raises(EvalError, match="bin 99999999 outside"):
        FLOAT16.threshold_of(99_999_999)


# --- curves and helpers ---------------------------------------------------------------


def test_pr_curve_downsampled() -> None:
    rng = np.random.default_rng(7)
    pos = rng.integers(0, 5, FLOAT16.n_bins)
    neg = rng.integers(0, 50, FLOAT16.n_bins)
    curve = pr_curve(pos, neg, FLOAT16.thresholds(), max_points=100)
    assert curve is not None and len(curve.recall) <= 100
    assert curve.recall[-1] == 1.0 and np.all(np.diff(curve.recall) >= 0)
    assert np.all(np.diff(curve.threshold) <= 0)
    full = pr_curve(pos, neg, FLOAT16.thresholds(), max_points=10**6)
    assert full is not None and curve.precision[0] == full.precision[0]
    assert len(full.recall) == np.count_nonzero(pos + neg)
    assert pr_curve(np.zeros(3, np.int64), np.ones(3, np.int64), np.zeros(3)) is None


def test_helpers_on_empty_histograms() -> None:
    zeros = np.zeros(4, np.int64)
    assert best_f1_bin(zeros, zeros) is None
    assert ap_error_bound(zeros, zeros, np.zeros(4, bool)) == 0.0


# --- pinned numbers (nuscenes-style test_delta) ---------------------------------------


def test_delta() -> None:
    """Fixed seeded input with its expected numbers written down.

    Change the expected values only with a comment here saying why (a bug fix in a
    metric, a changed definition with a METRICS_VERSION bump).
    """
    rng = np.random.default_rng(20240601)
    grid = GridSpec(res_m=2.0)
    states = rng.choice(
        np.array([0, 1, 2, 3], np.uint8), size=(20, *grid.shape), p=[0.3, 0.2, 0.45, 0.05]
    )
    logits = rng.normal(-2.0, 1.0, states.shape) + 1.5 * (states == 3)
    probs = (1.0 / (1.0 + np.exp(-logits))).astype(np.float16)
    acc = EvalAccumulator.for_grid(grid, default_rig().radar)
    acc.update(probs, states)
    r = acc.result()
    # Pinned with METRICS_VERSION 1.0; cross-checked when written against scikit-learn's
    # average_precision_score and a brute-force F1 search over the unique scores.
    expected = {
        "ap": 0.49547610068041215,
        "iou": 0.33152173913043476,
        "threshold": 0.379638671875,
        "uhr": 0.05694107261090267,
        "pos_frac": 0.10362331524593034,
        "cells": 11426,
        "0-20m": 0.4946216396516456,
        "40-60m": 0.32558139534883723,
        "15-32deg": 0.5016778381777989,
    }
    got = {
        "ap": r.ap,
        "iou": r.iou,
        "threshold": r.threshold,
        "uhr": r.uhr,
        "pos_frac": r.pos_frac,
        "cells": r.cells,
        "0-20m": r.band("0-20m").ap,
        "40-60m": r.band("40-60m").iou,
        "15-32deg": r.band("15-32deg").ap,
    }
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, abs=1e-9), key
