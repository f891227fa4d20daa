"""The radar-LiDAR time offset: when the two ego speeds agree.

The radar's speed of frame k (:mod:`._doppler`) is the true speed at the instant it
measured, ``t_k - tau``, where ``t_k`` is its stamp on the LiDAR's clock (ingest already
took the rig's offset off) and ``tau`` the offset still left.  The LiDAR's speeds
(:mod:`._odometry`) are the true speed at the midpoints of its scan intervals; between
midpoints they are interpolated linearly.  So ``tau`` is the lag that best explains the
radar's speeds by the LiDAR's:

    tau = argmin_tau min_s sum_k (v_radar[k] - s v_lidar(t_k - tau))^2

(``s`` absorbs the radar estimator's small scale bias; searched on a 2 ms grid within
``+-max_lag_ms``, then a parabola through the three best points).  Only frames where the
speed changes carry information: a constant speed fits every lag equally.  The
uncertainty is the least-squares one, ``sigma_tau^2 = sigma_res^2 / (s^2 sum_k
a_k^2)`` with ``a_k`` the LiDAR's acceleration at ``t_k - tau`` and ``sigma_res`` the
residual's spread, inflated by sqrt(3) because neighbouring LiDAR speeds share a scan.
Without enough speed change (``sum a^2`` too small, the minimum on the search edge or
fewer than :data:`MIN_SAMPLES` usable frames) there is no estimate, only a reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MIN_SAMPLES", "SpeedSeries", "TimeFit", "fit_time_offset"]

MIN_SAMPLES = 20
_STEP_S = 0.002
_INFLATION = math.sqrt(3.0)
# Below this the speed barely changes: sum of a^2 over the frames, (m/s^2)^2.
_MIN_ACCEL_SUM = 5.0
_MAX_UNCERTAINTY_S = 0.02


@dataclass(frozen=True)
class SpeedSeries:
    """One sequence's speeds, times in seconds on the LiDAR's clock (any origin, sorted):
    the radar's per frame and the LiDAR's at its interval midpoints."""

    radar_time_s: np.ndarray
    radar_speed_mps: np.ndarray
    lidar_time_s: np.ndarray
    lidar_speed_mps: np.ndarray


@dataclass(frozen=True)
class TimeFit:
    """``offset_s`` (how much later the radar's stamps still are than the LiDAR's) and
    its ``uncertainty_s``, or None for both with ``reason`` saying what was missing.
    ``samples`` radar frames were compared; ``scale`` is the fitted s."""

    offset_s: float | None
    uncertainty_s: float | None
    samples: int
    scale: float
    reason: str = ""


class _Lagged:
    """The radar's speeds against the LiDAR's shifted by a lag, over several series."""

    def __init__(self, series: list[SpeedSeries]) -> None:
        self.parts = []
        for item in series:
            radar_t = np.asarray(item.radar_time_s, np.float64)
            radar_v = np.asarray(item.radar_speed_mps, np.float64)
            ok = np.isfinite(radar_v)
            lidar_t = np.asarray(item.lidar_time_s, np.float64)
            lidar_v = np.asarray(item.lidar_speed_mps, np.float64)
            if lidar_t.size >= 3 and ok.any():
                accel = np.gradient(lidar_v, lidar_t)
                self.parts.append((radar_t[ok], radar_v[ok], lidar_t, lidar_v, accel))

    @property
    def frames(self) -> int:
        return sum(p[0].size for p in self.parts)

    def pieces(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(radar speeds, LiDAR speeds at t - tau, LiDAR accelerations there) of the
        frames whose shifted time lies inside their LiDAR series."""
        radar, model, accel = [], [], []
        for radar_t, radar_v, lidar_t, lidar_v, lidar_a in self.parts:
            shifted = radar_t - tau
            used = (shifted >= lidar_t[0]) & (shifted <= lidar_t[-1])
            radar.append(radar_v[used])
            model.append(np.interp(shifted[used], lidar_t, lidar_v))
            accel.append(np.interp(shifted[used], lidar_t, lidar_a))
        if not radar:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        return np.concatenate(radar), np.concatenate(model), np.concatenate(accel)

    def fit(self, tau: float) -> tuple[float, float, int]:
        """(mean squared residual, scale, frames used) at lag ``tau``."""
        radar, model, _ = self.pieces(tau)
        denom = float(model @ model)
        scale = float(model @ radar) / denom if denom > 0 else 1.0
        resid = radar - scale * model
        return float(resid @ resid) / max(radar.size, 1), scale, int(radar.size)


def fit_time_offset(series: list[SpeedSeries], max_lag_s: float = 0.4) -> TimeFit:
    """The lag of the radar's speeds behind the LiDAR's over one or more sequences
    (one lag and one scale for all; see the module docstring)."""
    lagged = _Lagged(series)
    if lagged.frames < MIN_SAMPLES:
        return TimeFit(None, None, lagged.frames, 1.0, "too few frames with both speeds")
    _, _, accel = lagged.pieces(0.0)
    if float(accel @ accel) < _MIN_ACCEL_SUM:
        return TimeFit(
            None,
            None,
            lagged.frames,
            1.0,
            "the speed hardly changes (needs starts, stops, braking)",
        )
    lags = np.arange(-max_lag_s, max_lag_s + _STEP_S / 2, _STEP_S)
    costs = np.full(lags.size, np.inf)
    for i, tau in enumerate(lags):
        cost, _, used = lagged.fit(float(tau))
        if used >= MIN_SAMPLES:
            costs[i] = cost
    if not np.isfinite(costs).any():
        return TimeFit(None, None, lagged.frames, 1.0, "too few frames overlap the LiDAR's")
    best = int(np.argmin(costs))
    if best in (0, lags.size - 1) or not np.isfinite(costs[[best - 1, best + 1]]).all():
        return TimeFit(
            None,
            None,
            lagged.frames,
            1.0,
            f"the speeds agree best at the edge of the +-{max_lag_s * 1e3:g} ms search",
        )
    c0, c1, c2 = costs[best - 1 : best + 2]
    curvature = c0 - 2 * c1 + c2
    shift = 0.5 * (c0 - c2) / curvature if curvature > 0 else 0.0
    tau = float(lags[best] + np.clip(shift, -1.0, 1.0) * _STEP_S)
    cost, scale, n = lagged.fit(tau)
    _, _, accel = lagged.pieces(tau)
    information = scale * scale * float(accel @ accel)
    if information < _MIN_ACCEL_SUM:
        return TimeFit(
            None, None, n, scale, "the speed hardly changes (needs starts, stops, braking)"
        )
    sigma_res = math.sqrt(cost * n / max(n - 2, 1))
    uncertainty = _INFLATION * sigma_res / math.sqrt(information)
    if uncertainty > _MAX_UNCERTAINTY_S:
        return TimeFit(
            None,
            None,
            n,
            scale,
            f"the speeds disagree too much to time them (+-{uncertainty * 1e3:.0f} ms)",
        )
    return TimeFit(tau, uncertainty, n, scale)
