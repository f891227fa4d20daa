"""Changing ego speed, and simulations whose true radar is not the rig file's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rdbev_data.config import RadarConfig
from rdbev_data.sim import (
    MountError,
    RadarSimOptions,
    SceneOptions,
    SequenceSim,
    SpeedProfile,
    make_scene,
    parse_mount_error,
    true_radar,
    urban_profile,
)

from .small import LIGHT, SMALL_RIG


def test_speed_profile_distance_integrates_its_speed() -> None:
    profile = SpeedProfile((0.5, 2.0, 3.0, 5.5), (4.0, 10.0, 10.0, 0.0))
    t = np.linspace(-1.0, 8.0, 9001)
    speed = np.array([profile.speed(x) for x in t])
    numeric = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
    numeric -= np.interp(0.0, t, numeric)
    exact = np.array([profile.distance(x) for x in t])
    assert np.allclose(exact, numeric, atol=1e-4)
    assert profile.distance(0.0) == 0.0 and profile.speed(-3.0) == 4.0 and profile.speed(9) == 0.0
    early = profile.shifted(0.4)
    assert early.speed(1.6) == pytest.approx(profile.speed(2.0))
    assert early.distance(3.0) == pytest.approx(profile.distance(3.4) - profile.distance(0.4))


def test_speed_profile_is_checked() -> None:
    with pytest.raises(ValueError, match="must be increasing"):
        SpeedProfile((0.0, 0.0), (1.0, 2.0))
    with pytest.raises(ValueError, match="one per speed"):
        SpeedProfile((0.0, 1.0), (1.0,))
    with pytest.raises(ValueError, match="ego_motion"):
        SceneOptions(ego_motion="rally")
    with pytest.raises(ValueError, match="brake_mps2"):
        SceneOptions(brake_mps2=(0.0, 1.0))


@pytest.mark.parametrize("seed", range(12))
def test_urban_drives_change_speed_within_their_limits(seed: int) -> None:
    opts = SceneOptions()
    profile = urban_profile(np.random.default_rng(seed), 4.0, opts)
    v = np.asarray(profile.speeds_mps)
    t = np.asarray(profile.times_s)
    assert t[-1] >= 4.0 and np.all(v >= 0.0) and v.max() <= opts.cruise_speed_mps[1]
    assert np.all((v == 0.0) | (v >= opts.cruise_speed_mps[0]))
    accel = np.diff(v) / np.diff(t)
    assert np.all(accel <= opts.accel_mps2[1] + 1e-9)
    assert np.all(accel >= -opts.brake_mps2[1] - 1e-9)
    speeds = [profile.speed(x) for x in np.linspace(0.0, 4.0, 81)]
    assert max(speeds) - min(speeds) > 1.5  # a 4 s drive already sees its speed change


def test_default_scenes_drive_in_town_and_constant_ones_as_before() -> None:
    scene = make_scene(np.random.default_rng(3), 6.0, 1.9)
    assert scene.ego.profile is not None and scene.ego.speed_mps == 0.0
    pos0, _, vel0 = scene.ego.state(scene.road, 0.0)
    assert np.linalg.norm(vel0) == pytest.approx(scene.ego.speed(0.0))
    snap = scene.snapshot(2.0)
    assert np.linalg.norm(snap.ego_velocity) == pytest.approx(scene.ego.speed(2.0), rel=1e-6)
    assert snap.ego_yaw_rate == pytest.approx(scene.ego.speed(2.0) * scene.road.curvature_per_m)
    lead = [o for o in scene.objects if o.motion.profile is not None]
    for obj in lead:  # it drives like the ego, a little earlier, and never runs into it
        gaps = [
            obj.motion.s0 + obj.motion.profile.distance(t) - scene.ego.profile.distance(t)
            for t in np.linspace(0.0, 6.0, 61)
        ]
        assert min(gaps) > 5.0
    constant = make_scene(np.random.default_rng(3), 6.0, 1.9, SceneOptions(ego_motion="constant"))
    assert constant.ego.profile is None and 2.0 <= constant.ego.speed_mps <= 7.0


def test_parse_mount_error() -> None:
    assert parse_mount_error("yaw_deg=2, y_m=0.3") == MountError(2.0, 0.0, 0.3)
    assert parse_mount_error("x_m=-0.5,") == MountError(x_m=-0.5)  # errors: test_sim_cli.py


def test_true_radar_moves_turns_and_mirrors() -> None:
    nominal = RadarConfig()
    moved = true_radar(nominal, MountError(1.5, 0.1, -0.2), mirror_rx=True)
    assert moved.yaw_deg == 1.5 and moved.x_m == pytest.approx(nominal.x_m + 0.1)
    assert moved.y_m == pytest.approx(-0.2)
    assert moved.rx_positions_m == tuple(reversed(nominal.rx_positions_m))
    assert true_radar(nominal, MountError(), mirror_rx=False) == nominal


def test_sequence_logs_the_true_radar_and_clock() -> None:
    quiet = dataclasses.replace(LIGHT, radar=RadarSimOptions(noise_rms_counts=0.0))
    base = SequenceSim(0, seconds=0.2, seed=4, rig=SMALL_RIG, options=quiet)
    wrong = SequenceSim(
        0,
        seconds=0.2,
        seed=4,
        rig=SMALL_RIG,
        options=dataclasses.replace(
            quiet, mount_error=MountError(yaw_deg=3.0), clock_offset_s=0.06, mirror_rx=True
        ),
    )
    assert wrong.rig == base.rig  # the rig stays the nominal one
    assert wrong.radar.config.yaw_deg == 3.0 and base.radar.config.yaw_deg == 0.0
    assert wrong.radar_time_ns(1) - base.radar_time_ns(1) == 60_000_000
    assert wrong.lidar_time_ns(1) == base.lidar_time_ns(1)
    assert wrong.time_offset_s == pytest.approx(0.06) and base.time_offset_s == 0.0
    mirrored = SequenceSim(
        0,
        seconds=0.2,
        seed=4,
        rig=SMALL_RIG,
        options=dataclasses.replace(quiet, mirror_rx=True),
    )
    cube, flipped = base.radar_frame(1).frame.cube, mirrored.radar_frame(1).frame.cube
    assert np.abs(cube).max() > 100
    assert np.array_equal(flipped, cube[:, ::-1])  # the rx channels come reversed
    turned = wrong.radar.mount.rotation[:2, 0]
    assert math.degrees(math.atan2(turned[1], turned[0])) == pytest.approx(3.0)
