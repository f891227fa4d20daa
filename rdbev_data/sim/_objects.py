"""Object templates of simulated scenes: meshes, footprints, materials, radar samples.

Every object is built in its own frame (origin at the centre of its footprint on the
ground, x along its length, z up) from open3d primitives.  A :class:`Material` holds
what the two sensor models need: LiDAR reflectivity and the radar backscatter of the
surface, ``sigma0 * cos(incidence) ** cos_exponent`` square metres per square metre
(large exponents are mirror-like metal panels, 0 is diffuse foliage).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from ._geometry import Mesh, Pose, rotation_z

__all__ = [
    "MATERIALS",
    "Material",
    "ObjectShape",
    "RadarSamples",
    "SurfaceClass",
    "building",
    "bush",
    "convex_hull_xy",
    "pedestrian",
    "pole",
    "sample_surface",
    "tree",
    "vehicle",
    "wall",
    "yaw_pose",
]


class SurfaceClass(enum.IntEnum):
    """What a surface is; the value is also the class code of the truth grids
    (0, ground, means no object)."""

    GROUND = 0
    VEHICLE = 1
    STRUCTURE = 2
    POLE = 3
    PEDESTRIAN = 4
    VEGETATION = 5


@dataclass(frozen=True)
class Material:
    """Sensor-facing properties of a surface class.

    ``sample_density_per_m2``: radar scatterer samples per square metre of surface
    (each sample stands for ``1 / density`` square metres).
    """

    lidar_reflectivity: float
    sigma0: float
    cos_exponent: float
    sample_density_per_m2: float


MATERIALS: dict[SurfaceClass, Material] = {
    # Asphalt: returns to the LiDAR out to about 60 m at 1.9 m height, weak and grazing
    # for the radar.
    SurfaceClass.GROUND: Material(0.25, 0.05, 1.0, 0.7),
    SurfaceClass.VEHICLE: Material(0.5, 2.0, 6.0, 6.0),
    SurfaceClass.STRUCTURE: Material(0.4, 0.4, 2.0, 1.2),
    SurfaceClass.POLE: Material(0.6, 2.0, 2.0, 25.0),
    SurfaceClass.PEDESTRIAN: Material(0.3, 0.3, 1.0, 25.0),
    SurfaceClass.VEGETATION: Material(0.35, 0.08, 0.0, 1.5),
}


@dataclass(frozen=True)
class RadarSamples:
    """Radar scatterer samples on a surface, in the frame of their mesh.

    float64 ``points`` (N, 3) and unit ``normals`` (N, 3), float64 ``area_m2`` (N,)
    the surface each stands for.
    """

    points: np.ndarray
    normals: np.ndarray
    area_m2: np.ndarray

    @staticmethod
    def empty() -> RadarSamples:
        return RadarSamples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


@dataclass(frozen=True)
class ObjectShape:
    """One object in its own frame.

    ``footprint_xy`` float64 (K, 2) is the convex hull of the mesh seen from above
    (counter-clockwise), ``size_lwh`` its bounding box, ``glints`` float64 (G, 3)
    corner-like point scatterers with ``glint_rcs_m2`` (G,) (wheel houses, bumpers) and
    ``glint_depth_m`` (G,), how far inside the object's own surface each sits (a pole's
    is on its axis), so the object does not hide its own glint.
    """

    kind: SurfaceClass
    mesh: Mesh
    footprint_xy: np.ndarray
    size_lwh: tuple[float, float, float]
    glints: np.ndarray
    glint_rcs_m2: np.ndarray
    glint_depth_m: np.ndarray


def _from_o3d(mesh: o3d.geometry.TriangleMesh) -> Mesh:
    return Mesh(
        np.asarray(mesh.vertices, np.float64).copy(), np.asarray(mesh.triangles, np.int64).copy()
    )


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> Mesh:
    size = np.subtract(hi, lo)
    box = o3d.geometry.TriangleMesh.create_box(float(size[0]), float(size[1]), float(size[2]))
    mesh = _from_o3d(box)
    return Mesh(mesh.vertices + np.asarray(lo), mesh.triangles)


def _cylinder(radius: float, height: float, z0: float = 0.0, resolution: int = 12) -> Mesh:
    cyl = o3d.geometry.TriangleMesh.create_cylinder(radius, height, resolution, 1)
    mesh = _from_o3d(cyl)
    return Mesh(mesh.vertices + np.array([0.0, 0.0, z0 + height / 2]), mesh.triangles)


def _blob(
    rng: np.random.Generator, radius: float, centre: tuple[float, float, float], squash: float = 1.0
) -> Mesh:
    """A lumpy sphere (foliage): a coarse sphere with radial noise."""
    sphere = _from_o3d(o3d.geometry.TriangleMesh.create_sphere(1.0, 8))
    scale = radius * (1.0 + 0.18 * rng.standard_normal(len(sphere.vertices)))
    vertices = sphere.vertices * np.clip(scale, 0.5 * radius, 1.5 * radius)[:, None]
    vertices[:, 2] *= squash
    return Mesh(vertices + np.asarray(centre), sphere.triangles)


def convex_hull_xy(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise, float64 (K, 2)) of points (N, 2); monotone chain."""
    pts = np.unique(np.round(np.asarray(points, np.float64), 9), axis=0)
    if len(pts) < 3:
        return pts

    def half(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 1e-12:
                    break
                out.pop()
            out.append(p)
        return out

    lower = half(pts)
    upper = half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _shape(
    kind: SurfaceClass,
    parts: list[Mesh],
    glints: np.ndarray | None = None,
    glint_rcs_m2: np.ndarray | None = None,
    glint_depth_m: float = 0.0,
) -> ObjectShape:
    mesh = Mesh.concat(parts)
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    size = (float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(hi[2]))
    return ObjectShape(
        kind,
        mesh,
        convex_hull_xy(mesh.vertices[:, :2]),
        size,
        np.zeros((0, 3)) if glints is None else glints,
        np.zeros(0) if glint_rcs_m2 is None else glint_rcs_m2,
        np.full(0 if glints is None else len(glints), glint_depth_m),
    )


def vehicle(
    rng: np.random.Generator, length_m: float, width_m: float, height_m: float
) -> ObjectShape:
    """A car, van or truck: body, cabin and four wheels; glints at the wheel houses and
    bumper corners (what makes cars bright to radar from every side)."""
    hl, hw = length_m / 2, width_m / 2
    clearance, wheel_r = 0.22, 0.32
    body_top = clearance + 0.5 * (height_m - clearance)
    if length_m < 5.5:  # a car: cabin over the middle of the body
        cabin_len, cabin_x = 0.55 * length_m, -0.08 * length_m
        cabin = _box(
            (cabin_x - cabin_len / 2, -hw + 0.06, body_top),
            (cabin_x + cabin_len / 2, hw - 0.06, height_m),
        )
        parts = [_box((-hl, -hw, clearance), (hl, hw, body_top)), cabin]
    else:  # a van or truck: cabin in front, box body behind it
        cabin_len = 0.25 * length_m
        parts = [
            _box((-hl, -hw, clearance), (hl, hw, body_top)),
            _box((hl - cabin_len, -hw + 0.06, body_top), (hl, hw - 0.06, height_m)),
            _box((-hl, -hw, body_top), (hl - cabin_len - 0.1, hw, height_m)),
        ]
    axle = 0.33 * length_m
    for sx in (-axle, axle):
        for sy in (-hw + 0.12, hw - 0.12):
            parts.append(
                _box((sx - wheel_r, sy - 0.11, 0.0), (sx + wheel_r, sy + 0.11, 2 * wheel_r))
            )
    glints = np.array(
        [[sx, sy * hw, 0.45] for sx in (-axle, axle) for sy in (-1.0, 1.0)]
        + [[sx * hl, sy * 0.8 * hw, 0.55] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)]
    )
    rcs = rng.uniform(0.5, 3.0, len(glints))
    return _shape(SurfaceClass.VEHICLE, parts, glints, rcs)


def pedestrian(rng: np.random.Generator, height_m: float) -> ObjectShape:
    torso = 0.38 * height_m
    legs = 0.47 * height_m
    shoulder = rng.uniform(0.17, 0.24)
    parts = [
        _box((-0.09, -shoulder, legs), (0.09, shoulder, legs + torso)),
        _box((-0.1, -0.1, legs + torso + 0.03), (0.1, 0.1, height_m)),
        _box((-0.07, -0.17, 0.0), (0.07, -0.05, legs)),
        _box((-0.07, 0.05, 0.0), (0.07, 0.17, legs)),
    ]
    return _shape(SurfaceClass.PEDESTRIAN, parts)


def pole(rng: np.random.Generator, height_m: float, radius_m: float) -> ObjectShape:
    parts = [_cylinder(radius_m, height_m)]
    if rng.random() < 0.6:  # a lamp arm or a sign near the top
        parts.append(_box((-0.05, 0.0, height_m - 0.3), (0.05, 1.5, height_m - 0.15)))
    glints = np.array([[0.0, 0.0, 0.6]])
    rcs = np.array([rng.uniform(0.3, 1.0)])
    return _shape(SurfaceClass.POLE, parts, glints, rcs, glint_depth_m=radius_m)


def tree(rng: np.random.Generator, trunk_height_m: float, crown_radius_m: float) -> ObjectShape:
    trunk_r = rng.uniform(0.12, 0.3)
    parts = [
        _cylinder(trunk_r, trunk_height_m + crown_radius_m * 0.5),
        _blob(rng, crown_radius_m, (0.0, 0.0, trunk_height_m + 0.8 * crown_radius_m)),
    ]
    return _shape(SurfaceClass.VEGETATION, parts)


def bush(rng: np.random.Generator, radius_m: float) -> ObjectShape:
    squash = rng.uniform(0.5, 0.9)
    return _shape(
        SurfaceClass.VEGETATION, [_blob(rng, radius_m, (0.0, 0.0, 0.8 * radius_m * squash), squash)]
    )


def wall(length_m: float, height_m: float, thickness_m: float = 0.25) -> ObjectShape:
    return _shape(
        SurfaceClass.STRUCTURE,
        [_box((-length_m / 2, -thickness_m / 2, 0.0), (length_m / 2, thickness_m / 2, height_m))],
    )


def building(length_m: float, depth_m: float, height_m: float) -> ObjectShape:
    return _shape(
        SurfaceClass.STRUCTURE,
        [_box((-length_m / 2, -depth_m / 2, 0.0), (length_m / 2, depth_m / 2, height_m))],
    )


def sample_surface(mesh: Mesh, density_per_m2: float, rng: np.random.Generator) -> RadarSamples:
    """Area-uniform random samples on a mesh, about ``density_per_m2`` per square metre
    (at least one per mesh), with their triangle's normal and the area each stands for."""
    corners = mesh.corners()
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    keep = double_area > 1e-12
    corners, cross, double_area = corners[keep], cross[keep], double_area[keep]
    total = 0.5 * double_area.sum()
    if total <= 0:
        return RadarSamples.empty()
    n = max(1, int(math.ceil(total * density_per_m2)))
    tri = rng.choice(len(corners), size=n, p=double_area / double_area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    c = corners[tri]
    points = c[:, 0] + u[:, None] * (c[:, 1] - c[:, 0]) + v[:, None] * (c[:, 2] - c[:, 0])
    normals = cross[tri] / double_area[tri][:, None]
    return RadarSamples(points, normals, np.full(n, total / n))


def yaw_pose(x_m: float, y_m: float, z_m: float, yaw_rad: float) -> Pose:
    """The pose of an upright object standing at (x, y, z) facing ``yaw_rad``."""
    return Pose(rotation_z(yaw_rad), np.array([x_m, y_m, z_m], np.float64))
