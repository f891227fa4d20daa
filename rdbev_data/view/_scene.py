"""What stays fixed over a recording: the rig's frames, the HFOV outline, the grid.

Frames: the LiDAR frame is the reference (x forward, y left, z up, metres); the radar
frame sits in it at the rig's extrinsics, rotated by ``Rz(yaw) Ry(pitch) Rx(roll)`` (the
rig's and the simulator's convention).  BEV grids lie flat at ground height, ``z =
-lidar.height_m`` in the LiDAR frame.  The HFOV outline is drawn as the labels define the
HFOV: around the radar's position and yaw, roll and pitch ignored (a ground-plane
projection), out to the radar's ``max_range_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import GridSpec, RadarConfig, RigConfig

__all__ = ["ViewScene", "hfov_outline", "radar_quaternion_xyzw"]

_ARC_STEP_DEG = 1.0


@dataclass(frozen=True)
class ViewScene:
    """The fixed part of a recording.

    ``frames`` are the sequence indices written, in order; ``grid`` the BEV grid of the
    labels and predictions (the labels' own grid, else the default grid at the requested
    resolution); ``labels`` whether the sequence has labels there; ``prediction_names`` one unique
    name per predictions store, in the order given (topic and entity names);
    ``prediction_methods`` their table names (:func:`rdbev_data.eval.method_name`).
    ``rx`` is the rx of the RD maps, None for the mean over rx; ``azimuth_deg`` float64
    (K,) the beamformer's angles in degrees (positive left), None without range-azimuth
    maps.
    """

    dataset: str
    dataset_id: str
    sequence_id: str
    split: str
    frames: range
    rig: RigConfig
    grid: GridSpec
    labels: bool
    prediction_names: tuple[str, ...]
    prediction_methods: tuple[str, ...]
    rx: int | None
    point_colours: str
    azimuth_deg: np.ndarray | None
    toolkit_version: str

    @property
    def ground_z_m(self) -> float:
        """Height of the BEV grids in the LiDAR frame (the ground under the LiDAR)."""
        return -float(self.rig.lidar.height_m)

    @property
    def radar_translation_m(self) -> tuple[float, float, float]:
        radar = self.rig.radar
        return (float(radar.x_m), float(radar.y_m), float(radar.z_m))

    @property
    def radar_quaternion_xyzw(self) -> tuple[float, float, float, float]:
        return radar_quaternion_xyzw(self.rig.radar)

    @property
    def hfov_outline_lidar(self) -> np.ndarray:
        """float32 (M, 3) closed polyline of the HFOV in the LiDAR frame (ground height)."""
        return hfov_outline(self.rig.radar, self.ground_z_m)


def radar_quaternion_xyzw(radar: RadarConfig) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of ``Rz(yaw) Ry(pitch) Rx(roll)``: the radar's
    orientation in the LiDAR frame."""
    half_r, half_p, half_y = (
        math.radians(a) / 2 for a in (radar.roll_deg, radar.pitch_deg, radar.yaw_deg)
    )
    cr, sr = math.cos(half_r), math.sin(half_r)
    cp, sp = math.cos(half_p), math.sin(half_p)
    cy, sy = math.cos(half_y), math.sin(half_y)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def hfov_outline(radar: RadarConfig, z_m: float) -> np.ndarray:
    """float32 (M, 3): radar origin, the arc of ``+-hfov_deg / 2`` about the radar's yaw
    at ``max_range_m``, and back to the origin, at height ``z_m`` in the LiDAR frame."""
    half = radar.hfov_deg / 2
    n = max(2, int(math.ceil(2 * half / _ARC_STEP_DEG)) + 1)
    bearing = np.radians(radar.yaw_deg + np.linspace(-half, half, n))
    arc = np.stack(
        [
            radar.x_m + radar.max_range_m * np.cos(bearing),
            radar.y_m + radar.max_range_m * np.sin(bearing),
            np.full(n, z_m),
        ],
        axis=1,
    )
    origin = np.array([[radar.x_m, radar.y_m, z_m]])
    return np.concatenate([origin, arc, origin]).astype(np.float32)
