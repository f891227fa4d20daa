"""Delay-and-sum (Bartlett) beamforming of radar cubes onto range x azimuth and the BEV grid.

Steering (the simulator's convention, :mod:`rdbev_data.sim`): a path of length p carries
``exp(-j 2 pi p / lambda)``, so a plane wave from azimuth theta (radar frame, positive to
the left, ``u_y = sin(theta)``; elevation ignored) reaches rx n, at ``d_n =
radar.rx_positions_m[n]`` metres along the radar's y axis, with the phase
``exp(+j 2 pi d_n u_y / lambda)``, ``lambda = c / radar.carrier_hz``.  With the rig's
optional receive-chain response ``g_n = rx_gain[n] exp(j rx_phase_deg[n] pi / 180)``
(1 when not given) the steering vector is

    a_n(theta) = g_n exp(+j 2 pi d_n sin(theta) / lambda)          (:func:`steering_vectors`)

The Bartlett power of range gate r at azimuth theta sums over the chosen chirps c and all
Doppler bins d (incoherently: each Doppler bin is a separate snapshot, so moving and
static targets count alike and the Doppler phase drops out):

    P[r, theta] = sum_c sum_d |a(theta)^H x[c, :, r, d]|^2         (:func:`range_azimuth_power`)

computed as ``a^H S_r a`` with the sample covariance ``S_r = sum_c sum_d x x^H``
(n_rx x n_rx), which is exact in float64 for int16 samples and costs n_rx^2 per
snapshot instead of K n_rx.  The TX array factor of a chirp that fires several TX at
once (chirp B of the reference rig) is a fixed angular gain on that chirp's power; it is
not divided out (dividing by its nulls would amplify noise).

Angle grid (:func:`azimuth_grid`): uniform in azimuth over ``[-hfov/2, +hfov/2]``, with a
step of ``beamwidth / oversample`` where ``beamwidth = lambda / aperture`` is the main
lobe's width in ``sin(theta)`` (``aperture = span of rx_positions_m * n / (n - 1)``, for
the reference rig's 8 rx at lambda/2: 4 lambda, so 0.25 or 14.3 deg at boresight) and
``oversample`` is 4 by default (3.6 deg, 19 angles over 64 deg).  The azimuth step is the
sine step, so the grid is at least as fine in ``sin(theta)`` everywhere in the field.

Leakage and per-frame normalisation (:func:`normalise_power`): range gates nearer than
:data:`LEAKAGE_RANGE_M` hold the TX-RX leakage (the sensor's and the simulator's
zero-Doppler spike in gate 0 and its range sidelobes); their power is replaced by the
frame's smallest power beyond them.  Each frame's map is then
``log10(P + floor)`` min-max normalised to [0, 1] over all gates and angles (``floor``
a millionth of the frame's largest power, so an empty cube stays finite; a flat map is
all zeros).  The logarithm keeps far targets (power falling as R^-4) rankable next to
near ones; min-max makes frames of different gain comparable.

BEV sampling (:func:`bev_sampler`, :func:`sample_bev`): each cell centre is expressed in
the radar's frame from the rig's radar pose (``x_m``, ``y_m``, ``yaw_deg`` in the LiDAR
frame; 2-D, as :func:`rdbev_data.eval.bands.cell_polar`), its range r gives the
fractional gate ``r / range_gate_m`` (gate i is centred on ``i * range_gate_m``, as the
sensor's and the simulator's range FFT place it) and its azimuth the fractional index
into the angle grid; the cell takes the bilinear interpolation of the normalised map
there.  Cells behind the radar, outside the HFOV or beyond the last gate get 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from .config import GridSpec, RadarConfig
from .errors import ConfigError, EvalError

__all__ = [
    "LEAKAGE_RANGE_M",
    "BeamformPlan",
    "BevSampler",
    "azimuth_grid",
    "beamform_frame",
    "beamform_plan",
    "bev_sampler",
    "check_rx_geometry",
    "leakage_gates",
    "normalise_power",
    "range_azimuth_power",
    "rx_calibration",
    "sample_bev",
    "steering_vectors",
]

LEAKAGE_RANGE_M = 1.0
"""Range gates nearer than this (from the radar) are treated as TX-RX leakage."""

_LOG_FLOOR = 1e-6


def check_rx_geometry(radar: RadarConfig, n_rx: int | None = None) -> np.ndarray:
    """float64 (n_rx,) ``radar.rx_positions_m``, checked to be usable for beamforming:
    one finite position per rx (``n_rx``, the cube's rx count, defaults to the rig's) and
    at least two distinct positions; otherwise one :class:`ConfigError` naming the field."""
    expected = radar.n_rx if n_rx is None else n_rx
    positions = np.asarray(radar.rx_positions_m, np.float64).reshape(-1)
    problem = None
    if positions.size == 0:
        problem = "is missing or empty"
    elif positions.size != expected:
        problem = f"has {positions.size} values for {expected} rx"
    elif not np.all(np.isfinite(positions)):
        problem = "holds a value that is not finite"
    elif np.ptp(positions) <= 0:
        problem = "spans no aperture (fewer than two distinct positions)"
    if problem is not None:
        raise ConfigError(
            f"radar.rx_positions_m = {tuple(radar.rx_positions_m)!r} {problem}: beamforming "
            f"needs the position (m, along the radar's y axis) of each of the {expected} rx; "
            "set it in the rig's [radar] section"
        )
    return positions


def rx_calibration(radar: RadarConfig) -> np.ndarray:
    """complex128 (n_rx,) receive-chain response ``g_n`` (ones without a calibration)."""
    gain = np.asarray(radar.rx_gain or (1.0,) * radar.n_rx, np.float64)
    phase = np.radians(np.asarray(radar.rx_phase_deg or (0.0,) * radar.n_rx, np.float64))
    return gain * np.exp(1j * phase)


def steering_vectors(radar: RadarConfig, azimuth_rad: np.ndarray) -> np.ndarray:
    """complex64 (K, n_rx) steering vectors ``a_n(theta) = g_n exp(+j 2 pi d_n sin(theta)
    / lambda)`` of azimuths ``azimuth_rad`` (K,) (radar frame, positive left)."""
    positions = check_rx_geometry(radar)
    u_y = np.sin(np.asarray(azimuth_rad, np.float64).reshape(-1))
    phase = 2 * np.pi * np.outer(u_y, positions) / radar.wavelength_m
    return (rx_calibration(radar)[None, :] * np.exp(1j * phase)).astype(np.complex64)


def azimuth_grid(radar: RadarConfig, oversample: int = 4) -> np.ndarray:
    """float64 (K,) azimuths (rad) uniform over the HFOV, ends included, with a step of
    the array's main-lobe width in ``sin(theta)`` divided by ``oversample`` (see the
    module docstring)."""
    if isinstance(oversample, bool) or not isinstance(oversample, int) or oversample < 1:
        raise EvalError(f"azimuth oversample = {oversample!r} must be an integer >= 1")
    positions = check_rx_geometry(radar)
    n = positions.size
    aperture_m = float(np.ptp(positions)) * n / (n - 1)
    step = radar.wavelength_m / aperture_m / oversample
    half = math.radians(radar.hfov_deg) / 2
    count = int(math.ceil(2 * half / step - 1e-9)) + 1
    return np.linspace(-half, half, count)


@numba.njit(cache=True, nogil=True, fastmath=True)
def _covariance(cube: np.ndarray, chirps: np.ndarray, out: np.ndarray) -> None:
    """out (R, n_rx, n_rx, 2) float64 += sum over ``chirps`` and Doppler of x x^H
    (upper triangle and diagonal; re, im) of an int16 cube (C, n_rx, R, D, 2).

    Exact whatever the summation order (products of int16 values and their sums over
    fewer than 2**22 snapshots are integers below 2**53), so ``fastmath`` may reorder
    the Doppler sums into SIMD lanes without changing a bit."""
    n_rx = cube.shape[1]
    n_range = cube.shape[2]
    n_doppler = cube.shape[3]
    # One range gate's snapshots de-interleaved, so the pair sums run over contiguous rows.
    xr = np.empty((n_rx, n_doppler), np.float64)
    xi = np.empty((n_rx, n_doppler), np.float64)
    for c in chirps:
        for r in range(n_range):
            for i in range(n_rx):
                for d in range(n_doppler):
                    xr[i, d] = cube[c, i, r, d, 0]
                    xi[i, d] = cube[c, i, r, d, 1]
            for i in range(n_rx):
                for j in range(i, n_rx):
                    re = 0.0
                    im = 0.0
                    for d in range(n_doppler):
                        # x_i conj(x_j)
                        re += xr[i, d] * xr[j, d] + xi[i, d] * xi[j, d]
                        im += xi[i, d] * xr[j, d] - xr[i, d] * xi[j, d]
                    out[r, i, j, 0] += re
                    out[r, i, j, 1] += im


@numba.njit(cache=True, nogil=True)
def _quadratic_power(cov: np.ndarray, sr: np.ndarray, si: np.ndarray, out: np.ndarray) -> None:
    """out (R, K) float32 = a_k^H S_r a_k from the upper triangle of ``cov``."""
    n_range = cov.shape[0]
    n_rx = cov.shape[1]
    n_angles = sr.shape[0]
    for r in range(n_range):
        for k in range(n_angles):
            total = 0.0
            for i in range(n_rx):
                total += (sr[k, i] * sr[k, i] + si[k, i] * si[k, i]) * cov[r, i, i, 0]
                for j in range(i + 1, n_rx):
                    # conj(a_i) S_ij a_j, doubled real part (S is Hermitian).
                    pr = sr[k, i] * sr[k, j] + si[k, i] * si[k, j]
                    pi = sr[k, i] * si[k, j] - si[k, i] * sr[k, j]
                    total += 2.0 * (pr * cov[r, i, j, 0] - pi * cov[r, i, j, 1])
            out[r, k] = max(total, 0.0)


def range_azimuth_power(
    cube: np.ndarray, steering: np.ndarray, chirps: Sequence[int]
) -> np.ndarray:
    """float32 (R, K) Bartlett power ``sum_c sum_d |a_k^H x[c, :, r, d]|^2`` of an int16
    cube (C, n_rx, R, D, 2) (last axis real, imaginary) over the chirp indices
    ``chirps`` and every Doppler bin, for steering vectors (K, n_rx)."""
    values = np.asarray(cube)
    steer = np.asarray(steering)
    if values.ndim != 5 or values.shape[-1] != 2:
        raise EvalError(f"cube shape {values.shape} is not (chirp, rx, range, doppler, 2)")
    if values.dtype != np.int16:
        raise EvalError(f"cube dtype {values.dtype} is not int16")
    if steer.ndim != 2 or steer.shape[1] != values.shape[1]:
        raise EvalError(
            f"steering shape {steer.shape} does not fit the cube's {values.shape[1]} rx"
        )
    index = np.asarray(list(chirps), np.int64)
    if index.size == 0 or index.min() < 0 or index.max() >= values.shape[0]:
        raise EvalError(
            f"chirp indices {list(chirps)!r} must be a non-empty subset of 0..{values.shape[0] - 1}"
        )
    n_rx, n_range = values.shape[1], values.shape[2]
    cov = np.zeros((n_range, n_rx, n_rx, 2), np.float64)
    _covariance(np.ascontiguousarray(values), index, cov)
    out = np.empty((n_range, steer.shape[0]), np.float32)
    _quadratic_power(
        cov,
        np.ascontiguousarray(steer.real, np.float64),
        np.ascontiguousarray(steer.imag, np.float64),
        out,
    )
    return out


def leakage_gates(radar: RadarConfig) -> int:
    """Number of leading range gates nearer than :data:`LEAKAGE_RANGE_M`."""
    return int(math.ceil(LEAKAGE_RANGE_M / radar.range_gate_m - 1e-9))


def normalise_power(power_ra: np.ndarray, n_leakage: int) -> np.ndarray:
    """float32 (R, K) per-frame normalised map of a Bartlett power map (R, K): the first
    ``n_leakage`` gates set to the smallest power beyond them, then ``log10(P + floor)``
    min-max normalised to [0, 1] (see the module docstring)."""
    power = np.asarray(power_ra, np.float64)
    if power.ndim != 2:
        raise EvalError(f"power map shape {power.shape} is not (range, azimuth)")
    cut = min(max(n_leakage, 0), power.shape[0])
    if cut:
        power = power.copy()
        power[:cut] = power[cut:].min() if cut < power.shape[0] else 0.0
    peak = float(power.max()) if power.size else 0.0
    if peak <= 0:
        return np.zeros(power.shape, np.float32)
    logp = np.log10(power + _LOG_FLOOR * peak)
    lo, span = float(logp.min()), float(logp.max() - logp.min())
    if span <= 0:
        return np.zeros(power.shape, np.float32)
    return np.clip((logp - lo) / span, 0.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class BevSampler:
    """Where each BEV cell reads the range x azimuth map.

    ``range_index`` and ``azimuth_index`` float64 (H, W): the fractional range gate and
    the fractional index into the angle grid of each cell centre, seen from the radar;
    ``inside`` bool (H, W): the cell lies in front of the radar, within the angle grid
    (the HFOV) and within the ``n_range`` gates; only those cells are sampled.  The map
    it reads is (``n_range``, ``n_azimuth``).  ``cells`` int64 (M,) are the flat indices
    of the inside cells, ``corner`` int64 (M,) the flat map index of each one's lower
    (gate, angle) neighbour and ``range_frac``, ``azimuth_frac`` float32 (M,) its
    bilinear weights, computed once so :func:`sample_bev` only gathers.
    """

    range_index: np.ndarray
    azimuth_index: np.ndarray
    inside: np.ndarray
    n_range: int
    n_azimuth: int
    cells: np.ndarray
    corner: np.ndarray
    range_frac: np.ndarray
    azimuth_frac: np.ndarray


def bev_sampler(
    grid: GridSpec, radar: RadarConfig, azimuth_rad: np.ndarray, n_range: int
) -> BevSampler:
    """The :class:`BevSampler` of ``grid`` for maps of ``n_range`` gates over the uniform
    angle grid ``azimuth_rad`` (K,), from the rig's radar pose (x, y, yaw)."""
    from .eval.bands import cell_polar

    angles = np.asarray(azimuth_rad, np.float64).reshape(-1)
    if angles.size < 2 or not np.all(np.diff(angles) > 0):
        raise EvalError("the angle grid must hold at least two increasing azimuths")
    step = float(angles[1] - angles[0])
    if not np.allclose(np.diff(angles), step, rtol=1e-6, atol=0.0):
        raise EvalError("the angle grid must be uniform (see azimuth_grid)")
    if n_range < 2:
        raise EvalError(f"n_range = {n_range!r}: the map needs at least two range gates")
    n_azimuth = int(angles.size)
    range_m, azimuth_deg = cell_polar(grid, radar)
    range_index = range_m / radar.range_gate_m
    tol = 1e-9  # the HFOV's edge angles themselves are inside
    azimuth_index = (np.radians(azimuth_deg) - angles[0]) / step
    inside = (
        (np.abs(azimuth_deg) < 90.0)
        & (azimuth_index >= -tol)
        & (azimuth_index <= n_azimuth - 1 + tol)
        & (range_index <= n_range - 1)
    )
    azimuth_index = np.clip(azimuth_index, 0.0, n_azimuth - 1.0)
    cells = np.flatnonzero(inside)
    r = range_index.reshape(-1)[cells]
    a = azimuth_index.reshape(-1)[cells]
    r0 = np.minimum(np.floor(r).astype(np.int64), n_range - 2)
    a0 = np.minimum(np.floor(a).astype(np.int64), n_azimuth - 2)
    corner = r0 * n_azimuth + a0
    weights = ((r - r0).astype(np.float32), (a - a0).astype(np.float32))
    return BevSampler(
        range_index, azimuth_index, inside, int(n_range), n_azimuth, cells, corner, *weights
    )


def sample_bev(power_ra: np.ndarray, sampler: BevSampler) -> np.ndarray:
    """float32 (H, W) bilinear interpolation of the map (R, K) at each cell's fractional
    (range gate, azimuth index); 0 where ``sampler.inside`` is false."""
    values = np.asarray(power_ra, np.float32)
    if values.shape != (sampler.n_range, sampler.n_azimuth):
        raise EvalError(
            f"map shape {values.shape} does not fit the sampler's "
            f"{(sampler.n_range, sampler.n_azimuth)}"
        )
    flat = values.reshape(-1)
    k, fr, fa = sampler.corner, sampler.range_frac, sampler.azimuth_frac
    step = sampler.n_azimuth
    near = flat[k] * (1 - fa) + flat[k + 1] * fa
    far = flat[k + step] * (1 - fa) + flat[k + step + 1] * fa
    out = np.zeros(sampler.inside.size, np.float32)
    out[sampler.cells] = near * (1 - fr) + far * fr
    return out.reshape(sampler.inside.shape)


@dataclass(frozen=True)
class BeamformPlan:
    """What :func:`beamform_frame` needs for every frame of one cube shape and grid:
    the chirp indices to sum, the steering vectors (K, n_rx) over ``azimuth_rad`` (K,),
    the number of leakage gates and the BEV sampler (made by :func:`beamform_plan`)."""

    chirps: tuple[int, ...]
    azimuth_rad: np.ndarray
    steering: np.ndarray
    n_leakage: int
    sampler: BevSampler


def beamform_plan(
    grid: GridSpec,
    radar: RadarConfig,
    cube_shape: Sequence[int],
    chirps: Sequence[int],
    oversample: int = 4,
) -> BeamformPlan:
    """The :class:`BeamformPlan` for cubes of ``cube_shape`` (C, n_rx, R, D, 2) on
    ``grid``; the cube's rx count must match ``radar.rx_positions_m`` (else a
    :class:`ConfigError` naming that field) and its chirp count the rig's labels."""
    shape = tuple(int(v) for v in cube_shape)
    if len(shape) != 5 or shape[-1] != 2:
        raise EvalError(f"cube shape {shape} is not (chirp, rx, range, doppler, 2)")
    if shape[0] != radar.n_chirps:
        raise ConfigError(
            f"radar.chirp_labels = {radar.chirp_labels!r} names {radar.n_chirps} chirps but "
            f"the cubes hold {shape[0]}; fix the rig's [radar] section"
        )
    check_rx_geometry(radar, shape[1])
    index = tuple(int(c) for c in chirps)
    if not index or min(index) < 0 or max(index) >= shape[0] or len(set(index)) != len(index):
        raise EvalError(f"chirp indices {list(index)!r} are not distinct indices 0..{shape[0] - 1}")
    angles = azimuth_grid(radar, oversample)
    return BeamformPlan(
        chirps=index,
        azimuth_rad=angles,
        steering=steering_vectors(radar, angles),
        n_leakage=leakage_gates(radar),
        sampler=bev_sampler(grid, radar, angles, shape[2]),
    )


def beamform_frame(cube: np.ndarray, plan: BeamformPlan) -> np.ndarray:
    """float32 (H, W) in [0, 1]: the normalised Bartlett map of one int16 cube
    (C, n_rx, R, D, 2) looked up at every BEV cell (0 outside the HFOV and range)."""
    power = range_azimuth_power(cube, plan.steering, plan.chirps)
    return sample_bev(normalise_power(power, plan.n_leakage), plan.sampler)
