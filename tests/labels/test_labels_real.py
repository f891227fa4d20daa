"""Labels of the real VLS-128 scans: kernels against the reference, exactly."""

from __future__ import annotations

import numpy as np
import pytest
from support.labels import kernel_label, vls128_scans

from rdbev_data.config import GridSpec, LabelConfig, RadarConfig
from rdbev_data.labels import FrameLabeler, hfov_mask, label_frame

from .reference import ref_label_frame


@pytest.fixture(scope="module")
def scans() -> tuple[np.ndarray, ...]:
    return vls128_scans()


def test_real_scans_decode_to_about_209k_points(scans: tuple[np.ndarray, ...]) -> None:
    assert len(scans) == 4
    assert [s.dtype for s in scans] == [np.float32] * 4
    assert all(205_000 < s.shape[0] < 212_000 for s in scans[1:])  # scans[0] is partial


@pytest.mark.slow
@pytest.mark.parametrize(
    "config",
    [LabelConfig(), LabelConfig(occluded_occupied_observed=True)],
    ids=["default", "occluded-observed"],
)
def test_kernels_match_reference_on_real_scans(
    scans: tuple[np.ndarray, ...], config: LabelConfig
) -> None:
    grid = GridSpec(0.35)
    hfov = hfov_mask(grid, RadarConfig())
    for points in scans:
        got = kernel_label(points, grid, hfov, config)
        want = ref_label_frame(points, grid, hfov, config)
        for name in ("occupied", "observed", "states", "counts"):
            np.testing.assert_array_equal(got[name], want[name], err_msg=name)
        # the labeler (bins restricted to those that reach the HFOV) gives the same states
        np.testing.assert_array_equal(
            FrameLabeler(grid, RadarConfig(), config).label(points), want["states"]
        )


def test_real_scan_labels_are_plausible(scans: tuple[np.ndarray, ...]) -> None:
    grid = GridSpec(0.35)
    for points in scans[1:]:
        states = label_frame(points, grid, RadarConfig(), LabelConfig())
        counts = np.bincount(states.ravel(), minlength=4)
        hfov = hfov_mask(grid, RadarConfig())
        assert counts[0] == np.count_nonzero(~hfov)
        # a cluttered yard: an obstacle 3-12 m ahead in most bins, so most of the HFOV is
        # unknown; still hundreds of free and occupied cells
        assert 800 < counts[2] < 5000 and 100 < counts[3] < 1000


@pytest.mark.parametrize("ground", ["height", "plane"])
def test_hfov_restriction_changes_no_state_on_real_scans(
    scans: tuple[np.ndarray, ...], ground: str
) -> None:
    config = LabelConfig(ground=ground)
    for res in (0.5, 0.35):
        grid = GridSpec(res)
        restricted = FrameLabeler(grid, RadarConfig(), config)
        everything = FrameLabeler(grid, RadarConfig(), config, hfov_only=False)
        assert restricted.arc != (-1, -1) and everything.arc == (-1, -1)
        for points in scans:
            np.testing.assert_array_equal(restricted.label(points), everything.label(points))
        assert restricted.counters.plane_fallbacks == 0
