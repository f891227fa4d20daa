"""Scene -> radar scatterers: surface samples and glints visible from the radar origin.

Every object carries area-uniform samples of its surface (and a few corner-like glints);
the ground carries its own.  For a snapshot, the samples in front of the radar and within
its range are tested for visibility by casting a ray from the radar origin to each: a
sample hidden behind nearer geometry returns nothing, so occlusion is physical.  Visible
samples become :class:`~._radar.Scatterers` with the radar equation, incidence-dependent
backscatter (:class:`~._objects.Material`) and the radial velocity of the sample relative
to the moving radar (ego translation and yaw rate, the object's motion, and a pedestrian's
swinging limbs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._geometry import Pose
from ._objects import MATERIALS, SurfaceClass
from ._radar import RadarModel, Scatterers
from ._scene import Scene, Snapshot

__all__ = ["SceneScatterers"]

# A visibility ray that stops this close before its sample hit the sample's own surface.
_SELF_HIT_M = 0.05
_GAIT_HZ = 1.8


@dataclass
class _Samples:
    """Scatterer candidates (world or object frame): points, normals, and per point the
    backscatter coefficient (sigma0 * area, or the RCS of a glint, m^2), the incidence
    exponent (0 for glints), the owner object (-1 ground), a gait phase and the depth
    below its owner's surface (0 for surface samples)."""

    points: np.ndarray
    normals: np.ndarray
    rcs_m2: np.ndarray
    exponent: np.ndarray
    owner: np.ndarray
    gait_phase: np.ndarray
    depth_m: np.ndarray

    @staticmethod
    def concat(parts: list[_Samples]) -> _Samples:
        return _Samples(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in (
                    "points",
                    "normals",
                    "rcs_m2",
                    "exponent",
                    "owner",
                    "gait_phase",
                    "depth_m",
                )
            )
        )

    def moved(self, pose: Pose) -> _Samples:
        """These samples (object frame) placed at ``pose``."""
        return _Samples(
            pose.apply(self.points),
            self.normals @ pose.rotation.T,
            self.rcs_m2,
            self.exponent,
            self.owner,
            self.gait_phase,
            self.depth_m,
        )

    def take(self, idx: np.ndarray) -> _Samples:
        return _Samples(
            self.points[idx],
            self.normals[idx],
            self.rcs_m2[idx],
            self.exponent[idx],
            self.owner[idx],
            self.gait_phase[idx],
            self.depth_m[idx],
        )


def _object_samples(scene: Scene, index: int) -> _Samples:
    obj = scene.objects[index]
    mat = MATERIALS[obj.shape.kind]
    n, g = len(obj.samples.points), len(obj.shape.glints)
    glint_normals = np.zeros((g, 3))
    glint_normals[:, 0] = 1.0  # unused: glints are isotropic (exponent 0)
    return _Samples(
        np.concatenate([obj.samples.points, obj.shape.glints]),
        np.concatenate([obj.samples.normals, glint_normals]),
        np.concatenate([mat.sigma0 * obj.samples.area_m2, obj.shape.glint_rcs_m2]),
        np.concatenate([np.full(n, mat.cos_exponent), np.zeros(g)]),
        np.full(n + g, index, np.int32),
        2 * math.pi * ((np.arange(n + g) * 0.6180339887) % 1.0),
        np.concatenate([np.zeros(n), obj.shape.glint_depth_m]),
    )


class SceneScatterers:
    """The scatterer candidates of one scene, prepared once; :meth:`scatterers` per frame."""

    def __init__(self, scene: Scene, model: RadarModel) -> None:
        self.scene = scene
        self.model = model
        gs = scene.ground_samples
        ground_mat = MATERIALS[SurfaceClass.GROUND]
        parts = [
            _Samples(
                gs.points,
                gs.normals,
                ground_mat.sigma0 * gs.area_m2,
                np.full(len(gs.points), ground_mat.cos_exponent),
                np.full(len(gs.points), -1, np.int32),
                np.zeros(len(gs.points)),
                np.zeros(len(gs.points)),
            )
        ]
        self.moving: list[tuple[int, _Samples]] = []
        for i, obj in enumerate(scene.objects):
            samples = _object_samples(scene, i)
            if obj.moving:
                self.moving.append((i, samples))
            else:
                parts.append(samples.moved(scene.object_pose(i, 0.0)))
        self.static = _Samples.concat(parts)
        self.micro_doppler = np.array([o.micro_doppler_mps for o in scene.objects] + [0.0])

    def radar_pose(self, snapshot: Snapshot) -> Pose:
        """The radar frame in the world at the snapshot."""
        return snapshot.lidar_pose.compose(self.model.mount)

    def _candidates(self, snapshot: Snapshot, pose: Pose) -> _Samples:
        parts = [self.static]
        for i, samples in self.moving:
            parts.append(samples.moved(snapshot.poses[i]))
        every = _Samples.concat(parts) if len(parts) > 1 else self.static
        local = pose.apply_inverse(every.points)
        dist = np.linalg.norm(local, axis=1)
        in_view = (local[:, 0] > 0.05 * dist) & (dist > 0.3) & (dist < self.model.max_range_m)
        return every.take(np.flatnonzero(in_view))

    def scatterers(self, snapshot: Snapshot) -> Scatterers:
        """The visible scatterers of ``snapshot`` in the radar frame."""
        pose = self.radar_pose(snapshot)
        cand = self._candidates(snapshot, pose)
        origin = pose.translation
        offset = cand.points - origin
        dist = np.linalg.norm(offset, axis=1)
        u_world = offset / dist[:, None]
        if len(cand.points):
            rays = np.empty((len(dist), 6), np.float32)
            rays[:, :3] = origin
            rays[:, 3:] = u_world
            hits = snapshot.cast(rays)
            # Hidden unless the ray reaches the sample, or stops on the sample's own object
            # no nearer than the sample's depth inside it (a glint on a pole's axis).
            visible = hits.t_hit >= dist - _SELF_HIT_M
            visible |= (hits.owner == cand.owner) & (
                hits.t_hit >= dist - cand.depth_m - _SELF_HIT_M
            )
        else:
            visible = np.zeros(0, bool)
        idx = np.flatnonzero(visible)
        cand, dist, u_world = cand.take(idx), dist[idx], u_world[idx]
        cos_inc = np.abs(np.einsum("ij,ij->i", cand.normals, u_world))
        rcs = cand.rcs_m2 * np.where(cand.exponent > 0, cos_inc**cand.exponent, 1.0)
        direction = u_world @ pose.rotation  # into the radar frame
        amplitude = self.model.amplitude(rcs, dist) * self.model.pattern(direction)
        # Velocities: the object's (world xy), a walker's limbs, minus the radar's own.
        velocity = np.zeros((len(idx), 3))
        owned = cand.owner >= 0
        velocity[owned, :2] = snapshot.velocities[cand.owner[owned]]
        swing = self.micro_doppler[cand.owner] * np.sin(
            2 * math.pi * _GAIT_HZ * snapshot.time_s + cand.gait_phase
        )
        speed = np.linalg.norm(velocity[:, :2], axis=1)
        heading = np.divide(
            velocity, speed[:, None], out=np.zeros_like(velocity), where=speed[:, None] > 0
        )
        velocity += heading * swing[:, None]
        lever = origin - snapshot.lidar_pose.translation
        radar_velocity = snapshot.ego_velocity + snapshot.ego_yaw_rate * np.array(
            [-lever[1], lever[0], 0.0]
        )
        radial = np.einsum("ij,ij->i", velocity - radar_velocity, u_world)
        return Scatterers(
            dist,
            direction,
            radial,
            amplitude,
            self.model.carrier_phase(dist),
            cand.owner.astype(np.int32),
        )
