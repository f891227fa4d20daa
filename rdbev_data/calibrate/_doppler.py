"""Ego speed seen by the radar: the Doppler of static clutter against azimuth.

Everything that stands still closes on a radar moving at speed v with the range rate
``-v cos(theta)``, theta the azimuth from the direction of travel (ground, kerbs,
parked cars, buildings: most of what a radar sees).  So in a Doppler x azimuth map the
static world lies on one curve, ``d(theta) = v cos(theta) / doppler_bin`` (bins of
approaching targets, folded modulo the bin count as the sensor's unshifted FFT folds
them), whatever the scene.  Per frame the cube's single-TX chirp gives, for
every Doppler bin, the rx covariance summed over the range gates beyond the leakage,
and from it the Capon (minimum-variance) power over 57 angles of the field of view
(:func:`rdbev_data.beamform.steering_vectors`, 1 % diagonal loading).  Capon rather
than delay-and-sum because an 8-rx delay-and-sum beam is 14 deg wide: averaging the
clutter over that width lowers the speed read off the curve.  The log power, less each angle's mean, is the frame's spectrum.

Speed: the v whose curve collects the most of it (a Hough transform over v, searched
around a prior, as the fold makes speeds 15.4 m/s apart look alike, and refined to a
fraction of a bin).  Moving objects lie off the curve and spread their power over other
speeds; a constant scale error does not move a time offset.
"""

from __future__ import annotations

import math

import numpy as np

from ..beamform import leakage_gates, steering_vectors
from ..config import RadarConfig

__all__ = ["DopplerSpeed", "single_tx_chirp"]


def single_tx_chirp(radar: RadarConfig) -> int:
    """Index of the first chirp that fires one TX (rx phases alone steer it), else 0."""
    for index, tx in enumerate(radar.chirp_tx):
        if len(tx) == 1:
            return index
    return 0


class DopplerSpeed:
    """Per-frame radar ego speed (see the module docstring)."""

    def __init__(
        self, radar: RadarConfig, n_angles: int = 57, edge_deg: float = 4.0, loading: float = 0.01
    ) -> None:
        self.radar = radar
        half = math.radians(radar.hfov_deg / 2 - edge_deg)
        self.azimuth_rad = np.linspace(-half, half, n_angles)
        self._steering = steering_vectors(radar, self.azimuth_rad).astype(np.complex128)
        self._chirp = single_tx_chirp(radar)
        self._first_gate = max(leakage_gates(radar), 3)
        self._loading = loading

    def spectrum(self, cube: np.ndarray) -> np.ndarray:
        """float64 (K, D) log Capon power per angle and Doppler bin of one int16 cube,
        less each angle's mean over Doppler."""
        x = cube[self._chirp, :, self._first_gate :].astype(np.float64)
        z = x[..., 0] + 1j * x[..., 1]  # (n_rx, R', D)
        n_rx = z.shape[0]
        cov = np.einsum("ird,jrd->dij", z, z.conj()) / max(z.shape[1], 1)
        level = np.real(np.trace(cov, axis1=1, axis2=2)) / n_rx
        level = np.maximum(level, 1e-12 * max(float(level.max()), 1e-30) + 1e-30)
        cov += (self._loading * level)[:, None, None] * np.eye(n_rx)[None]
        inverse = np.linalg.inv(cov)
        a = self._steering
        quadratic = np.einsum("ki,dij,kj->kd", a.conj(), inverse, a).real
        logp: np.ndarray = -np.log(np.maximum(quadratic, 1e-300))
        return logp - logp.mean(1, keepdims=True)

    def score(
        self, spectrum: np.ndarray, speeds_mps: np.ndarray, travel_rad: float = 0.0
    ) -> np.ndarray:
        """float64 (S,) Hough score of candidate speeds: the beams' log power on the
        static-clutter curve of each speed (linear interpolation between bins), for a
        radar that moves at the azimuth ``travel_rad`` of its own frame (positive left;
        0: along its boresight)."""
        cos = np.cos(self.azimuth_rad - travel_rad)
        bins = np.outer(np.asarray(speeds_mps, np.float64), cos) / self.radar.doppler_bin_mps
        out: np.ndarray = self._read(spectrum, bins).mean(1)
        return out

    def speed_score(self, spectrum: np.ndarray, speed_mps: float) -> float:
        """:meth:`score` of one speed along the boresight (how ``rdbev calibrate`` picks
        among the LiDAR registration's starts, :mod:`._odometry`)."""
        return float(self.score(spectrum, np.array([speed_mps]))[0])

    @staticmethod
    def _read(spectrum: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """The spectrum at fractional Doppler bins (S, K), linear between bins, folded."""
        n_doppler = spectrum.shape[1]
        lo = np.floor(bins).astype(np.int64)
        frac = bins - lo
        rows = np.arange(spectrum.shape[0])[None, :]
        left = spectrum[rows, lo % n_doppler]
        right = spectrum[rows, (lo + 1) % n_doppler]
        out: np.ndarray = (1 - frac) * left + frac * right
        return out

    def speed(self, cube: np.ndarray, prior_mps: float, window_mps: float = 3.0) -> float:
        """The frame's ego speed (m/s), searched within ``prior_mps +- window_mps``
        (the prior settles the Doppler folding; a window narrower than half the
        unambiguous span keeps one fold in it)."""
        return self.best_speed(self.spectrum(cube), prior_mps, window_mps)

    def best_speed(self, spectrum: np.ndarray, prior_mps: float, window_mps: float = 3.0) -> float:
        """:meth:`speed` of a :meth:`spectrum` computed before."""
        step = self.radar.doppler_bin_mps / 8
        lo = prior_mps - window_mps
        grid = lo + step * np.arange(int(math.ceil(2 * window_mps / step)) + 1)
        scores = self.score(spectrum, grid)
        best = int(np.argmax(scores))
        fine = grid[best] + np.linspace(-step, step, 17)
        scores = self.score(spectrum, fine)
        return float(fine[int(np.argmax(scores))])
