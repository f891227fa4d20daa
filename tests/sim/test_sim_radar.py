"""Radar physics of the simulator on controlled point scatterers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rdbev_data.config import RadarConfig
from rdbev_data.errors import SimError
from rdbev_data.sim import RadarModel, RadarSimOptions

CFG = RadarConfig()


@pytest.fixture(scope="module")
def model() -> RadarModel:
    return RadarModel(CFG)


def _complex(cube: np.ndarray) -> np.ndarray:
    return cube[..., 0].astype(np.float64) + 1j * cube[..., 1]


def _one(
    model: RadarModel,
    az_deg: float,
    range_m: float = 20.0,
    v_mps: float = 2.0,
    rcs: float = 10.0,
    seed: int = 0,
) -> np.ndarray:
    a = math.radians(az_deg)
    pos = range_m * np.array([[math.cos(a), math.sin(a), 0.0]])
    scat = model.point_scatterers(pos, np.array([rcs]), np.array([v_mps]))
    cube, stats = model.synthesize(scat, np.random.default_rng(seed), leakage=False)
    assert stats.clipped_values == 0
    return _complex(cube)


def _peak(z: np.ndarray) -> tuple[int, int]:
    power = (np.abs(z) ** 2).sum(axis=(0, 1))
    r, d = np.unravel_index(int(power.argmax()), power.shape)
    return int(r), int(d)


@pytest.mark.parametrize("az_deg", [-20.0, 0.0, 15.0])
def test_delay_and_sum_beamformer_finds_the_azimuth(model: RadarModel, az_deg: float) -> None:
    z = _one(model, az_deg)
    r, d = _peak(z)
    snapshot = z[0, :, r, d]  # chirp A, the 8 rx at the peak cell
    grid_deg = np.linspace(-60, 60, 2401)
    steer = model.steering(np.sin(np.radians(grid_deg)))  # (rx, angles)
    response = np.abs(steer.conj().T @ snapshot)
    assert abs(grid_deg[response.argmax()] - az_deg) < 2.0


@pytest.mark.parametrize("az_deg", [-20.0, -3.0, 0.0, 9.0, 15.0])
def test_chirp_b_is_chirp_a_times_the_tx_array_factor(model: RadarModel, az_deg: float) -> None:
    z = _one(model, az_deg, v_mps=0.0)
    r, d = _peak(z[:1])
    u = np.array([math.sin(math.radians(az_deg))])
    af = model.array_factor(1, u)[0]
    ratio = z[1, :, r, d] / z[0, :, r, d]
    assert np.abs(ratio).mean() == pytest.approx(abs(af), rel=0.05, abs=0.05)
    # With the scatterer at rest the chirp delay adds no phase: the ratio is AF itself.
    assert np.abs(ratio.mean() - af) < 0.1 * max(abs(af), 1.0)


def test_chirp_b_phase_carries_the_doppler_of_its_delay(model: RadarModel) -> None:
    v = 3.0
    z = _one(model, 0.0, v_mps=v)
    r, d = _peak(z)
    expected = 6.0 * np.exp(-4j * np.pi * v * model.chirp_delay_s[1] / model.wavelength_m)
    ratio = (z[1, :, r, d] / z[0, :, r, d]).mean()
    assert abs(ratio - expected) < 0.3


@pytest.mark.parametrize(
    ("range_m", "v_mps"), [(7.5, -5.0), (20.0, 0.6), (41.3, 3.35), (60.0, -7.0)]
)
def test_range_and_doppler_peaks_at_the_expected_bins(
    model: RadarModel, range_m: float, v_mps: float
) -> None:
    z = _one(model, 5.0, range_m=range_m, v_mps=v_mps, rcs=30.0)
    assert _peak(z) == (model.range_bin(range_m), model.doppler_bin(v_mps))


def test_doppler_convention_and_aliasing(model: RadarModel) -> None:
    assert model.doppler_bin(0.0) == 0
    assert model.doppler_bin(-0.12) == 1  # approaching: low positive bins
    assert model.doppler_bin(0.12) == CFG.n_doppler - 1  # receding: the top bins
    span = CFG.n_doppler * CFG.doppler_bin_mps
    assert model.doppler_bin(-1.2 - span) == model.doppler_bin(-1.2)  # aliases wrap


def test_amplitude_falls_as_range_squared(model: RadarModel) -> None:
    gate = CFG.range_gate_m
    near = np.abs(_one(model, 0.0, range_m=30 * gate, v_mps=0.0)).max()
    far = np.abs(_one(model, 0.0, range_m=60 * gate, v_mps=0.0)).max()
    assert near / far == pytest.approx(4.0, rel=0.03)


def test_antenna_pattern_falls_off_outside_the_hfov(model: RadarModel) -> None:
    half = CFG.hfov_deg / 2
    on = np.abs(_one(model, 0.0, v_mps=0.0)[0]).max()
    edge = np.abs(_one(model, half, v_mps=0.0)[0]).max()
    outside = np.abs(_one(model, 2 * half, v_mps=0.0, rcs=1e4)[0]).max() / math.sqrt(1e3)
    loss_db = RadarSimOptions().edge_loss_db
    assert edge / on == pytest.approx(10 ** (-loss_db / 20), rel=0.05)
    # quadratic in dB: twice the half-HFOV loses four times as much
    assert outside / on == pytest.approx(10 ** (-4 * loss_db / 20), rel=0.1)
    behind = model.pattern(np.array([[-1.0, 0.0, 0.0]]))
    assert behind[0] == 0.0


def test_noise_floor_and_int16_rounding(model: RadarModel) -> None:
    empty = model.point_scatterers(np.zeros((0, 3)), np.zeros(0))
    cube, stats = model.synthesize(empty, np.random.default_rng(3), leakage=False)
    assert cube.dtype == np.int16 and cube.shape == CFG.cube_shape
    values = cube.astype(np.float64)
    assert abs(values.mean()) < 0.02
    # rounding adds 1/12 of a count squared to the variance
    assert values.std() == pytest.approx(
        math.sqrt(RadarSimOptions().noise_rms_counts ** 2 + 1 / 12), rel=0.02
    )
    assert stats.clipped_values == 0 and stats.n_scatterers == 0


def test_leakage_sits_in_the_first_gates_at_zero_doppler(model: RadarModel) -> None:
    empty = model.point_scatterers(np.zeros((0, 3)), np.zeros(0))
    cube, _ = model.synthesize(empty, np.random.default_rng(0), leakage=True)
    r, d = _peak(_complex(cube))
    assert r <= 1 and d == 0


def test_strong_near_targets_clip_and_are_counted(model: RadarModel) -> None:
    scat = model.point_scatterers(np.array([[1.5, 0.0, 0.0]]), np.array([1e4]))
    cube, stats = model.synthesize(scat, np.random.default_rng(0))
    assert stats.clipped_values > 0
    assert stats.max_abs_count == 32767
    assert np.abs(cube.astype(np.int32)).max() == 32767


def test_same_generator_same_cube(model: RadarModel) -> None:
    a = _one(model, 10.0, seed=5)
    b = _one(model, 10.0, seed=5)
    c = _one(model, 10.0, seed=6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_sidelobes_are_cut_below_the_noise(model: RadarModel) -> None:
    """Truncated responses differ from the full (dense) sum by well under the noise."""
    from rdbev_data.sim._kernels import hann_response

    quiet = RadarModel(CFG, dataclasses.replace(RadarSimOptions(), noise_rms_counts=2.0))
    rng = np.random.default_rng(1)
    n = 60
    pos = np.stack([rng.uniform(3, 60, n), rng.uniform(-30, 30, n), rng.uniform(-1, 1, n)], 1)
    scat = quiet.point_scatterers(pos, 10 ** rng.uniform(-2, 1.5, n), rng.uniform(-8, 8, n))
    cube, _ = quiet.synthesize(scat, rng, leakage=False)
    noise_free = dataclasses.replace(quiet.options, noise_rms_counts=0.0)
    cube0, _ = RadarModel(CFG, noise_free).synthesize(scat, rng, leakage=False)
    w = quiet.weights(scat).reshape(CFG.n_chirps * CFG.n_rx, -1)
    os_ = quiet.options.oversample
    x = np.rint(scat.range_m / CFG.range_gate_m * os_) / os_
    y = np.rint(-scat.radial_velocity_mps / CFG.doppler_bin_mps * os_) / os_
    k_range = hann_response(x[None, :] - np.arange(CFG.n_range)[:, None], quiet.n_range_samples)
    k_doppler = hann_response(y[None, :] - np.arange(CFG.n_doppler)[:, None], CFG.n_doppler)
    dense = np.stack([(k_range * wk[None, :]) @ k_doppler.T for wk in w])
    # noise_free was cut with the noise-based tolerance of 1e-3 counts: compare both
    err_cut = np.abs(_complex(cube0).reshape(dense.shape) - dense).max()
    assert err_cut < 1.0  # int16 rounding only
    assert np.abs(_complex(cube).reshape(dense.shape) - dense).std() < 3.0


def test_options_are_checked() -> None:
    with pytest.raises(SimError, match="amplitude_1m2_10m"):
        RadarSimOptions(amplitude_1m2_10m=0.0)
    with pytest.raises(SimError, match="noise_rms_counts"):
        RadarSimOptions(noise_rms_counts=-1.0)
    with pytest.raises(SimError, match="sidelobe_tolerance"):
        RadarSimOptions(sidelobe_tolerance=0.0)
    with pytest.raises(SimError, match="oversample"):
        RadarSimOptions(oversample=0)
    with pytest.raises(SimError, match="n_doppler"):
        RadarModel(RadarConfig(n_doppler=1))
