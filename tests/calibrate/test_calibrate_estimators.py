"""Each estimator of ``rdbev calibrate`` on data whose answer is known."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from rdbev_data.calibrate import (
    DopplerSpeed,
    MountSamples,
    RadarMaps,
    ScanRegistration,
    SpeedSeries,
    fit_mount,
    fit_time_offset,
)
from rdbev_data.calibrate._kernels import pose_agreement
from rdbev_data.calibrate._mount import _to_radar_instant, mirror_test, moving_frames
from rdbev_data.config import RadarConfig
from rdbev_data.sim import (
    LidarSimOptions,
    RadarModel,
    RadarSimOptions,
    SceneOptions,
    SequenceSim,
    SimOptions,
    urban_profile,
)

from .reference import pose_agreement_reference

RADAR = RadarConfig()


# -- time offset ----------------------------------------------------------------------


def _series(seed: int, lag_s: float, seconds: float = 10.0) -> SpeedSeries:
    """Speeds of an urban drive as the two sensors report them: the radar's lag and
    carry a 1 % scale error and noise, the LiDAR's are interval means at midpoints."""
    rng = np.random.default_rng(seed)
    profile = urban_profile(rng, seconds, SceneOptions())
    radar_t = 0.013 + np.arange(0.0, seconds - 0.1, 0.1)
    radar_v = np.array([0.99 * profile.speed(t - lag_s) for t in radar_t])
    radar_v += rng.normal(0, 0.03, radar_t.size)
    scans = np.arange(0.0, seconds, 0.1)
    lidar_t = 0.5 * (scans[1:] + scans[:-1])
    lidar_v = np.array(
        [
            (profile.distance(b) - profile.distance(a)) / 0.1
            for a, b in zip(scans[:-1], scans[1:], strict=True)
        ]
    )
    lidar_v += rng.normal(0, 0.015, lidar_t.size)
    return SpeedSeries(radar_t, radar_v, lidar_t, lidar_v)


@pytest.mark.parametrize(("seed", "lag_ms"), [(1, 60.0), (3, -35.0), (6, 110.0)])
def test_time_offset_found_from_speed_changes(seed: int, lag_ms: float) -> None:
    fit = fit_time_offset([_series(seed, lag_ms / 1e3)])
    assert fit.offset_s is not None and fit.uncertainty_s is not None, fit.reason
    assert abs(fit.offset_s * 1e3 - lag_ms) < 6.0
    assert abs(fit.offset_s * 1e3 - lag_ms) < 4 * fit.uncertainty_s * 1e3 + 1.0
    assert 0.97 < fit.scale < 1.01


def test_time_offset_pools_sequences() -> None:
    one = fit_time_offset([_series(1, 0.05)])
    both = fit_time_offset([_series(1, 0.05), _series(3, 0.05)])
    assert both.samples > one.samples
    assert both.uncertainty_s is not None and one.uncertainty_s is not None
    assert both.uncertainty_s < one.uncertainty_s


def test_time_offset_needs_the_speed_to_change() -> None:
    t = np.arange(0.0, 8.0, 0.1)
    steady = SpeedSeries(t, np.full(t.size, 8.0), t + 0.05, np.full(t.size, 8.0))
    fit = fit_time_offset([steady])
    assert fit.offset_s is None and "speed hardly changes" in fit.reason
    short = _series(1, 0.0, seconds=1.0)
    assert "too few" in fit_time_offset([short]).reason
    far = fit_time_offset([_series(1, 0.6)], max_lag_s=0.3)
    assert far.offset_s is None and "edge" in far.reason


# -- radar speed and heading ----------------------------------------------------------


def _clutter_cube(
    model: RadarModel, rng: np.random.Generator, speed: float, travel_rad: float
) -> np.ndarray:
    """A cube of static point scatterers all over the field of view, seen by a radar
    moving at ``speed`` towards ``travel_rad`` (its own frame)."""
    n = 400
    azimuth = rng.uniform(-0.6, 0.6, n)
    rng_m = rng.uniform(3.0, 50.0, n)
    pos = np.stack([rng_m * np.cos(azimuth), rng_m * np.sin(azimuth), np.zeros(n)], 1)
    radial = -speed * np.cos(azimuth - travel_rad)
    scat = model.point_scatterers(pos, rng.uniform(0.5, 5.0, n), radial)
    cube, _ = model.synthesize(scat, rng)
    return cube


@pytest.fixture(scope="module")
def clutter() -> tuple[np.ndarray, np.ndarray]:
    """Spectra of 12 clutter frames of a radar turned 3 deg left of its travel, and
    their speeds (4 - 12 m/s, some beyond the unambiguous 7.7 m/s)."""
    model = RadarModel(RADAR, RadarSimOptions(noise_rms_counts=2.0))
    doppler = DopplerSpeed(RADAR)
    rng = np.random.default_rng(5)
    speeds = np.linspace(4.0, 12.0, 12)
    spectra = np.stack(
        [doppler.spectrum(_clutter_cube(model, rng, v, math.radians(-3.0))) for v in speeds]
    )
    return spectra, speeds


def test_radar_speed_from_static_clutter(clutter: tuple[np.ndarray, np.ndarray]) -> None:
    spectra, speeds = clutter
    doppler = DopplerSpeed(RADAR)
    found = np.array([doppler.best_speed(s, v + 1.0) for s, v in zip(spectra, speeds, strict=True)])
    assert np.abs(found / speeds - 1).max() < 0.02  # folded speeds included


# -- LiDAR odometry -------------------------------------------------------------------


@pytest.mark.slow
def test_lidar_speed_and_yaw_rate_from_registration() -> None:
    options = SimOptions(lidar=LidarSimOptions(azimuth_decimation=3))
    sim = SequenceSim(0, seconds=1.0, seed=10, options=options)  # 7 m/s on a curve
    registration = ScanRegistration()
    for j in range(6):
        scan = sim.lidar_scan(j).scan
        registration.add(scan.points(), scan.stamp_ns)
    motion = registration.motion()
    assert len(motion) == 5
    t = (motion.time_ns - sim.start_ns) * 1e-9
    truth = np.array([sim.scene.ego.speed(x) for x in t])
    assert truth.max() > 1.0
    assert np.abs(motion.speed_mps - truth).max() < 0.08
    rate = np.array([sim.scene.ego.speed(x) * sim.scene.road.curvature_per_m for x in t])
    assert np.abs(motion.yaw_rate_rps - rate).max() < 0.01
    # speed_at is np.interp over the intervals, to the bit, held beyond both ends.
    times = motion.time_ns.astype(np.float64)
    queries = [
        int(motion.time_ns[0]) - 10**8,
        *motion.time_ns.tolist(),
        int(motion.time_ns[-1]) + 1,
    ]
    queries += [
        int(a + (b - a) * 0.37)
        for a, b in zip(motion.time_ns[:-1], motion.time_ns[1:], strict=True)
    ]
    for q in queries:
        assert registration.speed_at(q) == np.interp(float(q), times, motion.speed_mps)
    assert registration.covers(int(motion.time_ns[-1]))
    assert not registration.covers(int(motion.time_ns[-1]) + 1)
    assert ScanRegistration().speed_at(0) is None and not ScanRegistration().covers(0)


@pytest.mark.slow
def test_the_radar_picks_the_start_where_the_street_looks_alike() -> None:
    """A drive that starts at 7.9 m/s along walls and parked cars: the scans also match
    well unshifted, and the tightest match is that wrong one; the radar's Doppler,
    which has no such blind direction, picks the right start."""
    options = SimOptions(lidar=LidarSimOptions(azimuth_decimation=3))
    sim = SequenceSim(0, seconds=1.0, seed=9, options=options)
    doppler = DopplerSpeed(sim.rig.radar)
    truth = sim.scene.ego.speed(0.05)
    assert truth > 7.0
    alone, judged = ScanRegistration(), ScanRegistration()
    for j in range(3):
        scan = sim.lidar_scan(j).scan
        k = int(np.argmin([abs(sim.radar_time_ns(i) - scan.stamp_ns) for i in range(sim.n_radar)]))
        spectrum = doppler.spectrum(sim.radar_frame(k).frame.cube)
        alone.add(scan.points(), scan.stamp_ns)
        judged.add(scan.points(), scan.stamp_ns, functools.partial(doppler.speed_score, spectrum))
    assert np.abs(alone.motion().speed_mps).max() < 1.0  # the blind start, as it was
    assert np.abs(judged.motion().speed_mps - truth).max() < 0.2


# -- mount ----------------------------------------------------------------------------


def test_agreement_kernel_matches_numpy() -> None:
    rng = np.random.default_rng(0)
    maps = rng.normal(size=(3, 40, 17)).astype(np.float32)
    xy = rng.uniform([-5, -20], [20, 20], (500, 2))
    frame = rng.integers(0, 3, 500)
    weight = rng.normal(size=500)
    args = (maps, 0.05, 1.1, -0.2, 0.33, -0.5, 1.0 / 16)
    got = pose_agreement(xy, frame, weight, *args)
    want = pose_agreement_reference(xy, frame, weight, *args)
    assert got == pytest.approx(want, rel=1e-5, abs=1e-6)


_SPEED = 8.0


def _echo_cube(
    sines: list[float], gates: list[int], radial: list[float] | None = None
) -> np.ndarray:
    """A cube of point echoes (10 m^2) at direction sines ``sines`` and range gates
    ``gates``, static for a radar moving at :data:`_SPEED` along its boresight unless
    ``radial`` gives their range rates."""
    model = RadarModel(RADAR, RadarSimOptions(noise_rms_counts=2.0))
    u = np.asarray(sines)
    r = np.asarray(gates) * RADAR.range_gate_m
    pos = np.stack([r * np.sqrt(1 - u**2), r * u, np.zeros(u.size)], 1)
    rate = -_SPEED * np.sqrt(1 - u**2) if radial is None else np.asarray(radial)
    cube, _ = model.synthesize(
        model.point_scatterers(pos, np.full(u.size, 10.0), rate), np.random.default_rng(3)
    )
    return cube


def _peak_sine(grid: RadarMaps, row: np.ndarray, near: float) -> tuple[float, float]:
    """(sine, dB) of the map row's peak within 0.1 of ``near`` (parabolic between sines)."""
    window = np.flatnonzero(np.abs(grid.sines - near) <= 0.1)
    k = int(window[np.argmax(row[window])])
    a, b, c = row[k - 1], row[k], row[k + 1]
    shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c < 0 else 0.0
    return float(grid.sines[k] + shift * grid.du), float(b)


def _top_db(row: np.ndarray) -> float:
    """The highest level (dB above the gate's median) of a map row."""
    return float(row.max())


def test_each_echo_is_placed_at_its_own_direction() -> None:
    grid = RadarMaps(RADAR, 0)
    sines, gates = [-0.4, -0.21, 0.05, 0.17, 0.33], [30, 55, 80, 105, 130]
    plain, mirrored = grid.maps(_echo_cube(sines, gates), _SPEED)
    for u, gate in zip(sines, gates, strict=True):
        found, level = _peak_sine(grid, plain[gate], u)
        # The 8-rx beam is 0.25 wide in sine; one echo's direction is far finer.
        assert found == pytest.approx(u, abs=0.004) and level > 10.0
        assert _peak_sine(grid, mirrored[gate], -u)[0] == pytest.approx(-u, abs=0.004)


def test_cells_of_several_echoes_and_moving_echoes_are_left_out() -> None:
    grid = RadarMaps(RADAR, 0)
    # Two echoes in one range-Doppler cell (either side of the travel): their shared
    # beam peak holds neither's direction, so the cell is not placed.
    pair, _ = grid.maps(_echo_cube([-0.15, 0.15], [60, 60]), _SPEED)
    assert _top_db(pair[60]) < 3.0
    # A receding car is off the static world's Doppler band: placed only when the
    # radar's speed is not known.
    cube = _echo_cube([0.1], [70], radial=[5.0])
    assert _top_db(grid.maps(cube, _SPEED)[0][70]) < 3.0
    assert _peak_sine(grid, grid.maps(cube, None)[0][70], 0.1)[0] == pytest.approx(0.1, abs=0.004)


def _render(grid: RadarMaps, targets: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """float32 (R, K) map of point targets (LiDAR frame) blurred over a main lobe, seen
    from ``pose`` (yaw deg, x, y)."""
    yaw = math.radians(pose[0])
    dx, dy = targets[:, 0] - pose[1], targets[:, 1] - pose[2]
    forward = math.cos(yaw) * dx + math.sin(yaw) * dy
    left = -math.sin(yaw) * dx + math.cos(yaw) * dy
    r = np.hypot(forward, left)
    gates = np.arange(RADAR.n_range) * RADAR.range_gate_m
    power = np.zeros((RADAR.n_range, grid.sines.size))
    for rt, ut in zip(r, left / r, strict=True):
        power += np.outer(
            np.exp(-0.5 * ((gates - rt) / 0.3) ** 2), np.exp(-0.5 * ((grid.sines - ut) / 0.1) ** 2)
        )
    db = 10 * np.log10(power + 1e-3)
    return (db - np.median(db, axis=1, keepdims=True)).astype(np.float32)


def _synthetic_samples(mirror: bool) -> tuple[MountSamples, RadarMaps]:
    """12 frames of 40 point targets each, the radar at yaw 2 deg, x 1.35, y 0.25."""
    grid = RadarMaps(RADAR, 0)
    rng = np.random.default_rng(2)
    cells, cell_frame, maps, flipped = [], [], [], []
    for f in range(12):
        r = rng.uniform(4.0, 45.0, 40)
        a = rng.uniform(-0.4, 0.4, 40)
        targets = np.stack([r * np.cos(a) + 1.2, r * np.sin(a)], 1)
        m = _render(grid, targets, (2.0, 1.35, 0.25))
        maps.append(m[:, ::-1] if mirror else m)
        flipped.append(m if mirror else m[:, ::-1])
        cells.append(targets)
        cell_frame.append(np.full(40, f))
    zeros = np.zeros(12)
    samples = MountSamples(
        np.concatenate(cells),
        np.concatenate(cell_frame),
        np.stack(maps),
        np.stack(flipped),
        zeros,
        zeros,
        zeros,
        zeros,
        np.ones(12, bool),
        np.arange(12) // 3,
    )
    return samples, grid


@pytest.mark.parametrize("mirror", [False, True])
def test_mount_found_where_power_meets_occupancy(mirror: bool) -> None:
    samples, grid = _synthetic_samples(mirror)
    mirrored, start = mirror_test(samples, RADAR, grid, 0.0)
    assert mirrored is mirror
    fit = fit_mount(samples, RADAR, grid, 0.0, mirrored, start)
    assert fit.yaw_deg is not None, fit.reason
    # Yaw and y trade against each other (both move far targets sideways): the free
    # search finds them within its own spread, the held yaw pins y down.
    assert abs(fit.yaw_deg - 2.0) < min(3 * fit.yaw_uncertainty_deg, 0.3)
    assert abs(fit.y_m - 0.25) < min(3 * fit.y_uncertainty_m, 0.1)
    assert fit.x_m == pytest.approx(1.35, abs=0.02)
    assert fit.agreement_db > fit.rig_agreement_db


def test_mount_needs_structure_at_several_azimuths() -> None:
    samples, grid = _synthetic_samples(False)
    left = np.flatnonzero(samples.cells_xy[:, 1] > 2.0)
    narrow = MountSamples(
        samples.cells_xy[left],
        samples.cell_frame[left],
        *(getattr(samples, name) for name in MountSamples._PER_FRAME),
    )
    fit = fit_mount(narrow, RADAR, grid, 0.0, False, (0.0, 1.2, 0.0))
    assert fit.yaw_deg is None and "too few" in fit.reason
    few = fit_mount(samples.subset(np.arange(5)), RADAR, grid, 0.0, False, (0.0, 1.2, 0.0))
    assert few.yaw_deg is None and "too few labelled frames" in few.reason


def test_only_moving_frames_when_enough_moved() -> None:
    samples, _ = _synthetic_samples(False)
    moving = np.arange(12) >= 1
    mixed = MountSamples(
        samples.cells_xy,
        samples.cell_frame,
        *(
            moving if name == "moving" else getattr(samples, name)
            for name in MountSamples._PER_FRAME
        ),
    )
    moved = moving_frames(mixed)
    assert moved.n_frames == 11 and moved.cell_frame.min() == 0
    assert np.array_equal(moved.cells_xy, samples.cells_xy[samples.cell_frame >= 1])
    few = MountSamples(
        samples.cells_xy,
        samples.cell_frame,
        *(
            np.arange(12) >= 8 if name == "moving" else getattr(samples, name)
            for name in MountSamples._PER_FRAME
        ),
    )
    assert moving_frames(few).n_frames == 12  # too few moved: every frame


def test_cells_move_with_the_ego_to_the_radar_instant() -> None:
    samples, _ = _synthetic_samples(False)
    per_frame = {name: getattr(samples, name) for name in MountSamples._PER_FRAME}
    per_frame.update(
        dt_s=np.full(12, -0.06),  # the radar stamped 60 ms before the LiDAR
        speed_mps=np.full(12, 10.0),
        yaw_rate_rps=np.full(12, 0.2),
    )
    moving = MountSamples(samples.cells_xy, samples.cell_frame, **per_frame)
    xy = np.array([[20.0, 0.0]])
    # 80 ms before the LiDAR's instant (20 ms offset left) the ego was 0.8 m back and
    # turned 0.016 rad right of where it ends up, so the point was farther and to the left.
    out = _to_radar_instant(moving, xy, np.zeros(1, np.int64), 0.02)
    assert out[0, 0] == pytest.approx(20.8, abs=0.01)
    assert out[0, 1] == pytest.approx(20.8 * math.sin(0.016), abs=0.005)
