"""The beamforming kernel: steering convention, reference equality, calibration, BEV lookup."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rdbev_data.beamform import (
    azimuth_grid,
    bev_sampler,
    check_rx_geometry,
    leakage_gates,
    normalise_power,
    range_azimuth_power,
    rx_calibration,
    sample_bev,
    steering_vectors,
)
from rdbev_data.config import GridSpec, RadarConfig, load_rig, rig_to_toml
from rdbev_data.errors import ConfigError, EvalError
from rdbev_data.eval.bands import cell_polar
from rdbev_data.sim._radar import RadarModel, RadarSimOptions

from .reference import reference_power

SMALL = RadarConfig(n_range=64, n_doppler=16)


def point_target_cube(radar: RadarConfig, azimuth_deg: float, range_m: float) -> np.ndarray:
    """Noise-free simulator cube of one point target (no leakage)."""
    model = RadarModel(radar, RadarSimOptions(noise_rms_counts=0.0))
    th = math.radians(azimuth_deg)
    pos = np.array([[range_m * math.cos(th), range_m * math.sin(th), 0.0]])
    cube, _ = model.synthesize(
        model.point_scatterers(pos, np.array([10.0])), np.random.default_rng(0), leakage=False
    )
    return cube


def peak_deg(power: np.ndarray, azimuth_rad: np.ndarray) -> float:
    return float(np.degrees(azimuth_rad[np.unravel_index(power.argmax(), power.shape)[1]]))


@pytest.mark.parametrize(
    ("shape", "chirps"),
    [((2, 8, 12, 16), [0, 1]), ((2, 8, 12, 16), [1]), ((4, 12, 9, 5), [0, 2, 3])],
)
def test_kernel_matches_reference(shape: tuple[int, int, int, int], chirps: list[int]) -> None:
    rng = np.random.default_rng(len(chirps))
    cube = rng.integers(-32768, 32768, size=(*shape, 2), dtype=np.int16)
    cube[0, :, 0] = -32768  # the extreme value: products of 2**30 must stay exact
    n_rx = shape[1]
    radar = RadarConfig(
        n_rx=n_rx,
        rx_positions_m=tuple(0.002 * i for i in range(n_rx)),
        rx_gain=tuple(rng.uniform(0.5, 2.0, n_rx)),
        rx_phase_deg=tuple(rng.uniform(-180, 180, n_rx)),
    )
    steering = steering_vectors(radar, np.radians(np.linspace(-40, 40, 23)))
    got = range_azimuth_power(cube, steering, chirps)
    expected = reference_power(cube, steering, chirps)
    assert got.dtype == np.float32 and got.shape == (shape[2], 23)
    np.testing.assert_allclose(got, expected, rtol=2e-6, atol=1e-6 * expected.max())


def test_covariance_is_exact() -> None:
    """The kernel's per-gate covariance equals an integer numpy computation bit for bit
    (the power then differs from the reference above only by float rounding)."""
    from rdbev_data.beamform import _covariance

    rng = np.random.default_rng(5)
    cube = rng.integers(-32768, 32768, size=(3, 6, 7, 64, 2), dtype=np.int16)
    chirps = np.array([0, 2])
    got = np.zeros((7, 6, 6, 2))
    _covariance(cube, chirps, got)
    x = cube[chirps].astype(np.int64)
    re, im = x[..., 0], x[..., 1]  # (c, n, r, d)
    # x_i conj(x_j) = (re_i re_j + im_i im_j) + j (im_i re_j - re_i im_j), in int64
    s_re = np.einsum("cird,cjrd->rij", re, re) + np.einsum("cird,cjrd->rij", im, im)
    s_im = np.einsum("cird,cjrd->rij", im, re) - np.einsum("cird,cjrd->rij", re, im)
    upper = np.triu(np.ones((6, 6), bool))
    np.testing.assert_array_equal(got[:, upper, 0], s_re[:, upper].astype(np.float64))
    np.testing.assert_array_equal(got[:, upper, 1], s_im[:, upper].astype(np.float64))
    assert np.all(got[:, ~upper] == 0.0)


def test_kernel_refusals() -> None:
    steering = steering_vectors(SMALL, azimuth_grid(SMALL))
    cube = np.zeros(SMALL.cube_shape, np.int16)
    with pytest.raises(EvalError, match=r"chirp indices \[2\] must be a non-empty subset of 0..1"):
        range_azimuth_power(cube, steering, [2])
    with pytest.raises(EvalError, match="does not fit the cube's 4 rx"):
        range_azimuth_power(cube[:, :4], steering, [0])
    with pytest.raises(EvalError, match="dtype float32 is not int16"):
        range_azimuth_power(cube.astype(np.float32), steering, [0])
    with pytest.raises(EvalError, match=r"cube shape \(8, 64\) is not"):
        range_azimuth_power(cube[0, :, :, 0, 0], steering, [0])


@pytest.mark.parametrize("azimuth_deg", [-25.0, -8.0, 0.0, 11.0, 27.0])
def test_steering_sign_matches_simulator(azimuth_deg: float) -> None:
    cube = point_target_cube(SMALL, azimuth_deg, 12.0)
    fine = np.radians(np.linspace(-32, 32, 129))
    steering = steering_vectors(SMALL, fine)
    for chirps in ([0], [1], [0, 1]):
        power = range_azimuth_power(cube, steering, chirps)
        assert peak_deg(power, fine) == pytest.approx(azimuth_deg, abs=0.5)
        gate = int(np.unravel_index(power.argmax(), power.shape)[0])
        assert gate == round(12.0 / SMALL.range_gate_m)


def test_calibration_phase_ramp_moves_and_restores_the_peak() -> None:
    n = SMALL.n_rx
    ramp_deg = 30.0  # per rx at lambda/2: shifts sin(azimuth) by 30/180
    ramp = tuple(ramp_deg * i for i in range(n))
    cube = point_target_cube(SMALL, 0.0, 12.0)
    x = cube[..., 0].astype(np.float64) + 1j * cube[..., 1]
    x *= np.exp(1j * np.radians(np.array(ramp)))[None, :, None, None]
    skewed = np.stack([np.round(x.real), np.round(x.imag)], -1).astype(np.int16)
    calibrated = dataclasses.replace(SMALL, rx_gain=(1.0,) * n, rx_phase_deg=ramp)
    fine = np.radians(np.linspace(-32, 32, 257))
    shift_deg = math.degrees(math.asin(ramp_deg / 180.0))
    ideal = range_azimuth_power(skewed, steering_vectors(SMALL, fine), [0])
    assert peak_deg(ideal, fine) == pytest.approx(shift_deg, abs=0.5)
    restored = range_azimuth_power(skewed, steering_vectors(calibrated, fine), [0])
    assert peak_deg(restored, fine) == pytest.approx(0.0, abs=0.5)
    wrong = range_azimuth_power(cube, steering_vectors(calibrated, fine), [0])
    assert peak_deg(wrong, fine) == pytest.approx(-shift_deg, abs=0.5)


def test_calibration_values_and_checks() -> None:
    radar = dataclasses.replace(SMALL, rx_gain=(2.0,) * 8, rx_phase_deg=(90.0,) * 8)
    np.testing.assert_allclose(rx_calibration(radar), 2j * np.ones(8), atol=1e-12)
    np.testing.assert_allclose(rx_calibration(SMALL), np.ones(8))
    steer = steering_vectors(radar, np.array([0.0]))
    np.testing.assert_allclose(steer, 2j * np.ones((1, 8)), atol=1e-6)
    with pytest.raises(ConfigError, match=r"radar.rx_gain = \(1.0, 1.0\) is invalid: expected 8"):
        RadarConfig(rx_gain=(1.0, 1.0))
    with pytest.raises(ConfigError, match="radar.rx_gain .* values > 0"):
        RadarConfig(rx_gain=(1.0,) * 7 + (0.0,))
    with pytest.raises(ConfigError, match="radar.rx_phase_deg .* finite values"):
        RadarConfig(rx_phase_deg=(0.0,) * 7 + (math.nan,))


def test_calibration_round_trips_through_rig_toml(tmp_path: Path) -> None:
    rig = load_rig(None)
    radar = dataclasses.replace(
        rig.radar, rx_gain=tuple(1.0 + 0.1 * i for i in range(8)), rx_phase_deg=(5.0,) * 8
    )
    path = tmp_path / "rig.toml"
    path.write_text(rig_to_toml(dataclasses.replace(rig, radar=radar)))
    assert load_rig(path).radar == radar
    path.write_text(rig_to_toml(rig))
    assert load_rig(path).radar.rx_gain == ()


@pytest.mark.parametrize(
    ("positions", "n_rx", "problem"),
    [
        ((0.0,) * 8, None, "spans no aperture"),
        ((0.0, 0.002, math.inf, 0.006, 0.008, 0.01, 0.012, 0.014), None, "not finite"),
        (tuple(0.002 * i for i in range(8)), 12, "has 8 values for 12 rx"),
    ],
)
def test_unusable_geometry_names_the_field(
    positions: tuple[float, ...], n_rx: int | None, problem: str
) -> None:
    radar = RadarConfig(rx_positions_m=positions)
    with pytest.raises(ConfigError, match=rf"radar.rx_positions_m = .* {problem}"):
        check_rx_geometry(radar, n_rx)
    if n_rx is None:
        with pytest.raises(ConfigError, match="radar.rx_positions_m"):
            steering_vectors(radar, np.zeros(3))
    with pytest.raises(ConfigError, match="radar.rx_positions_m"):
        RadarConfig(rx_positions_m=())


def test_azimuth_grid_oversamples_the_beamwidth() -> None:
    radar = RadarConfig()
    grid = azimuth_grid(radar)
    half = math.radians(radar.hfov_deg / 2)
    assert grid[0] == pytest.approx(-half) and grid[-1] == pytest.approx(half)
    step = np.diff(grid)
    # 8 rx at lambda/2: aperture 4 lambda, main lobe 0.25 in sin(azimuth), / 4.
    assert np.all(step <= 0.25 / 4 + 1e-12) and np.allclose(step, step[0])
    assert grid.size == math.ceil(2 * half / (0.25 / 4)) + 1
    assert azimuth_grid(radar, oversample=8).size > grid.size
    with pytest.raises(EvalError, match="oversample = 0 must be an integer >= 1"):
        azimuth_grid(radar, oversample=0)


def test_normalise_power_excludes_leakage() -> None:
    power = np.ones((10, 3), np.float32)
    power[0, 1] = 1e9  # leakage
    power[6, 2] = 100.0
    out = normalise_power(power, 2)
    assert out.dtype == np.float32 and out.max() == 1.0 and out[6, 2] == 1.0
    assert np.all(out[:2] == 0.0) and np.all(out[2:6] == 0.0)
    assert np.all(normalise_power(np.zeros((4, 3)), 1) == 0.0)
    assert np.all(normalise_power(np.full((4, 3), 5.0), 1) == 0.0)
    # log scale: a 10x weaker target sits halfway between the floor and a 100x target
    power[3, 0] = 10.0
    assert normalise_power(power, 2)[3, 0] == pytest.approx(0.5, abs=1e-4)
    assert leakage_gates(RadarConfig()) == 4 and leakage_gates(RadarConfig(range_gate_m=0.5)) == 2


def test_sample_bev_is_bilinear_in_range_and_angle() -> None:
    radar = RadarConfig(x_m=1.2, y_m=-0.7, yaw_deg=5.0, n_range=120, range_gate_m=0.5)
    grid = GridSpec(res_m=1.0)
    angles = azimuth_grid(radar)
    sampler = bev_sampler(grid, radar, angles, radar.n_range)
    # A map linear in gate and angle index is reproduced exactly by bilinear lookup.
    gate, index = np.meshgrid(np.arange(120), np.arange(angles.size), indexing="ij")
    plane = (0.01 * gate + 0.3 * index).astype(np.float32)
    out = sample_bev(plane, sampler)
    range_m, azimuth_deg = cell_polar(grid, radar)
    expected_index = (np.radians(azimuth_deg) - angles[0]) / (angles[1] - angles[0])
    inside = sampler.inside
    assert inside.any() and not inside.all()
    np.testing.assert_allclose(
        out[inside], 0.01 * range_m[inside] / 0.5 + 0.3 * expected_index[inside], rtol=1e-5
    )
    assert np.all(out[~inside] == 0.0)
    half = radar.hfov_deg / 2 + 1e-6
    assert np.all(np.abs(azimuth_deg[inside]) <= half)
    assert np.all(range_m[inside] <= 119 * 0.5)
    beyond = (np.abs(azimuth_deg) < half - 1) & (range_m < 119 * 0.5 - 1)
    assert np.all(inside[beyond])
    with pytest.raises(EvalError, match="does not fit the sampler's"):
        sample_bev(plane[:10], sampler)
    with pytest.raises(EvalError, match="uniform"):
        bev_sampler(grid, radar, np.array([0.0, 0.1, 0.3]), 120)


@pytest.mark.parametrize(("x_m", "y_m", "yaw_deg"), [(1.2, 0.0, 0.0), (0.5, 4.0, 20.0)])
def test_bev_response_follows_the_radar_pose(x_m: float, y_m: float, yaw_deg: float) -> None:
    radar = dataclasses.replace(SMALL, x_m=x_m, y_m=y_m, yaw_deg=yaw_deg)
    grid = GridSpec(res_m=0.5, x_max_m=20.0, y_min_m=-12.0, y_max_m=12.0)
    azimuth_deg, range_m = 10.0, 12.0
    cube = point_target_cube(radar, azimuth_deg, range_m)
    angles = azimuth_grid(radar, oversample=8)
    power = range_azimuth_power(cube, steering_vectors(radar, angles), [0, 1])
    bev = sample_bev(
        normalise_power(power, leakage_gates(radar)),
        bev_sampler(grid, radar, angles, radar.n_range),
    )
    row, col = np.unravel_index(bev.argmax(), bev.shape)
    x = grid.x_min_m + (row + 0.5) * grid.res_m
    y = grid.y_min_m + (col + 0.5) * grid.res_m
    bearing = math.radians(yaw_deg + azimuth_deg)
    target = (x_m + range_m * math.cos(bearing), y_m + range_m * math.sin(bearing))
    assert math.hypot(x - target[0], y - target[1]) <= 1.5 * grid.res_m
