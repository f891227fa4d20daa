"""Seeded random street scenes and their motion.

A :class:`Scene` is a terrain (a plane with a gentle grade and long undulations), a road
(a straight line or a constant-curvature arc) and objects along it: parked and moving
vehicles, buildings, walls, poles, pedestrians, trees and bushes.  The ego vehicle drives
the road's centre line (l = 0), by default as in town (:func:`urban_profile`: it starts,
cruises at 5-15 m/s, brakes, stops, sets off again, so its speed changes in every
sequence), or at one constant speed (``SceneOptions(ego_motion="constant")``); a lead
vehicle in the ego lane drives like the ego a little earlier, other vehicles drive their
lanes at constant speeds, pedestrians walk the sidewalks.  Objects sit where the radar looks: up to about 60 m
ahead of the ego over the whole sequence and within +-35 m of the road.

:meth:`Scene.snapshot` freezes the scene at a time: one world mesh for ray casting with
per-triangle object ids, the world pose and velocity of every object, and the ego's
LiDAR pose.  Road coordinates: ``s`` metres along the road, ``l`` metres to its left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from ._geometry import Mesh, Pose, rotation_z
from ._objects import (
    MATERIALS,
    ObjectShape,
    RadarSamples,
    SurfaceClass,
    building,
    bush,
    pedestrian,
    pole,
    sample_surface,
    tree,
    vehicle,
    wall,
)

__all__ = [
    "EGO_MOTIONS",
    "Caster",
    "Hits",
    "Motion",
    "Road",
    "Scene",
    "SceneObject",
    "SceneOptions",
    "Snapshot",
    "SpeedProfile",
    "Terrain",
    "build_scene",
    "make_scene",
    "urban_profile",
]

#: Ways the ego drives (``SceneOptions.ego_motion``).
EGO_MOTIONS = ("urban", "constant")


@dataclass(frozen=True)
class SceneOptions:
    """Knobs of the scene generator (speeds in m/s, distances in metres).

    The terrain is a grade of up to ``max_grade`` (the ego tilts with it) plus long
    hills of up to ``undulation_m`` amplitude; with the default wavelengths the ground
    stays within about 0.1 m of the LiDAR's ground plane over the 60 m label grid, as
    height-threshold ground removal assumes (short hills would put far ground above the
    threshold and label it occupied).

    ``ego_motion`` "urban" (the default) drives a :func:`urban_profile` with cruise
    speeds in ``cruise_speed_mps``, accelerations in ``accel_mps2`` and decelerations in
    ``brake_mps2``; "constant" drives one speed drawn from ``ego_speed_mps`` (the scenes
    of earlier releases, draw for draw).
    """

    ego_speed_mps: tuple[float, float] = (2.0, 7.0)
    ego_motion: str = "urban"
    cruise_speed_mps: tuple[float, float] = (5.0, 15.0)
    accel_mps2: tuple[float, float] = (1.0, 2.5)
    brake_mps2: tuple[float, float] = (1.5, 3.5)
    curve_probability: float = 0.5
    min_curve_radius_m: float = 120.0
    max_grade: float = 0.02
    undulation_m: float = 0.5
    undulation_wavelength_m: tuple[float, float] = (600.0, 1200.0)
    ahead_m: float = 70.0

    def __post_init__(self) -> None:
        for name in ("ego_speed_mps", "cruise_speed_mps"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be 0 <= low <= high")
        for name in ("accel_mps2", "brake_mps2"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be 0 < low <= high")
        if self.ego_motion not in EGO_MOTIONS:
            raise ValueError(
                f"ego_motion = {self.ego_motion!r} is not one of {', '.join(EGO_MOTIONS)}"
            )


@dataclass(frozen=True)
class Terrain:
    """Ground height z(x, y) = grade . (x, y) + amplitude sin(k . (x, y) + phase)."""

    grade: tuple[float, float] = (0.0, 0.0)
    amplitude_m: float = 0.0
    wave: tuple[float, float] = (0.0, 0.0)
    phase: float = 0.0

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        arg = self.wave[0] * x + self.wave[1] * y + self.phase
        return self.grade[0] * x + self.grade[1] * y + self.amplitude_m * np.sin(arg)

    def normal(self, x: float, y: float) -> np.ndarray:
        arg = self.wave[0] * x + self.wave[1] * y + self.phase
        gx = self.grade[0] + self.amplitude_m * self.wave[0] * math.cos(arg)
        gy = self.grade[1] + self.amplitude_m * self.wave[1] * math.cos(arg)
        n = np.array([-gx, -gy, 1.0])
        return n / np.linalg.norm(n)

    def mesh(self, lo_xy: np.ndarray, hi_xy: np.ndarray, step_m: float = 4.0) -> Mesh:
        xs = np.arange(lo_xy[0], hi_xy[0] + step_m, step_m)
        ys = np.arange(lo_xy[1], hi_xy[1] + step_m, step_m)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        vertices = np.stack([gx.ravel(), gy.ravel(), self.height(gx, gy).ravel()], 1)
        idx = np.arange(gx.size).reshape(gx.shape)
        a, b, c, d = (
            idx[:-1, :-1].ravel(),
            idx[1:, :-1].ravel(),
            idx[1:, 1:].ravel(),
            idx[:-1, 1:].ravel(),
        )
        triangles = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        return Mesh(vertices, triangles)


@dataclass(frozen=True)
class Road:
    """A road centre line from the origin along +x, bending with ``curvature_per_m``."""

    curvature_per_m: float = 0.0

    def heading(self, s: np.ndarray | float) -> np.ndarray:
        return np.asarray(s, np.float64) * self.curvature_per_m

    def to_world(self, s: np.ndarray | float, lateral: np.ndarray | float) -> np.ndarray:
        """World x, y (..., 2) of road coordinates."""
        s = np.asarray(s, np.float64)
        lat = np.asarray(lateral, np.float64)
        k = self.curvature_per_m
        if abs(k) < 1e-12:
            x, y = s, np.zeros_like(s)
        else:
            x, y = np.sin(k * s) / k, (1.0 - np.cos(k * s)) / k
        h = self.heading(s)
        return np.stack([x - lat * np.sin(h), y + lat * np.cos(h)], -1)


@dataclass(frozen=True)
class SpeedProfile:
    """A speed along the road that changes: ``speeds_mps`` at the knots ``times_s``
    (seconds after the sequence start, increasing), linear in between (constant
    acceleration), constant before the first knot and after the last."""

    times_s: tuple[float, ...]
    speeds_mps: tuple[float, ...]

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, np.float64)
        if len(t) == 0 or len(t) != len(self.speeds_mps) or np.any(np.diff(t) <= 0):
            raise ValueError(
                f"speed profile times {self.times_s!r} must be increasing, one per speed "
                f"({len(self.speeds_mps)} speeds)"
            )

    def speed(self, t_s: float) -> float:
        """Speed (m/s) at ``t_s``."""
        return float(np.interp(t_s, self.times_s, self.speeds_mps))

    def _travelled(self, t_s: float) -> float:
        """Distance from the first knot to ``t_s`` (negative before it)."""
        t, v = self.times_s, self.speeds_mps
        if t_s <= t[0]:
            return v[0] * (t_s - t[0])
        done = 0.0
        for i in range(len(t) - 1):
            if t_s <= t[i + 1]:
                dt = t_s - t[i]
                accel = (v[i + 1] - v[i]) / (t[i + 1] - t[i])
                return done + v[i] * dt + 0.5 * accel * dt * dt
            done += 0.5 * (v[i] + v[i + 1]) * (t[i + 1] - t[i])
        return done + v[-1] * (t_s - t[-1])

    def distance(self, t_s: float) -> float:
        """Distance (m) driven from time 0 to ``t_s``."""
        return self._travelled(t_s) - self._travelled(0.0)

    def shifted(self, ahead_s: float) -> SpeedProfile:
        """The same drive ``ahead_s`` seconds earlier (a vehicle that brakes first)."""
        return SpeedProfile(tuple(t - ahead_s for t in self.times_s), self.speeds_mps)


def urban_profile(rng: np.random.Generator, duration_s: float, opts: SceneOptions) -> SpeedProfile:
    """A drive in town over ``duration_s``: it starts standing (a quarter of the time)
    or cruising, then alternates holds (standing 0.5-2.5 s, cruising 1-3 s) with speed
    changes: from a stop it sets off to a cruise speed; cruising it brakes to a stop
    (30 %) or changes to another cruise speed.  Speeds change at constant acceleration
    (``opts.accel_mps2``) or deceleration (``opts.brake_mps2``).  The first hold is at
    most 1.5 s, so a sequence of a few seconds already sees its speed change."""
    lo, hi = opts.cruise_speed_mps
    speed = 0.0 if rng.random() < 0.25 else float(rng.uniform(lo, hi))
    times, speeds = [0.0], [speed]
    t, first = 0.0, True
    while t < duration_s:
        if speed == 0.0:
            hold = float(rng.uniform(0.5, 1.5 if first else 2.5))
        else:
            hold = float(rng.uniform(0.3, 1.5) if first else rng.uniform(1.0, 3.0))
        first = False
        t += hold
        times.append(t)
        speeds.append(speed)
        if speed == 0.0 or rng.random() >= 0.3:
            target = float(rng.uniform(lo, hi))
            if speed > 0.0 and abs(target - speed) < 2.0:  # a change worth the name
                target = speed + 3.0 if speed + 3.0 <= hi else speed - 3.0
                target = min(max(target, lo), hi)
        else:
            target = 0.0
        rate = float(rng.uniform(*(opts.accel_mps2 if target > speed else opts.brake_mps2)))
        if abs(target - speed) > 1e-6:
            t += abs(target - speed) / rate
            speed = target
            times.append(t)
            speeds.append(speed)
    return SpeedProfile(tuple(times), tuple(speeds))


@dataclass(frozen=True)
class Motion:
    """Where an object is at time t: fixed (speed 0) or driving along the road at
    ``speed_mps`` (negative: against the road direction) at lateral offset ``lateral``;
    with a ``profile`` it drives that :class:`SpeedProfile` forwards instead."""

    s0: float
    lateral: float
    speed_mps: float = 0.0
    yaw_offset_rad: float = 0.0
    profile: SpeedProfile | None = None

    @property
    def moving(self) -> bool:
        return self.speed_mps != 0.0 or self.profile is not None

    def speed(self, t_s: float) -> float:
        """Signed speed along the road (m/s) at ``t_s``."""
        return self.speed_mps if self.profile is None else self.profile.speed(t_s)

    def distance(self, t_s: float) -> float:
        """Signed distance (m) driven along the road from time 0 to ``t_s``."""
        return self.speed_mps * t_s if self.profile is None else self.profile.distance(t_s)

    def state(self, road: Road, t_s: float) -> tuple[np.ndarray, float, np.ndarray]:
        """(world xy, yaw, world velocity xy) at ``t_s``."""
        s = self.s0 + self.distance(t_s)
        xy = road.to_world(s, self.lateral)
        heading = float(road.heading(s))
        yaw = heading + self.yaw_offset_rad + (math.pi if self.speed_mps < 0 else 0.0)
        velocity = self.speed(t_s) * np.array([math.cos(heading), math.sin(heading)])
        return xy, yaw, velocity


@dataclass(frozen=True)
class SceneObject:
    """An object of a scene: shape, motion, LiDAR reflectivity, radar samples (object frame)."""

    object_id: int
    shape: ObjectShape
    motion: Motion
    lidar_reflectivity: float
    samples: RadarSamples
    micro_doppler_mps: float = 0.0

    @property
    def moving(self) -> bool:
        return self.motion.moving


@dataclass
class Hits:
    """Ray cast results: ``t_hit`` float32 (N,) (inf: miss), ``normal`` float32 (N, 3)
    (unit, either side) and ``owner`` int32 (N,) (object index; -1: ground or miss)."""

    t_hit: np.ndarray
    normal: np.ndarray
    owner: np.ndarray


class Caster:
    """Ray casting against one mesh (world), with the owner object of every triangle."""

    def __init__(self, mesh: Mesh, owner: np.ndarray) -> None:
        self.n_triangles = len(mesh.triangles)
        self.owner = owner
        self._scene = o3d.t.geometry.RaycastingScene()
        # Kept alive beside the tensors that view them.
        self._vertices = np.ascontiguousarray(mesh.vertices, np.float32)
        self._triangles = np.ascontiguousarray(mesh.triangles, np.uint32)
        if self.n_triangles:
            self._scene.add_triangles(
                o3d.core.Tensor.from_numpy(self._vertices),
                o3d.core.Tensor.from_numpy(self._triangles),
            )

    def cast(self, rays: np.ndarray) -> Hits:
        """Hits of rays float32 (N, 6) (origin, unit direction; world)."""
        hit = self._scene.cast_rays(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays, np.float32))
        )
        t_hit = hit["t_hit"].numpy()
        prim = hit["primitive_ids"].numpy()
        found = np.flatnonzero(np.isfinite(t_hit))
        owner = np.full(len(t_hit), -1, np.int32)
        owner[found] = self.owner[prim[found].astype(np.int64)]
        return Hits(t_hit, hit["primitive_normals"].numpy(), owner)


@dataclass
class Snapshot:
    """The scene frozen at ``time_s`` (seconds since the sequence start).

    Geometry: the scene's static caster plus one for the moving objects at this time,
    whose bounding spheres are ``moving_centres`` float64 (M, 3) and ``moving_radii``
    (M,) (world).  ``poses[i]`` and ``velocities[i]`` (float64 (n, 2), m/s) are object
    i's world pose and velocity; ``lidar_pose`` the ego LiDAR frame in the world,
    ``ego_velocity`` (3,) m/s and ``ego_yaw_rate`` rad/s.
    """

    time_s: float
    static: Caster
    moving: Caster
    moving_centres: np.ndarray
    moving_radii: np.ndarray
    poses: list[Pose]
    velocities: np.ndarray
    lidar_pose: Pose
    ego_velocity: np.ndarray
    ego_yaw_rate: float

    def cast(self, rays: np.ndarray, moving_rays: np.ndarray | None = None) -> Hits:
        """Cast rays float32 (N, 6) (world origin, unit direction) at the whole scene.

        ``moving_rays`` (int64 indices) limits the test against moving objects to the
        rays that can reach them (the caller knows its ray layout); None tests all.
        """
        hits = self.static.cast(rays)
        if self.moving.n_triangles:
            sub = rays if moving_rays is None else rays[moving_rays]
            if len(sub):
                dyn = self.moving.cast(sub)
                idx = np.arange(len(rays)) if moving_rays is None else moving_rays
                nearer = dyn.t_hit < hits.t_hit[idx]
                at = idx[nearer]
                hits.t_hit[at] = dyn.t_hit[nearer]
                hits.normal[at] = dyn.normal[nearer]
                hits.owner[at] = dyn.owner[nearer]
        return hits


@dataclass
class Scene:
    """A generated scene; see the module docstring."""

    road: Road
    terrain: Terrain
    ego: Motion
    objects: list[SceneObject]
    ground: Mesh
    ground_samples: RadarSamples
    lidar_height_m: float
    #: float32 (n_objects + 1,): LiDAR reflectivity by object index + 1 (0: the ground).
    lidar_reflectivity: np.ndarray = field(init=False, repr=False)
    _static_poses: dict[int, Pose] = field(init=False, repr=False)
    _static_caster: Caster | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        ground = MATERIALS[SurfaceClass.GROUND].lidar_reflectivity
        self.lidar_reflectivity = np.array(
            [ground] + [o.lidar_reflectivity for o in self.objects], np.float32
        )
        self._static_poses = {
            i: self._pose(i, 0.0) for i, obj in enumerate(self.objects) if not obj.moving
        }

    def _pose(self, index: int, t_s: float) -> Pose:
        xy, yaw, _ = self.objects[index].motion.state(self.road, t_s)
        z = float(self.terrain.height(xy[0], xy[1]))
        return Pose(rotation_z(yaw), np.array([xy[0], xy[1], z]))

    def object_pose(self, index: int, t_s: float) -> Pose:
        """Object ``index``'s pose in the world at ``t_s``."""
        pose = self._static_poses.get(index)
        return pose if pose is not None else self._pose(index, t_s)

    def static_caster(self) -> Caster:
        """Ray caster of the ground and the objects that never move (built once)."""
        if self._static_caster is None:
            parts, owners = [self.ground], [np.full(len(self.ground.triangles), -1, np.int32)]
            for i, pose in self._static_poses.items():
                parts.append(self.objects[i].shape.mesh.transformed(pose))
                owners.append(np.full(len(self.objects[i].shape.mesh.triangles), i, np.int32))
            self._static_caster = Caster(Mesh.concat(parts), np.concatenate(owners))
        return self._static_caster

    def lidar_pose(self, t_s: float) -> Pose:
        """The ego LiDAR frame: on the terrain, tilted with its normal, yawed with the road."""
        xy, yaw, _ = self.ego.state(self.road, t_s)
        normal = self.terrain.normal(xy[0], xy[1])
        forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        x_axis = forward - forward.dot(normal) * normal
        x_axis /= np.linalg.norm(x_axis)
        y_axis = np.cross(normal, x_axis)
        ground = np.array([xy[0], xy[1], float(self.terrain.height(xy[0], xy[1]))])
        return Pose(np.stack([x_axis, y_axis, normal], 1), ground + self.lidar_height_m * normal)

    def snapshot(self, t_s: float) -> Snapshot:
        """The scene at ``t_s`` seconds after the sequence start."""
        parts, owners, centres, radii = [], [], [], []
        poses, velocities = [], np.zeros((len(self.objects), 2))
        for i, obj in enumerate(self.objects):
            pose = self.object_pose(i, t_s)
            poses.append(pose)
            if obj.moving:
                velocities[i] = obj.motion.state(self.road, t_s)[2]
                parts.append(obj.shape.mesh.transformed(pose))
                owners.append(np.full(len(obj.shape.mesh.triangles), i, np.int32))
                lo, hi = obj.shape.mesh.vertices.min(0), obj.shape.mesh.vertices.max(0)
                centres.append(pose.apply(((lo + hi) / 2)[None])[0])
                radii.append(0.5 * float(np.linalg.norm(hi - lo)))
        moving = Caster(
            Mesh.concat(parts), np.concatenate(owners) if owners else np.zeros(0, np.int32)
        )
        _, _, ego_v = self.ego.state(self.road, t_s)
        pose = self.lidar_pose(t_s)
        # Velocity along the tilted x axis: the ego follows the terrain.
        ego_velocity = pose.rotation[:, 0] * float(np.linalg.norm(ego_v))
        yaw_rate = self.ego.speed(t_s) * self.road.curvature_per_m
        return Snapshot(
            t_s,
            self.static_caster(),
            moving,
            np.asarray(centres).reshape(-1, 3),
            np.asarray(radii),
            poses,
            velocities,
            pose,
            ego_velocity,
            yaw_rate,
        )


@dataclass(frozen=True)
class _Side:
    """Lateral layout (l, metres) of one side of the street, from the kerb outwards."""

    sign: float
    parking: float
    poles: float
    sidewalk: float
    green: float
    wall: float
    buildings: float


# Right-hand traffic: ego lane at l = 0, oncoming lane at l = 3.5.
_RIGHT = _Side(-1.0, -3.1, -4.7, -5.8, -8.5, -10.5, -11.5)
_LEFT = _Side(1.0, 7.3, 9.2, 10.2, 12.8, 14.8, 15.8)


# length, depth, height (m) of street furniture
_FURNITURE = ((0.6, 0.6, 1.1), (1.2, 0.8, 1.3), (1.8, 0.5, 0.5), (0.2, 0.2, 0.9))


def _place_row(
    rng: np.random.Generator, s_lo: float, s_hi: float, gap: tuple[float, float], fill: float
) -> list[float]:
    """Centres along s of a row of slots: each slot filled with probability ``fill``."""
    out, s = [], s_lo + rng.uniform(0, gap[1])
    while s < s_hi:
        if rng.random() < fill:
            out.append(s)
        s += rng.uniform(*gap)
    return out


def make_scene(
    rng: np.random.Generator,
    duration_s: float,
    lidar_height_m: float,
    options: SceneOptions | None = None,
) -> Scene:
    """A random street scene for a sequence of ``duration_s`` seconds."""
    opts = options or SceneOptions()
    profile: SpeedProfile | None = None
    if opts.ego_motion == "constant":
        speed = float(rng.uniform(*opts.ego_speed_mps))
    else:
        profile = urban_profile(rng, duration_s, opts)
        speed = profile.distance(duration_s) / max(duration_s, 1e-9)  # the mean
    curvature = 0.0
    if rng.random() < opts.curve_probability:
        curvature = float(
            rng.choice([-1.0, 1.0]) * rng.uniform(1 / 600, 1 / opts.min_curve_radius_m)
        )
    road = Road(curvature)
    grade = rng.uniform(-opts.max_grade, opts.max_grade, 2) * np.array([1.0, 0.5])
    wavelength = rng.uniform(*opts.undulation_wavelength_m)
    direction = rng.uniform(0, 2 * math.pi)
    terrain = Terrain(
        (float(grade[0]), float(grade[1])),
        float(rng.uniform(0, opts.undulation_m)),
        (
            2 * math.pi / wavelength * math.cos(direction),
            2 * math.pi / wavelength * math.sin(direction),
        ),
        float(rng.uniform(0, 2 * math.pi)),
    )
    s_end = speed * duration_s + opts.ahead_m
    shapes: list[tuple[ObjectShape, Motion, float]] = []

    def add(shape: ObjectShape, motion: Motion, micro: float = 0.0) -> None:
        shapes.append((shape, motion, micro))

    # Parked cars: right parking lane densely, left side sparsely.
    for side_l, fill in ((_RIGHT.parking, 0.65), (_LEFT.parking, 0.4)):
        for s in _place_row(rng, 6.0, s_end, (5.5, 14.0), fill):
            length = rng.uniform(3.8, 4.9)
            yaw = rng.normal(0, 0.04) + (math.pi if rng.random() < 0.3 else 0.0)
            add(
                vehicle(rng, length, rng.uniform(1.7, 1.95), rng.uniform(1.4, 1.7)),
                Motion(s, side_l + rng.normal(0, 0.15), 0.0, yaw),
            )
    # Oncoming traffic (left lane) and maybe a lead vehicle in the ego lane.
    for _ in range(int(rng.integers(1, 4))):
        v = -rng.uniform(4.0, 12.0)
        big = rng.random() < 0.2
        dims = (
            (rng.uniform(6.0, 9.0), 2.4, rng.uniform(2.6, 3.2))
            if big
            else (rng.uniform(3.9, 4.9), rng.uniform(1.7, 1.95), rng.uniform(1.4, 1.7))
        )
        s0 = rng.uniform(20.0, s_end + 10.0 - v * duration_s * 0.5)
        add(vehicle(rng, *dims), Motion(s0, 3.5 + rng.normal(0, 0.1), v))
    if rng.random() < 0.7:
        s0 = rng.uniform(15.0, 35.0)
        if profile is None:
            v_lead = speed + rng.uniform(-1.5, 3.0)
            v_lead = max(v_lead, speed - (s0 - 10.0) / max(duration_s, 1e-3), 0.5)
            lead = Motion(s0, rng.normal(0, 0.1), v_lead)
        else:
            # The traffic ahead drives like the ego, a moment earlier: it brakes and sets
            # off first, and the gap (never below s0 - 9 m) breathes with the speed.
            lead = Motion(s0, rng.normal(0, 0.1), profile=profile.shifted(rng.uniform(0.2, 0.6)))
        add(
            vehicle(rng, rng.uniform(3.9, 4.8), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.7)),
            lead,
        )
    # Pedestrians on the sidewalks, walking or standing.
    for _ in range(int(rng.integers(2, 8))):
        lat = rng.choice([_RIGHT.sidewalk, _LEFT.sidewalk]) + rng.normal(0, 0.3)
        v = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.9, 1.6)) if rng.random() < 0.75 else 0.0
        add(
            pedestrian(rng, rng.uniform(1.55, 1.9)),
            Motion(rng.uniform(5.0, s_end), float(lat), v),
            micro=0.8 if v else 0.0,
        )
    for side in (_RIGHT, _LEFT):
        # Street lights and sign posts at the kerb.
        for s in _place_row(rng, 3.0, s_end, (18.0, 35.0), 0.9):
            add(pole(rng, rng.uniform(4.0, 8.0), rng.uniform(0.07, 0.14)), Motion(s, side.poles))
        # Street furniture on the sidewalk: bins, boxes, benches, bollards.
        for s in _place_row(rng, 3.0, s_end, (8.0, 25.0), 0.5):
            size = _FURNITURE[int(rng.integers(len(_FURNITURE)))]
            lat = side.sidewalk + side.sign * rng.uniform(0.3, 1.0)
            add(building(*size), Motion(s, float(lat), 0.0, rng.normal(0, 0.2)))
        # Trees and bushes behind the sidewalk, then walls, then buildings.
        for s in _place_row(rng, 0.0, s_end, (7.0, 20.0), 0.6):
            lat = side.green + side.sign * rng.uniform(-1.0, 1.0)
            if rng.random() < 0.5:
                add(tree(rng, rng.uniform(2.2, 3.2), rng.uniform(1.0, 2.4)), Motion(s, float(lat)))
            else:
                add(bush(rng, rng.uniform(0.5, 1.2)), Motion(s, float(lat)))
        for s in _place_row(rng, 0.0, s_end, (20.0, 50.0), 0.35):
            add(
                wall(rng.uniform(6.0, 25.0), rng.uniform(0.8, 2.2)),
                Motion(s, side.wall, 0.0, rng.normal(0, 0.03)),
            )
        for s in _place_row(rng, -10.0, s_end + 20.0, (14.0, 40.0), 0.65):
            depth = rng.uniform(6.0, 15.0)
            lat = side.buildings + side.sign * (rng.uniform(0.0, 12.0) + depth / 2)
            add(
                building(rng.uniform(10.0, 30.0), depth, rng.uniform(4.0, 14.0)),
                Motion(s, float(lat), 0.0, rng.normal(0, 0.05)),
            )

    return build_scene(
        rng,
        shapes,
        road=road,
        terrain=terrain,
        ego_speed_mps=speed,
        ego_profile=profile,
        lidar_height_m=lidar_height_m,
        length_m=s_end,
    )


def build_scene(
    rng: np.random.Generator,
    shapes: list[tuple[ObjectShape, Motion, float]],
    *,
    road: Road | None = None,
    terrain: Terrain | None = None,
    ego_speed_mps: float = 0.0,
    ego_profile: SpeedProfile | None = None,
    lidar_height_m: float = 1.9,
    length_m: float = 100.0,
) -> Scene:
    """A scene of the given objects ``(shape, motion, micro_doppler_mps)``: samples their
    surfaces for the radar, lays a ground mesh 60 m around the road from s = -60 m to
    ``length_m`` + 60 m, and puts the ego on the road at s = 0 driving ``ego_speed_mps``
    (or ``ego_profile`` when given).  Also the way to build a controlled scene (tests,
    examples)."""
    road = road or Road()
    terrain = terrain or Terrain()
    objects = []
    for i, (shape, motion, micro) in enumerate(shapes):
        material = MATERIALS[shape.kind]
        reflectivity = material.lidar_reflectivity
        if shape.kind == SurfaceClass.VEHICLE:
            reflectivity = float(rng.uniform(0.08, 0.9))  # paint from black to white
        samples = sample_surface(shape.mesh, material.sample_density_per_m2, rng)
        objects.append(SceneObject(i, shape, motion, reflectivity, samples, micro))
    s_far = length_m + 60.0
    corners = road.to_world(
        np.array([-60.0, -60.0, s_far, s_far]), np.array([-60.0, 60.0, -60.0, 60.0])
    )
    path = road.to_world(np.linspace(-60.0, s_far, 32), np.zeros(32))
    lo = np.minimum(corners.min(0), path.min(0) - 60.0)
    hi = np.maximum(corners.max(0), path.max(0) + 60.0)
    ground = terrain.mesh(lo, hi)
    ground_samples = sample_surface(
        ground, MATERIALS[SurfaceClass.GROUND].sample_density_per_m2, rng
    )
    return Scene(
        road,
        terrain,
        Motion(0.0, 0.0, 0.0 if ego_profile else ego_speed_mps, profile=ego_profile),
        objects,
        ground,
        ground_samples,
        lidar_height_m,
    )
