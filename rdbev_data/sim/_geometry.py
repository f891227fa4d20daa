"""Rigid transforms and small mesh helpers shared by the scene and the sensor models.

Frames: world (x along the ego's initial heading, y left, z up), the LiDAR frame (the
rig's reference: x forward, y left, z up) and the radar frame (x boresight, y left, z
up).  A :class:`Pose` maps points of its own frame into the parent frame:
``p_parent = rotation @ p_own + translation``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Mesh", "Pose", "rotation_rpy", "rotation_z"]


def rotation_z(yaw_rad: float) -> np.ndarray:
    """float64 (3, 3) rotation about z by ``yaw_rad``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """float64 (3, 3) rotation Rz(yaw) @ Ry(pitch) @ Rx(roll) (the rig's convention)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return rotation_z(yaw_rad) @ ry @ rx


@dataclass(frozen=True)
class Pose:
    """A frame in its parent: float64 ``rotation`` (3, 3) and ``translation`` (3,) metres."""

    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 3) of this frame in the parent frame (float64)."""
        return np.asarray(points, np.float64) @ self.rotation.T + self.translation

    def apply_inverse(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 3) of the parent frame in this frame (float64)."""
        return (np.asarray(points, np.float64) - self.translation) @ self.rotation

    def compose(self, child: Pose) -> Pose:
        """The pose of ``child`` (given in this frame) in this frame's parent."""
        return Pose(self.rotation @ child.rotation, self.apply(child.translation[None])[0])


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: float64 ``vertices`` (V, 3) and int64 ``triangles`` (T, 3)."""

    vertices: np.ndarray
    triangles: np.ndarray

    @staticmethod
    def concat(meshes: list[Mesh]) -> Mesh:
        if not meshes:
            return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        return Mesh(
            np.concatenate([m.vertices for m in meshes]),
            np.concatenate([m.triangles + o for m, o in zip(meshes, offsets, strict=True)]),
        )

    def transformed(self, pose: Pose) -> Mesh:
        return Mesh(pose.apply(self.vertices), self.triangles)

    def corners(self) -> np.ndarray:
        """float64 (T, 3, 3): the three corners of every triangle."""
        return self.vertices[self.triangles]
