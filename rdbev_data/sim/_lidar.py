"""A spinning multi-beam LiDAR (Velodyne Alpha Prime-like) by ray casting.

``n_channels`` beams over [elevation_min, elevation_max] (half of them in a dense band
around the horizon) fire at every
``azimuth_step_deg`` of a clockwise rotation that starts behind the sensor; one rotation
is one scan (``frame_rate_hz``).  Every ray of a scan is cast in one open3d call against
the scene frozen at the scan's stamp (moving objects do not smear within a scan).

A return is kept when the target is bright enough for its range: ``reflectivity *
|cos(incidence)| >= 0.1 * (range / range_at_10pct_m) ** 2`` (the data-sheet figure: 10 %
targets up to 220 m), within ``max_range_m``.  Range gets Gaussian noise; intensity is
the calibrated reflectivity 0..255 (higher for faces seen head-on) plus noise.  Points
carry their ring (0 = lowest beam) and firing time relative to the stamp, as the
Velodyne driver's XYZIRT clouds do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import LidarConfig
from ..errors import SimError
from ._geometry import Pose
from ._scene import Scene, Snapshot

__all__ = ["LidarModel", "LidarScan", "LidarSimOptions", "beam_elevations_deg"]

_MIN_RANGE_M = 0.8


@dataclass(frozen=True)
class LidarSimOptions:
    """LiDAR model knobs.  ``azimuth_decimation`` > 1 fires every n-th azimuth step only
    (a lighter scan for tests; the default is the real scanner).  ``dense_fraction`` of
    the beams are packed into ``dense_band_deg`` around the horizon, as on the Alpha
    Prime (fine vertical resolution where the road is far away), the rest spread evenly
    over the remaining elevations; ``dense_fraction=0`` spaces all beams evenly."""

    azimuth_decimation: int = 1
    range_noise_m: float = 0.015
    intensity_noise: float = 2.0
    range_at_10pct_m: float = 220.0
    latency_s: float = 0.005
    dense_band_deg: tuple[float, float] = (-6.0, 2.0)
    dense_fraction: float = 0.5

    def __post_init__(self) -> None:
        lo, hi = self.dense_band_deg
        if not (lo < hi and 0.0 <= self.dense_fraction < 1.0):
            raise SimError(
                f"lidar dense_band_deg = {self.dense_band_deg!r} and dense_fraction = "
                f"{self.dense_fraction!r} must be a band low < high and a fraction in [0, 1)"
            )
        if not isinstance(self.azimuth_decimation, int) or self.azimuth_decimation < 1:
            raise SimError(
                f"lidar azimuth_decimation = {self.azimuth_decimation!r} must be an integer >= 1"
            )
        if self.range_noise_m < 0 or self.intensity_noise < 0:
            raise SimError("lidar noise levels must be >= 0")


@dataclass
class LidarScan:
    """One simulated scan, in the fields of an XYZIRT PointCloud2.

    float32 ``x``, ``y``, ``z`` (N,) metres in the LiDAR frame, ``intensity`` (N,)
    0..255, uint16 ``ring`` (N,), float32 ``time_s`` (N,) seconds after ``stamp_ns``.
    ``stamp_ns`` is the header stamp (scan start, the scene time of the scan);
    ``time_ns`` the log (receive) time.  ``index`` counts scans of the sequence.
    """

    index: int
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    time_s: np.ndarray
    stamp_ns: int
    time_ns: int

    def points(self) -> np.ndarray:
        """float32 (N, 4) x, y, z, intensity, as a decoded LidarFrame holds them."""
        return np.stack([self.x, self.y, self.z, self.intensity], 1)

    def __len__(self) -> int:
        return int(self.x.shape[0])


def beam_elevations_deg(config: LidarConfig, options: LidarSimOptions) -> np.ndarray:
    """Ascending float64 (n_channels,) beam elevations (ring i has the i-th)."""
    lo, hi = config.elevation_min_deg, config.elevation_max_deg
    n = config.n_channels
    band_lo, band_hi = max(options.dense_band_deg[0], lo), min(options.dense_band_deg[1], hi)
    n_dense = int(round(n * options.dense_fraction)) if band_lo < band_hi else 0
    if n_dense == 0 or n - n_dense < 2:
        return np.linspace(lo, hi, n)
    below, above = band_lo - lo, hi - band_hi
    n_below = int(round((n - n_dense) * below / max(below + above, 1e-9)))
    n_above = n - n_dense - n_below
    parts = [
        np.linspace(lo, band_lo, n_below, endpoint=False),
        np.linspace(band_lo, band_hi, n_dense, endpoint=False),
        np.linspace(band_hi, hi, n_above + 1)[1:] if n_above else np.zeros(0),
    ]
    return np.concatenate(parts)


class LidarModel:
    """Ray directions of one scan, computed once, and the return model."""

    def __init__(self, config: LidarConfig, options: LidarSimOptions | None = None) -> None:
        self.config = config
        self.options = options or LidarSimOptions()
        step = config.azimuth_step_deg * self.options.azimuth_decimation
        n_columns = int(round(360.0 / step))
        if n_columns < 1 or config.n_channels < 1:
            raise SimError(
                f"lidar azimuth step {step!r} deg and {config.n_channels!r} channels "
                "give no rays; use a step below 360 and at least one channel"
            )
        self.n_columns = n_columns
        self.elevation_rad = np.deg2rad(beam_elevations_deg(config, self.options))
        self.azimuth_rad = math.pi - 2 * math.pi * np.arange(n_columns) / n_columns
        az, el = np.meshgrid(self.azimuth_rad, self.elevation_rad, indexing="ij")  # firing order
        directions = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
        self.directions = directions.reshape(-1, 3)
        self._dir32 = [np.ascontiguousarray(self.directions[:, i], np.float32) for i in range(3)]
        self.ring = np.tile(np.arange(config.n_channels, dtype=np.uint16), n_columns)
        period = 1.0 / config.frame_rate_hz
        self.fire_time_s = np.repeat(
            (np.arange(n_columns) * (period / n_columns)).astype(np.float32), config.n_channels
        )
        self.n_rays = len(self.directions)
        self._rays = np.empty((self.n_rays, 6), np.float32)
        step_rad = math.radians(step)
        span = max(config.elevation_max_deg - config.elevation_min_deg, 1e-6)
        self._margin_az = step_rad
        self._margin_el = math.radians(span / max(config.n_channels - 1, 1))

    def _world_rays(self, pose: Pose) -> np.ndarray:
        rays, r = self._rays, pose.rotation.astype(np.float32)
        rays[:, :3] = pose.translation.astype(np.float32)
        dx, dy, dz = self._dir32
        for i in range(3):  # a 3x3 rotation column by column: far faster than matmul here
            rays[:, 3 + i] = r[i, 0] * dx + r[i, 1] * dy + r[i, 2] * dz
        return rays

    def _moving_rays(self, snapshot: Snapshot) -> np.ndarray:
        """Indices of the rays whose azimuth and elevation reach a moving object."""
        if not len(snapshot.moving_radii):
            return np.zeros(0, np.int64)
        local = snapshot.lidar_pose.apply_inverse(snapshot.moving_centres)
        dist = np.linalg.norm(local, axis=1)
        half = np.arcsin(np.clip(snapshot.moving_radii / np.maximum(dist, 1e-6), 0.0, 1.0))
        half = np.where(dist <= snapshot.moving_radii, math.pi, half)
        az_c = np.arctan2(local[:, 1], local[:, 0])
        el_c = np.arcsin(np.clip(local[:, 2] / np.maximum(dist, 1e-6), -1.0, 1.0))
        d_az = np.abs(
            (self.azimuth_rad[:, None] - az_c[None, :] + math.pi) % (2 * math.pi) - math.pi
        )
        d_el = np.abs(self.elevation_rad[:, None] - el_c[None, :])
        cols = d_az <= half[None, :] + self._margin_az  # (n_columns, M)
        rows = d_el <= half[None, :] + self._margin_el  # (n_channels, M)
        mask = (cols.astype(np.uint8) @ rows.T.astype(np.uint8)) > 0  # (n_columns, n_channels)
        return np.flatnonzero(mask.ravel())

    def scan(
        self,
        scene: Scene,
        snapshot: Snapshot,
        rng: np.random.Generator,
        index: int,
        stamp_ns: int,
        time_ns: int,
    ) -> LidarScan:
        """The scan of ``snapshot`` (taken at the stamp) seen from the ego LiDAR."""
        rays = self._world_rays(snapshot.lidar_pose)
        hits = snapshot.cast(rays, self._moving_rays(snapshot))
        t_hit = hits.t_hit
        with np.errstate(invalid="ignore"):
            idx = np.flatnonzero((t_hit <= self.config.max_range_m) & (t_hit >= _MIN_RANGE_M))
        t = t_hit[idx]
        reflectivity = scene.lidar_reflectivity[hits.owner[idx] + 1]
        n = hits.normal[idx]
        d = rays[idx, 3:]
        cos_inc = np.abs(n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2])
        bright = reflectivity * cos_inc >= 0.1 * (t / self.options.range_at_10pct_m) ** 2
        idx, t, reflectivity, cos_inc = (
            idx[bright],
            t[bright],
            reflectivity[bright],
            cos_inc[bright],
        )
        count = len(idx)
        rng_m = t + self.options.range_noise_m * rng.standard_normal(count, dtype=np.float32)
        dx, dy, dz = self._dir32
        intensity = 255.0 * reflectivity * (0.3 + 0.7 * cos_inc)
        intensity += self.options.intensity_noise * rng.standard_normal(count, dtype=np.float32)
        intensity = np.clip(np.rint(intensity), 0.0, 255.0).astype(np.float32)
        return LidarScan(
            index,
            dx[idx] * rng_m,
            dy[idx] * rng_m,
            dz[idx] * rng_m,
            intensity,
            self.ring[idx],
            self.fire_time_s[idx],
            stamp_ns,
            time_ns,
        )
