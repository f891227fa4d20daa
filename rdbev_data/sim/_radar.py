"""An A/B chirp-sequence FMCW radar (Smartmicro DRVEGRD 152-like) on point scatterers.

Phase convention: a path of length p carries exp(-j 2 pi p / lambda).  A scatterer at
range R, radial velocity v (range rate, positive receding) and direction u (unit, radar
frame; u_y = sin(azimuth) cos(elevation)) gives, in chirp c and rx antenna n,

    a * exp(-j 4 pi R / lambda) * AF_c(u_y) * exp(+j 2 pi d_rx[n] u_y / lambda)
      * K_range(R / range_gate - r) * K_doppler(-v / doppler_bin - d)

with AF_c(u_y) = sum over the TX active in chirp c of exp(+j 2 pi d_tx u_y / lambda)
(chirp A: one TX, chirp B: all six at once, a larger effective aperture) and K the
Hann-windowed DFT responses (:mod:`._kernels`).  So Doppler bin d < D/2 holds radial
velocity -d * doppler_bin (approaching targets in the low positive bins), bins >= D/2
the receding ones; nothing is FFT-shifted, as the sensor sends it.  Chirp B's ramps run
``chirp_b_delay_s`` after chirp A's, which adds exp(-j 4 pi v delay / lambda).

The amplitude ``a`` is the radar equation in counts: ``amplitude_1m2_10m * sqrt(rcs) *
(10 m / R)**2 * pattern(azimuth, elevation)`` (R^-4 in power), where surface samples
have rcs = sigma0 * area * |cos(incidence)|**exponent.  The two-way antenna pattern
loses ``edge_loss_db`` at the HFOV edge and falls off quadratically (in dB) beyond it.
Thermal noise is complex Gaussian; the cube is rounded to int16 and clipped values are
counted.  A small TX-RX leakage sits in the first range gate at zero Doppler.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import RadarConfig
from ..errors import SimError
from ._geometry import Pose, rotation_rpy
from ._kernels import (
    ResponseTable,
    accumulate_patches,
    patch_half_widths,
    patch_layout,
    quantize_cube,
)

__all__ = ["CubeStats", "RadarModel", "RadarSimOptions", "Scatterers", "gaussian_pair"]

_INT16_MAX = 32767
_SCATTERER_FIELDS = (
    "range_m",
    "direction",
    "radial_velocity_mps",
    "amplitude",
    "phase_rad",
    "owner",
)


def gaussian_pair(
    rng: np.random.Generator, shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Two float32 arrays of independent standard normal samples (Box-Muller: in float32
    it is over twice as fast as the generator's own normals, and thermal noise is the
    largest single cost of a cube)."""
    u = rng.random((2, *shape), dtype=np.float32)
    radius = np.sqrt(np.float32(-2.0) * np.log1p(-u[0]))
    angle = np.float32(2 * np.pi) * u[1]
    return radius * np.cos(angle), radius * np.sin(angle)


@dataclass(frozen=True)
class RadarSimOptions:
    """Radar model knobs (amplitudes in int16 counts per real/imag component)."""

    amplitude_1m2_10m: float = 250.0
    noise_rms_counts: float = 2.0
    sidelobe_tolerance: float = 0.1
    oversample: int = 16
    edge_loss_db: float = 6.0
    elevation_edge_deg: float = 10.0
    elevation_edge_loss_db: float = 6.0
    leakage_counts: float = 150.0
    chirp_b_delay_s: float | None = None
    latency_s: float = 0.005
    link_bits_per_s: float = 1e9

    def __post_init__(self) -> None:
        if self.amplitude_1m2_10m <= 0:
            raise SimError(f"radar amplitude_1m2_10m = {self.amplitude_1m2_10m!r} must be > 0")
        if self.noise_rms_counts < 0:
            raise SimError(f"radar noise_rms_counts = {self.noise_rms_counts!r} must be >= 0")
        if self.sidelobe_tolerance <= 0:
            raise SimError(f"radar sidelobe_tolerance = {self.sidelobe_tolerance!r} must be > 0")
        if not isinstance(self.oversample, int) or self.oversample < 1:
            raise SimError(f"radar oversample = {self.oversample!r} must be an integer >= 1")


@dataclass
class Scatterers:
    """Point scatterers seen by the radar (S of them), in the radar frame.

    float64 ``range_m`` (S,), unit ``direction`` (S, 3), ``radial_velocity_mps`` (S,)
    (range rate, positive receding), ``amplitude`` (S,) counts in chirp A on one rx with
    the antenna pattern applied, ``phase_rad`` (S,) the carrier phase, int32 ``owner``
    (S,) the scene object it belongs to (-1 ground, -2 none).
    """

    range_m: np.ndarray
    direction: np.ndarray
    radial_velocity_mps: np.ndarray
    amplitude: np.ndarray
    phase_rad: np.ndarray
    owner: np.ndarray

    def __len__(self) -> int:
        return int(self.range_m.shape[0])

    def take(self, idx: np.ndarray) -> Scatterers:
        return Scatterers(*(getattr(self, f)[idx] for f in _SCATTERER_FIELDS))

    @staticmethod
    def concat(parts: list[Scatterers]) -> Scatterers:
        return Scatterers(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in _SCATTERER_FIELDS)
        )


@dataclass(frozen=True)
class CubeStats:
    """What one synthesised cube holds: scatterers used and int16 values clipped."""

    n_scatterers: int
    clipped_values: int
    max_abs_count: int  # after clipping


class RadarModel:
    """Waveform, array and response tables of one radar, computed once."""

    def __init__(self, config: RadarConfig, options: RadarSimOptions | None = None) -> None:
        self.config = config
        self.options = options or RadarSimOptions()
        if config.n_doppler < 2:
            raise SimError(f"radar n_doppler = {config.n_doppler!r} must be >= 2")
        self.wavelength_m = config.wavelength_m
        self.rx_positions_m = np.asarray(config.rx_positions_m, np.float64)
        self.tx_positions_m = np.asarray(config.tx_positions_m, np.float64)
        self.chirp_tx = [np.asarray(tx, np.int64) for tx in config.chirp_tx]
        self.mount = Pose(
            rotation_rpy(
                math.radians(config.roll_deg),
                math.radians(config.pitch_deg),
                math.radians(config.yaw_deg),
            ),
            np.array([config.x_m, config.y_m, config.z_m], np.float64),
        )
        self.n_range_samples = 1 << int(math.ceil(math.log2(config.n_range + 16)))
        os_ = self.options.oversample
        self.range_table = ResponseTable.build(self.n_range_samples, config.n_range + 8, os_)
        self.doppler_table = ResponseTable.build(config.n_doppler, config.n_doppler // 2 + 1, os_)
        # Chirp duration from the velocity resolution: dv = lambda / (2 D T_chirp).
        self.chirp_period_s = self.wavelength_m / (2 * config.n_doppler * config.doppler_bin_mps)
        delay = self.options.chirp_b_delay_s
        self.chirp_delay_s = np.array(
            [0.0] + [0.5 * self.chirp_period_s if delay is None else delay] * (config.n_chirps - 1)
        )
        self.max_range_m = (config.n_range + 2) * config.range_gate_m

    # -- geometry ---------------------------------------------------------------------

    def pattern(self, direction: np.ndarray) -> np.ndarray:
        """Two-way amplitude antenna pattern (S,) for unit directions (S, 3), radar frame."""
        azimuth = np.arctan2(direction[:, 1], direction[:, 0])
        elevation = np.arcsin(np.clip(direction[:, 2], -1.0, 1.0))
        half = math.radians(self.config.hfov_deg / 2)
        loss_db = self.options.edge_loss_db * (azimuth / half) ** 2
        loss_db += (
            self.options.elevation_edge_loss_db
            * (elevation / math.radians(self.options.elevation_edge_deg)) ** 2
        )
        return np.where(np.abs(azimuth) < math.pi / 2, 10.0 ** (-loss_db / 20.0), 0.0)

    def array_factor(self, chirp: int, u_y: np.ndarray) -> np.ndarray:
        """complex128 (S,) TX array factor of ``chirp`` for direction sines ``u_y``."""
        d = self.tx_positions_m[self.chirp_tx[chirp]]
        return np.exp(2j * np.pi * np.outer(u_y, d) / self.wavelength_m).sum(1)

    def steering(self, u_y: np.ndarray) -> np.ndarray:
        """complex128 (n_rx, S) rx phases for direction sines ``u_y``."""
        return np.exp(2j * np.pi * np.outer(self.rx_positions_m, u_y) / self.wavelength_m)

    def doppler_bin(self, radial_velocity_mps: float) -> int:
        """The Doppler bin index (0..D-1) that holds a radial velocity (see module doc)."""
        d = self.config.n_doppler
        return int(round(-radial_velocity_mps / self.config.doppler_bin_mps)) % d

    def range_bin(self, range_m: float) -> int:
        return int(round(range_m / self.config.range_gate_m))

    def point_scatterers(
        self,
        positions_radar: np.ndarray,
        rcs_m2: np.ndarray,
        radial_velocity_mps: np.ndarray | None = None,
    ) -> Scatterers:
        """Scatterers at positions (S, 3) in the radar frame with RCS (S,) m^2."""
        pos = np.atleast_2d(np.asarray(positions_radar, np.float64))
        rng_m = np.linalg.norm(pos, axis=1)
        direction = pos / rng_m[:, None]
        vel = (
            np.zeros(len(pos))
            if radial_velocity_mps is None
            else np.asarray(radial_velocity_mps, np.float64)
        )
        return Scatterers(
            rng_m,
            direction,
            vel,
            self.amplitude(np.asarray(rcs_m2, np.float64), rng_m) * self.pattern(direction),
            self.carrier_phase(rng_m),
            np.full(len(pos), -2, np.int32),
        )

    def amplitude(self, rcs_m2: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """Radar-equation amplitude (counts, chirp A, one rx, boresight)."""
        return self.options.amplitude_1m2_10m * np.sqrt(rcs_m2) * (10.0 / range_m) ** 2

    def carrier_phase(self, range_m: np.ndarray) -> np.ndarray:
        return np.mod(-4 * np.pi * range_m / self.wavelength_m, 2 * np.pi)

    # -- cube synthesis ---------------------------------------------------------------

    def _leakage(self) -> Scatterers:
        return Scatterers(
            np.array([0.1]),
            np.array([[1.0, 0.0, 0.0]]),
            np.zeros(1),
            np.array([self.options.leakage_counts]),
            np.array([0.7]),
            np.array([-2], np.int32),
        )

    def weights(self, scat: Scatterers) -> np.ndarray:
        """complex128 (C, n_rx, S) complex amplitudes of every scatterer per channel."""
        u_y = scat.direction[:, 1]
        base = scat.amplitude * np.exp(1j * scat.phase_rad)
        steer = self.steering(u_y)
        out = np.empty((self.config.n_chirps, self.config.n_rx, len(scat)), np.complex128)
        for c in range(self.config.n_chirps):
            delay = np.exp(
                -4j * np.pi * scat.radial_velocity_mps * self.chirp_delay_s[c] / self.wavelength_m
            )
            out[c] = steer * (base * self.array_factor(c, u_y) * delay)[None, :]
        return out

    def synthesize(
        self, scat: Scatterers, rng: np.random.Generator, leakage: bool = True
    ) -> tuple[np.ndarray, CubeStats]:
        """int16 cube (C, n_rx, R, D, 2) (real, imag) of ``scat`` plus noise."""
        cfg, opts = self.config, self.options
        if leakage and opts.leakage_counts > 0:
            scat = Scatterers.concat([scat, self._leakage()])
        scat = scat.take(np.flatnonzero((scat.range_m < self.max_range_m) & (scat.amplitude > 0)))
        n_ch = cfg.n_chirps * cfg.n_rx
        w = self.weights(scat).reshape(n_ch, -1)
        peak = np.abs(w).max(0) if len(scat) else np.zeros(0)
        tol = opts.sidelobe_tolerance * max(opts.noise_rms_counts, 1e-3)
        rt, dt = self.range_table, self.doppler_table
        layout = patch_layout(
            scat.range_m / cfg.range_gate_m,
            -scat.radial_velocity_mps / cfg.doppler_bin_mps,
            patch_half_widths(peak, rt, tol, cfg.n_range),
            patch_half_widths(peak, dt, tol, cfg.n_doppler // 2),
            (cfg.n_range, cfg.n_doppler),
            opts.oversample,
        )
        re = np.zeros((n_ch, cfg.n_range, cfg.n_doppler), np.float32)
        im = np.zeros_like(re)
        w_re, w_im = w.real.astype(np.float32), w.imag.astype(np.float32)
        tables = (rt.re, rt.im, rt.half, dt.re, dt.im, dt.half)
        accumulate_patches(re, im, w_re, w_im, *layout, *tables)
        if opts.noise_rms_counts > 0:
            noise_re, noise_im = gaussian_pair(rng, re.shape)
        else:
            noise_re = noise_im = np.zeros_like(re)
        out = np.empty((n_ch, cfg.n_range, cfg.n_doppler, 2), np.int16)
        clipped, largest = quantize_cube(
            re, im, noise_re, noise_im, opts.noise_rms_counts, _INT16_MAX, out
        )
        out = out.reshape(cfg.n_chirps, cfg.n_rx, cfg.n_range, cfg.n_doppler, 2)
        max_abs = min(int(largest), _INT16_MAX)
        return out, CubeStats(len(scat), clipped, max_abs)
