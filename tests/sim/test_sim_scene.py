"""Scenes, motion, occlusion and Doppler of scene scatterers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rdbev_data.config import RadarConfig
from rdbev_data.errors import SimError
from rdbev_data.sim import (
    Motion,
    RadarModel,
    Road,
    SceneOptions,
    SurfaceClass,
    build_scene,
    make_scene,
    vehicle,
    wall,
)
from rdbev_data.sim._radar_scene import SceneScatterers

MODEL = RadarModel(RadarConfig())


def _car(rng: np.random.Generator):
    return vehicle(rng, 4.5, 1.8, 1.5)


def test_same_seed_same_scene_other_seed_other_scene() -> None:
    a = make_scene(np.random.default_rng(7), 5.0, 1.9)
    b = make_scene(np.random.default_rng(7), 5.0, 1.9)
    c = make_scene(np.random.default_rng(8), 5.0, 1.9)
    assert len(a.objects) == len(b.objects)
    for oa, ob in zip(a.objects, b.objects, strict=True):
        assert np.array_equal(oa.shape.mesh.vertices, ob.shape.mesh.vertices)
        assert oa.motion == ob.motion
    assert [o.motion for o in a.objects] != [o.motion for o in c.objects]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_objects_sit_where_the_radar_looks(seed: int) -> None:
    scene = make_scene(np.random.default_rng(seed), 10.0, 1.9)
    kinds = {o.shape.kind for o in scene.objects}
    assert {SurfaceClass.VEHICLE, SurfaceClass.STRUCTURE, SurfaceClass.POLE} <= kinds
    ahead = scene.ego.distance(10.0) + 60.0
    inside = [
        0.0 <= o.motion.s0 <= ahead + 30.0 and abs(o.motion.lateral) <= 38.0 for o in scene.objects
    ]
    assert np.mean(inside) > 0.8
    assert any(o.moving and o.shape.kind == SurfaceClass.VEHICLE for o in scene.objects)


def test_scene_options_are_checked() -> None:
    with pytest.raises(ValueError, match="ego_speed_mps"):
        SceneOptions(ego_speed_mps=(5.0, 1.0))


def test_road_and_motion() -> None:
    road = Road(1 / 100)
    xy = road.to_world(np.array([0.0, 50 * math.pi]), np.array([0.0, 0.0]))
    assert np.allclose(xy[1], [100.0, 100.0], atol=1e-9)  # a quarter circle of radius 100
    m = Motion(10.0, 3.5, -5.0)
    pos, yaw, vel = m.state(Road(), 2.0)
    assert np.allclose(pos, [0.0, 3.5]) and yaw == pytest.approx(math.pi)
    assert np.allclose(vel, [-5.0, 0.0])


def test_ego_follows_the_terrain_at_lidar_height() -> None:
    scene = make_scene(np.random.default_rng(4), 5.0, 1.9)
    for t in (0.0, 2.5):
        pose = scene.lidar_pose(t)
        x, y, z = pose.translation
        ground = float(scene.terrain.height(np.array(x), np.array(y)))
        assert z - ground == pytest.approx(1.9, abs=0.01)
        assert np.allclose(pose.rotation.T @ pose.rotation, np.eye(3), atol=1e-12)


def test_cast_with_moving_subset_equals_full_cast() -> None:
    rng = np.random.default_rng(0)
    scene = build_scene(
        rng, [(_car(rng), Motion(20.0, 0.0, 6.0), 0.0), (_car(rng), Motion(30.0, 3.5, -6.0), 0.0)]
    )
    snap = scene.snapshot(0.4)
    from rdbev_data.config import LidarConfig
    from rdbev_data.sim import LidarModel

    model = LidarModel(LidarConfig())
    rays = model._world_rays(snap.lidar_pose)
    subset = model._moving_rays(snap)
    assert 0 < len(subset) < len(rays) // 5
    full, part = snap.cast(rays.copy()), snap.cast(rays.copy(), subset)
    assert np.array_equal(full.t_hit, part.t_hit) and np.array_equal(full.owner, part.owner)
    assert (full.owner >= 0).sum() > 0


def _scatterers(scene, t: float = 0.0):
    return SceneScatterers(scene, MODEL).scatterers(scene.snapshot(t))


def test_moving_vehicle_shows_its_doppler() -> None:
    rng = np.random.default_rng(1)
    v = -8.0  # driving towards the (parked) ego in its lane
    scene = build_scene(rng, [(_car(rng), Motion(25.0, 0.0, v), 0.0)], ego_speed_mps=0.0)
    scat = _scatterers(scene)
    car = scat.owner == 0
    assert car.sum() > 10
    assert np.allclose(scat.radial_velocity_mps[car], v, atol=0.5)
    assert np.allclose(scat.radial_velocity_mps[scat.owner == -1], 0.0)
    cube, _ = MODEL.synthesize(scat, np.random.default_rng(0))
    z = cube[..., 0].astype(float) + 1j * cube[..., 1]
    power = (np.abs(z) ** 2).sum(axis=(0, 1))
    gates = sorted({MODEL.range_bin(r) for r in scat.range_m[car]})
    profile = power[gates].sum(0)
    assert abs(int(profile.argmax()) - MODEL.doppler_bin(v)) <= 1
    assert profile.argmax() != 0


def test_ego_motion_gives_static_objects_their_doppler() -> None:
    rng = np.random.default_rng(2)
    speed = 5.0
    scene = build_scene(rng, [(_car(rng), Motion(20.0, -3.0, 0.0), 0.0)], ego_speed_mps=speed)
    scat = _scatterers(scene)
    car = scat.owner == 0
    cos_az = scat.direction[car, 0]  # the ego drives along the radar boresight
    assert np.allclose(scat.radial_velocity_mps[car], -speed * cos_az, atol=0.05)


def test_occlusion_is_physical() -> None:
    rng = np.random.default_rng(3)
    car = (_car(rng), Motion(30.0, 0.0, 0.0), 0.0)
    shield = (wall(6.0, 3.0), Motion(15.0, 0.0, 0.0, math.pi / 2), 0.0)
    seen = _scatterers(build_scene(np.random.default_rng(3), [car]))
    hidden = _scatterers(build_scene(np.random.default_rng(3), [car, shield]))
    assert (seen.owner == 0).sum() > 10
    assert (hidden.owner == 0).sum() == 0
    assert (hidden.owner == 1).sum() > 10
    # the ground behind the wall is hidden too
    behind = (
        (hidden.owner == -1) & (hidden.range_m > 16.0) & (np.abs(hidden.direction[:, 1]) < 0.05)
    )
    assert behind.sum() == 0


def test_sequence_checks_its_arguments() -> None:
    from rdbev_data.sim import SequenceSim

    with pytest.raises(SimError, match="seconds"):
        SequenceSim(0, seconds=0.0, seed=0)
    with pytest.raises(SimError, match="sequence index"):
        SequenceSim(-1, seconds=1.0, seed=0)
    sim = SequenceSim(0, seconds=0.2, seed=0)
    with pytest.raises(SimError, match="radar frame 99"):
        sim.radar_frame(99)
    with pytest.raises(SimError, match="LiDAR scan 99"):
        sim.lidar_scan(99)
    with pytest.raises(SimError, match="LiDAR scan -1"):
        sim.truth(-1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_scenes_do_not_clip_and_sit_on_the_noise_floor(seed: int) -> None:
    from rdbev_data.sim import SequenceSim

    sim = SequenceSim(0, seconds=10.0, seed=seed)
    for k in (0, sim.n_radar // 2, sim.n_radar - 1):
        event = sim.radar_frame(k)
        assert event.stats.clipped_values == 0
        assert 100 < event.stats.max_abs_count < 32767  # targets well above the noise
        values = event.frame.cube.astype(np.float64)
        # most cells hold thermal noise only (rms 2 counts: 98 % within 4.5, 55 % within 1.5)
        assert np.mean(np.abs(values) <= 4) > 0.9
        assert 0.4 < np.mean(np.abs(values) <= 1) < 0.65
        assert event.stats.n_scatterers > 500


@pytest.mark.parametrize("seed", range(6))
def test_ground_stays_near_the_lidar_ground_plane(seed: int) -> None:
    scene = make_scene(np.random.default_rng(seed), 10.0, 1.9)
    x, y = np.meshgrid(np.linspace(0, 60, 31), np.linspace(-38, 38, 39), indexing="ij")
    for t in (0.0, 5.0, 10.0):
        pose = scene.lidar_pose(t)
        world_xy = pose.apply(np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.9)], 1))
        ground = np.stack(
            [world_xy[:, 0], world_xy[:, 1], scene.terrain.height(world_xy[:, 0], world_xy[:, 1])],
            1,
        )
        z = pose.apply_inverse(ground)[:, 2]
        assert np.abs(z + 1.9).max() < 0.15  # well below the -1.6 m ground threshold


def test_a_pole_does_not_hide_its_own_glint_but_a_wall_does() -> None:
    from rdbev_data.sim import pole

    def glint_seen(with_wall: bool) -> bool:
        rng = np.random.default_rng(5)
        shapes = [(pole(rng, 6.0, 0.12), Motion(15.0, 0.0, 0.0), 0.0)]
        if with_wall:
            shapes.append((wall(4.0, 3.0), Motion(8.0, 0.0, 0.0, math.pi / 2), 0.0))
        scene = build_scene(rng, shapes)
        scat = _scatterers(scene)
        glint = scene.objects[0].shape.glint_rcs_m2[0]
        expected = MODEL.amplitude(np.array([glint]), scat.range_m[scat.owner == 0])
        got = scat.amplitude[scat.owner == 0]
        # the glint is the one isotropic scatterer: amplitude = radar equation * pattern
        return bool(
            np.any(
                np.abs(got / (expected * MODEL.pattern(scat.direction[scat.owner == 0])) - 1) < 1e-9
            )
        )

    assert glint_seen(with_wall=False)
    assert not glint_seen(with_wall=True)
