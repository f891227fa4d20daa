"""Bands: cell range/azimuth from the radar and band membership."""

from __future__ import annotations

import numpy as np
import pytest

from rdbev_data.config import GridSpec, RadarConfig
from rdbev_data.errors import EvalError
from rdbev_data.eval import PAPER_BANDS, Band, cell_polar
from rdbev_data.eval.bands import band_bits
from rdbev_data.labels import hfov_mask


def test_cell_polar_by_hand() -> None:
    grid = GridSpec(res_m=1.0, x_min_m=0.0, x_max_m=4.0, y_min_m=-2.0, y_max_m=2.0)
    radar = RadarConfig(x_m=0.5, y_m=-0.5)
    range_m, az = cell_polar(grid, radar)
    # Row 2, column 3: centre (2.5, 1.5); from the radar (2.0, 2.0): 45 deg to the left.
    assert range_m[2, 3] == pytest.approx(np.hypot(2.0, 2.0))
    assert az[2, 3] == pytest.approx(45.0)
    # Row 0, column 1 holds the radar position's cell: centre (0.5, -0.5), range 0.
    assert range_m[0, 1] == 0.0 and az[0, 1] == 0.0
    # Row 0, column 0: centre (0.5, -1.5), 1 m to the radar's right at the same x.
    assert az[0, 0] == pytest.approx(-90.0) and range_m[0, 0] == pytest.approx(1.0)


def test_cell_polar_right_and_behind() -> None:
    grid = GridSpec(res_m=1.0, x_min_m=-2.0, x_max_m=2.0, y_min_m=-2.0, y_max_m=2.0)
    range_m, az = cell_polar(grid, RadarConfig(x_m=0.5, y_m=0.5))
    assert az[2, 1] == pytest.approx(-90.0)  # centre (0.5, -0.5): 1 m to the right
    assert az[0, 2] == pytest.approx(180.0)  # centre (-1.5, 0.5): straight behind
    assert range_m[0, 2] == pytest.approx(2.0)


def test_yaw_rotates_azimuth() -> None:
    grid = GridSpec(res_m=2.0)
    r0, a0 = cell_polar(grid, RadarConfig(yaw_deg=0.0))
    r1, a1 = cell_polar(grid, RadarConfig(yaw_deg=10.0))
    np.testing.assert_allclose(r0, r1)
    np.testing.assert_allclose(((a0 - 10.0 + 180.0) % 360.0) - 180.0, a1, atol=1e-9)


@pytest.mark.parametrize("radar", [RadarConfig(), RadarConfig(x_m=1.2, y_m=0.3, yaw_deg=7.0)])
def test_azimuth_bands_partition_the_hfov(radar: RadarConfig) -> None:
    # Every HFOV cell (the labels' mask) lies in exactly one azimuth band, none outside.
    grid = GridSpec(res_m=0.35)
    bits = band_bits(*cell_polar(grid, radar), PAPER_BANDS)
    az_bits = sum(1 << i for i, b in enumerate(PAPER_BANDS) if b.quantity == "azimuth_deg")
    in_az = bits & az_bits
    hfov = hfov_mask(grid, radar)
    assert hfov.sum() > 1000
    assert np.all(np.isin(in_az[hfov], [1 << 3, 1 << 4]))
    assert np.all(in_az[~hfov] == 0)


def test_band_membership() -> None:
    range_m = np.array([[0.0, 19.999, 20.0, 40.0, 60.0, 60.001]])
    az = np.array([[0.0, -14.99, 15.0, -32.0, 32.0, 32.01]])
    bits = band_bits(range_m, az, PAPER_BANDS)
    names = [b.name for b in PAPER_BANDS]

    def members(col: int) -> list[str]:
        return [n for i, n in enumerate(names) if bits[0, col] >> i & 1]

    assert members(0) == ["0-20m", "0-15deg"]
    assert members(1) == ["0-20m", "0-15deg"]
    assert members(2) == ["20-40m", "15-32deg"]
    assert members(3) == ["40-60m", "15-32deg"]
    assert members(4) == ["40-60m", "15-32deg"]  # closed upper ends: 60 m and 32 deg
    assert members(5) == []
    assert bits.dtype == np.uint16


def test_band_errors() -> None:
    with pytest.raises(EvalError, match="quantity 'height_m' is not one of"):
        Band("h", "height_m", 0, 1, "h")
    with pytest.raises(EvalError, match="hi 1 must exceed lo 2"):
        Band("h", "range_m", 2, 1, "h")
    one = np.zeros((1, 1))
    with pytest.raises(EvalError, match="at most 16 are supported"):
        band_bits(one, one, [Band(f"b{i}", "range_m", i, i + 1, "b") for i in range(17)])
    with pytest.raises(EvalError, match="band names must be unique"):
        band_bits(one, one, [PAPER_BANDS[0], PAPER_BANDS[0]])
    with pytest.raises(EvalError, match="range shape"):
        band_bits(one, np.zeros((2, 2)), PAPER_BANDS)
