"""Ego motion from the LiDAR: scan-to-scan registration (open3d ICP).

Consecutive scans ``j - 1`` and ``j`` are registered point-to-plane (open3d's
``registration_icp`` with a tight Tukey robust kernel, so moving objects do not pull the
fit) after voxel down-sampling (the ground sparsely: it fixes height and tilt only).  The registration gives the pose of scan j's LiDAR
frame in scan j-1's; its planar translation over the time between the scans is the mean
ego speed over that interval, which belongs to the interval's midpoint (exact for a
constant acceleration), and its yaw over the same time is the yaw rate.  Each fit starts
from the previous one (constant velocity), which is also what keeps ICP in its basin
when the ego drives fast.  The first fit of a sequence (and the one after a failed
fit) has no previous motion to start from: at 10 m/s the scans lie a metre apart, twice
the correspondence bound, and ICP from standstill would settle short.  So it starts
from each of :data:`START_SPEEDS_MPS` (times the time between the scans) along the
LiDAR's x axis and keeps the fit that matched the most points within
:data:`_TIGHT_M` (within the correspondence bound, a fit that settled 0.2 m short
matches as many points as the right one, only worse).  Along a street of walls and
parked cars that is not enough: scans taken 0.8 m apart also match well shifted by
nothing along the road (a simulated drive that started at 7.9 m/s was registered at
under 1 m/s, and every later fit started from there).  When the caller passes ``judge``
(``rdbev calibrate`` passes the radar's Doppler score of a speed,
:meth:`._doppler.DopplerSpeed.speed_score`, which has no such blind direction), it
picks the basin: of the starts' fits that matched at least :data:`_TRUSTED_FITNESS` of
the points within the correspondence bound, the one whose speed it scores highest, and
the tightest of the fits within :data:`_SAME_BASIN_MPS` of that speed is kept (so the
speed itself is still the LiDAR's alone, and the time offset compares two independent
series).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import open3d as o3d

__all__ = ["START_SPEEDS_MPS", "LidarMotion", "OdometryOptions", "ScanRegistration"]

#: Speeds (m/s, forward) a fit without a previous motion starts from: 5 m/s apart,
#: half a metre between 10 Hz scans, about ICP's basin here.
START_SPEEDS_MPS = (0.0, -5.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
#: Correspondence distance (m) at which the candidate starts' fits are compared.
_TIGHT_M = 0.15
#: A fit that matched fewer points than this fraction is not started from.
_TRUSTED_FITNESS = 0.5
#: Fits whose speeds lie this close (m/s) settled in the same basin.
_SAME_BASIN_MPS = 1.0


@dataclass(frozen=True)
class OdometryOptions:
    """Registration knobs (metres).  Points above ``ground_z_m`` (LiDAR frame) within
    ``max_range_m`` are down-sampled to ``voxel_m``; ground points (below it) within
    ``ground_range_m`` only to ``ground_voxel_m``: they hold height and tilt but say
    nothing about motion along the road, and would otherwise be most of the cloud.
    ``max_correspondence_m`` bounds a match, ``tukey_m`` is the robust kernel's scale
    (tight, so a vehicle driving along with the ego is not taken for the world)."""

    ground_z_m: float = -1.6
    voxel_m: float = 0.4
    ground_voxel_m: float = 2.0
    max_range_m: float = 45.0
    ground_range_m: float = 30.0
    max_correspondence_m: float = 0.5
    tukey_m: float = 0.1
    iterations: int = 30


@dataclass(frozen=True)
class LidarMotion:
    """Ego motion between consecutive LiDAR scans of one sequence (M intervals).

    ``time_ns`` int64 (M,) the midpoints of the intervals (LiDAR clock), ``speed_mps``
    float64 (M,) the mean speed over each interval (negative when reversing),
    ``lateral_mps`` (M,) the mean velocity along its y axis (the LiDAR's own yaw on the
    vehicle shows here), ``yaw_rate_rps`` (M,) rad/s, ``fitness`` (M,) the fraction of
    points ICP matched.
    """

    time_ns: np.ndarray
    speed_mps: np.ndarray
    lateral_mps: np.ndarray
    yaw_rate_rps: np.ndarray
    fitness: np.ndarray

    def __len__(self) -> int:
        return int(self.time_ns.shape[0])


class ScanRegistration:
    """Registers each scan on the previous one; feed scans in time order with :meth:`add`."""

    def __init__(self, options: OdometryOptions | None = None) -> None:
        self.options = options or OdometryOptions()
        self._previous: o3d.geometry.PointCloud | None = None
        self._previous_ns = 0
        self._guess: np.ndarray | None = None
        self._times: list[int] = []
        self._speeds: list[float] = []
        self._lateral: list[float] = []
        self._rates: list[float] = []
        self._fitness: list[float] = []

    def _cloud(self, points: np.ndarray) -> o3d.geometry.PointCloud:
        opts = self.options
        xyz = np.asarray(points[:, :3], np.float64)
        r2 = np.einsum("ij,ij->i", xyz, xyz)
        finite = np.isfinite(xyz).all(1)
        ground = xyz[:, 2] < opts.ground_z_m + 0.1
        above = xyz[finite & ~ground & (r2 < opts.max_range_m**2)]
        below = xyz[finite & ground & (r2 < opts.ground_range_m**2)]
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above))
        cloud = cloud.voxel_down_sample(opts.voxel_m)
        floor = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(below))
        cloud += floor.voxel_down_sample(opts.ground_voxel_m)
        cloud.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(radius=3 * opts.voxel_m, max_nn=20)
        )
        return cloud

    def add(
        self, points: np.ndarray, time_ns: int, judge: Callable[[float], float] | None = None
    ) -> None:
        """Scan float32 (N, >=3) (LiDAR frame) taken at ``time_ns``; ``judge`` scores a
        forward speed (m/s, higher is likelier) when the fit needs a start (see the
        module docstring)."""
        cloud = self._cloud(points)
        previous, self._previous = self._previous, cloud
        dt_ns = time_ns - self._previous_ns
        self._previous_ns = time_ns
        if previous is None or dt_ns <= 0 or len(cloud.points) < 50 or len(previous.points) < 50:
            self._guess = None
            return
        if self._guess is not None:
            result = self._register(cloud, previous, self._guess)
        else:
            result = self._start(cloud, previous, dt_ns * 1e-9, judge)
        pose = np.asarray(result.transformation)
        self._guess = pose if result.fitness >= _TRUSTED_FITNESS else None
        dt = dt_ns * 1e-9
        turn = math.atan2(pose[1, 0], pose[0, 0])
        # The chord between two poses on an arc runs at half the turn from the first
        # one's axes: turned back by that, it is the velocity in the midpoint's axes.
        c, s = math.cos(turn / 2), math.sin(turn / 2)
        forward = c * pose[0, 3] + s * pose[1, 3]
        lateral = -s * pose[0, 3] + c * pose[1, 3]
        self._times.append(time_ns - dt_ns // 2)
        self._speeds.append(math.copysign(math.hypot(forward, lateral), forward) / dt)
        self._lateral.append(lateral / dt)
        self._rates.append(turn / dt)
        self._fitness.append(float(result.fitness))

    def _start(
        self,
        cloud: o3d.geometry.PointCloud,
        previous: o3d.geometry.PointCloud,
        dt_s: float,
        judge: Callable[[float], float] | None,
    ) -> o3d.pipelines.registration.RegistrationResult:
        """The fit from the best of :data:`START_SPEEDS_MPS` (see the module docstring)."""
        fits = []
        for speed in START_SPEEDS_MPS:
            guess = np.eye(4)
            guess[0, 3] = speed * dt_s
            fit = self._register(cloud, previous, guess)
            tight = o3d.pipelines.registration.evaluate_registration(
                cloud, previous, _TIGHT_M, fit.transformation
            ).fitness
            fits.append((tight, fit))
        trusted = [pair for pair in fits if pair[1].fitness >= _TRUSTED_FITNESS]
        if judge is not None and trusted:
            speeds = [float(np.asarray(fit.transformation)[0, 3]) / dt_s for _, fit in trusted]
            likeliest = max(speeds, key=judge)
            fits = [
                pair
                for pair, speed in zip(trusted, speeds, strict=True)
                if abs(speed - likeliest) <= _SAME_BASIN_MPS
            ]
        return max(fits, key=lambda pair: pair[0])[1]

    def _register(
        self, cloud: o3d.geometry.PointCloud, previous: o3d.geometry.PointCloud, guess: np.ndarray
    ) -> o3d.pipelines.registration.RegistrationResult:
        opts = self.options
        method = o3d.pipelines.registration.TransformationEstimationPointToPlane(
            o3d.pipelines.registration.TukeyLoss(k=opts.tukey_m)
        )
        return o3d.pipelines.registration.registration_icp(
            cloud,
            previous,
            opts.max_correspondence_m,
            guess,
            method,
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=opts.iterations),
        )

    def covers(self, time_ns: int) -> bool:
        """Whether the intervals registered so far reach ``time_ns`` (their latest
        midpoint is not earlier): later scans no longer change :meth:`speed_at` there."""
        return bool(self._times) and self._times[-1] >= time_ns

    def speed_at(self, time_ns: int) -> float | None:
        """The speed at ``time_ns``, linear between interval midpoints and held beyond
        the first and last (as ``np.interp``), or None before the second scan."""
        times = self._times
        if not times:
            return None
        if len(times) == 1:
            return self._speeds[0]
        j = min(max(bisect.bisect_right(times, time_ns) - 1, 0), len(times) - 2)
        return float(
            np.interp(
                float(time_ns),
                np.array(times[j : j + 2], np.float64),
                np.array(self._speeds[j : j + 2], np.float64),
            )
        )

    @property
    def last_speed_mps(self) -> float:
        """The speed over the latest interval (0 before the second scan)."""
        return self._speeds[-1] if self._speeds else 0.0

    def motion(self) -> LidarMotion:
        return LidarMotion(
            np.asarray(self._times, np.int64),
            np.asarray(self._speeds, np.float64),
            np.asarray(self._lateral, np.float64),
            np.asarray(self._rates, np.float64),
            np.asarray(self._fitness, np.float64),
        )
