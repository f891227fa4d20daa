"""The radar's mount (yaw, x, y in the LiDAR frame): where its power meets LiDAR occupancy.

A radar map says how much power came from each range and direction of the radar; the
LiDAR labels say which BEV cells hold something.  Placed at its true pose, the radar's
strong returns fall on the occupied cells; placed wrongly, they smear beside them.  So
the mount is the pose that maximises the agreement

    A(yaw, x, y) = mean over frames of the mean of Q over the occupied cells

where Q is the map read at each occupied cell as seen from a radar at (x, y) turned by
yaw (bilinear in range gate and direction sine; :func:`._kernels.pose_agreement`), in dB
above the median of its range gate, so neither the fall of power with range nor the
frame's gain decides anything.  A yaw error turns every target about the radar, a
lateral error shifts near and far targets alike (targets at several ranges tell the two
apart), a forward error moves them in range.

Maps: where each echo came from.  A radar moving at speed v sees a static point at
direction theta from its travel close at ``v cos(theta)``, so at one range gate and one
Doppler bin the static world lies in at most two directions (either side of the travel),
and most range-Doppler cells above the noise hold a single echo.  The single-TX chirp's
8 rx phases of such a cell give its direction far more finely than the 14 deg beam: the
peak of the delay-and-sum response over the cell (8 search sines per main lobe,
parabolic in log power between them) is the maximum-likelihood direction of one echo.
A cell is placed when its power is :data:`_MIN_EXCESS_DB` above the frame's median cell
and its beam peak holds :data:`_MIN_COHERENCE` of its power across the rx (several
echoes of one cell share it out); the map is the placed cells' power at (gate, sine),
blurred by :data:`_BLUR_SINE` in sine and :data:`_BLUR_GATES` gates.  Maps of whole
gates (delay-and-sum or Capon over the gate's Doppler bins) blend every echo of a gate,
and their peaks lean toward bright neighbours: on the simulator's streets that moved
the best pose by tenths of a degree along the ridge described below.  Moving objects
are left out: only the static world's Doppler band is placed (range rates of static
clutter within :data:`_STATIC_BAND_DEG` of the boresight at the frame's radar speed,
:data:`_BAND_MARGIN_BINS` bins either side), since their LiDAR cells were scanned at
another instant than the radar's and ego motion does not move them.  A standing radar
sees its whole static world in one Doppler bin, where few cells hold one echo, so frames
slower than :data:`MOVING_MIN_SPEED_MPS` are used only when fewer than
:data:`MIN_FRAMES` frames moved.

Motion: the radar measured ``dt = t_radar - tau - t_lidar`` after the LiDAR scanned
(``tau`` the time offset found first, :mod:`._timing`), while the LiDAR moved ``v dt``
and turned ``omega dt`` (LiDAR odometry), so each frame's cells are moved into the
radar's instant before the search; a static world then agrees at any speed.

Search: a coarse grid (yaw over +-``yaw_range_deg`` at the rig's x, y; then x, y over
+-``offset_range_m`` at the best yaw; then yaw again) on up to 150 frames, then
Nelder-Mead on every frame (scipy).  The uncertainty is the jackknife over
consecutive stretches of frames (each left out once).  Mirrored rx: the same coarse
search on maps made with the rx order reversed; when those agree better, the data's
azimuth runs the other way round and the fine search uses them.

Occupancy seen by a roof LiDAR reaches over the tops of objects, while the radar sees
their faces, so the forward offset comes out a few centimetres long on simulated
streets.  Yaw and lateral offset are told apart only by how the targets' azimuth shift
changes with range: the best pose lies on a ridge (a small turn one way and a shift the
other place the targets alike) along which the agreement barely changes, so whatever
the radar and the LiDAR see differently moves the estimate along it.  On the
simulator's (right-hand) streets it moves mostly one way, the yaw to the right and y
to the left, a bias the jackknife spread does not include; the README's "Check your
rig" has the sizes.  Part of it is the cut: the cells stop at the rig's field of view
less a margin while the map runs on to the field's edge, so structure that continues
past the cut (parked cars along the kerb) can be read further out at no loss.  Cutting
the cells in each candidate pose's own frame instead favours poses that take in bright
cells, so it is not done.

What the data must hold: labelled, occupied cells at several azimuths (three of the
four quarters of the field of view) and ranges (nearer and farther than 25 m), in at
least :data:`MIN_FRAMES` frames; otherwise,
or when the jackknife spread is wider than :data:`MAX_YAW_SPREAD_DEG` /
:data:`MAX_OFFSET_SPREAD_M`, or the best pose lies on the edge of the search, there is
no estimate, only a reason.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..beamform import leakage_gates, steering_vectors
from ..config import GridSpec, RadarConfig
from ._kernels import pose_agreement

__all__ = [
    "MAX_OFFSET_SPREAD_M",
    "MAX_YAW_SPREAD_DEG",
    "MIN_FRAMES",
    "MOVING_MIN_SPEED_MPS",
    "CellMask",
    "MountFit",
    "MountSamples",
    "RadarMaps",
    "check_structure",
    "fit_mount",
    "mirror_test",
    "moving_frames",
]

MIN_FRAMES = 10
MAX_YAW_SPREAD_DEG = 1.0
MAX_OFFSET_SPREAD_M = 0.3
_COARSE_FRAMES = 150
_FOV_MARGIN_DEG = 7.0
#: Cells nearer than this are left out: there a 0.5 m cell spans 4 deg or more, and the
#: low radar and the roof LiDAR see an object from very different heights; on the
#: simulator's streets those cells pulled the lateral offset aside.
_MIN_RANGE_M = 8.0
_SPLIT_RANGE_M = 25.0
#: The radar maps (:class:`RadarMaps`): search sines per main lobe, map sines per
#: search sine; a cell is placed when its power is this far above the frame's median
#: cell (dB) and its beam peak holds this share of its power across the rx; each
#: placed cell is blurred by this (one sigma) in sine and in range gates.
_SEARCH_PER_LOBE = 8
_MAP_PER_SEARCH = 2
_MIN_EXCESS_DB = 10.0
_MIN_COHERENCE = 0.8
_BLUR_SINE = 0.01
_BLUR_GATES = 0.5
#: The static world's Doppler band: static clutter within this angle of the boresight,
#: widened by this many bins either side (the true mount may be a few degrees off).
_STATIC_BAND_DEG = 40.0
_BAND_MARGIN_BINS = 3
#: Frames slower than this (m/s) count as standing (:func:`moving_frames`): their
#: static world shares one Doppler bin, where few cells hold a single echo.
MOVING_MIN_SPEED_MPS = 1.0


class RadarMaps:
    """Range x direction-sine maps of cubes (dB above each gate's median), as the rig
    says the rx sit and with their order reversed: each range-Doppler cell that holds
    one echo, placed at that echo's direction (see the module docstring)."""

    def __init__(self, radar: RadarConfig, chirp: int) -> None:
        positions = np.asarray(radar.rx_positions_m, np.float64)
        n = positions.size
        aperture = float(np.ptp(positions)) * n / max(n - 1, 1)
        lobe = radar.wavelength_m / max(aperture, 1e-9)
        u_max = math.sin(math.radians(min(radar.hfov_deg / 2, 89.0)))
        count = int(math.ceil(2 * u_max / (lobe / _SEARCH_PER_LOBE))) + 1
        self._search = np.linspace(-u_max, u_max, count)
        self.sines = np.linspace(-u_max, u_max, _MAP_PER_SEARCH * (count - 1) + 1)
        self.du = float(self.sines[1] - self.sines[0])
        self.range_gate_m = radar.range_gate_m
        self.doppler_bin_mps = radar.doppler_bin_mps
        mirrored = dataclasses.replace(
            radar,
            rx_positions_m=tuple(reversed(radar.rx_positions_m)),
            rx_gain=tuple(reversed(radar.rx_gain)),
            rx_phase_deg=tuple(reversed(radar.rx_phase_deg)),
        )
        angles = np.arcsin(self._search)
        steering = np.concatenate(
            [steering_vectors(radar, angles), steering_vectors(mirrored, angles)]
        )
        self._steering_h = np.ascontiguousarray(steering.conj())
        self._norm = (np.abs(steering) ** 2).sum(1).astype(np.float64)
        self._chirp = chirp
        self._leak = leakage_gates(radar)

    def maps(self, cube: np.ndarray, speed_mps: float | None) -> tuple[np.ndarray, np.ndarray]:
        """float32 (R, K) maps of one int16 cube: (as the rig says, rx order reversed).
        ``speed_mps`` the radar's speed along its boresight when known: the cells off
        the static world's Doppler band are then left out; None keeps every cell."""
        x = np.asarray(cube[self._chirp], np.float32)
        n_rx, n_range, n_doppler = x.shape[:3]
        z = (x[..., 0] + 1j * x[..., 1]).astype(np.complex64).reshape(n_rx, -1)
        power = (z.real**2 + z.imag**2).sum(0, dtype=np.float64)
        noise = max(float(np.median(power)), 1e-12)
        cells = np.flatnonzero(power > noise * 10.0 ** (_MIN_EXCESS_DB / 10.0))
        cells = cells[cells // n_doppler >= self._leak]
        if speed_mps is not None:
            cells = cells[np.isin(cells % n_doppler, self.static_bins(speed_mps, n_doppler))]
        response = np.abs(self._steering_h @ z[:, cells]) ** 2  # (2K, n)
        k = self._search.size
        shape = (n_range, n_doppler)
        return (
            self._placed(response[:k], self._norm[:k], cells, power, noise, shape),
            self._placed(response[k:], self._norm[k:], cells, power, noise, shape),
        )

    def static_bins(self, speed_mps: float, n_doppler: int) -> np.ndarray:
        """int64 Doppler bins of the static world for a radar moving at ``speed_mps``
        along its boresight: range rates ``-v cos(theta)`` for theta within
        :data:`_STATIC_BAND_DEG`, :data:`_BAND_MARGIN_BINS` either side (folded as the
        sensor folds them, approaching targets in the low positive bins)."""
        edge = math.cos(math.radians(_STATIC_BAND_DEG))
        ends = sorted((speed_mps / self.doppler_bin_mps, speed_mps * edge / self.doppler_bin_mps))
        lo = math.floor(ends[0]) - _BAND_MARGIN_BINS
        hi = math.ceil(ends[1]) + _BAND_MARGIN_BINS
        return np.unique(np.arange(lo, hi + 1) % n_doppler)

    def _placed(
        self,
        response: np.ndarray,
        norm: np.ndarray,
        cells: np.ndarray,
        power: np.ndarray,
        noise: float,
        shape: tuple[int, int],
    ) -> np.ndarray:
        """The map of the cells whose beam peak holds :data:`_MIN_COHERENCE` of their
        power: each cell's power at its gate and its peak's sine (parabolic in log
        power between the search sines), blurred, in dB above each gate's median."""
        from scipy.ndimage import gaussian_filter

        n_search = response.shape[0]
        peak = np.argmax(response, 0)
        index = np.arange(cells.size)
        top = response[peak, index]
        keep = (top >= _MIN_COHERENCE * norm[peak] * power[cells]) & (peak > 0)
        keep &= peak < n_search - 1
        peak, index, cells = peak[keep], index[keep], cells[keep]
        left = np.log(response[peak - 1, index] + 1e-30)
        centre = np.log(response[peak, index] + 1e-30)
        right = np.log(response[peak + 1, index] + 1e-30)
        curve = left - 2.0 * centre + right
        safe = np.where(curve < 0, curve, -1.0)
        shift = np.where(curve < 0, np.clip(0.5 * (left - right) / safe, -0.5, 0.5), 0.0)
        position = (peak + shift) * _MAP_PER_SEARCH  # fractional index into self.sines
        k0 = np.clip(np.floor(position).astype(np.int64), 0, self.sines.size - 2)
        frac = np.clip(position - k0, 0.0, 1.0)
        gate = cells // shape[1]
        out = np.zeros((shape[0], self.sines.size), np.float64)
        np.add.at(out, (gate, k0), power[cells] * (1.0 - frac))
        np.add.at(out, (gate, k0 + 1), power[cells] * frac)
        out = gaussian_filter(out, (_BLUR_GATES, _BLUR_SINE / self.du), mode="constant")
        db = 10.0 * np.log10(out + noise)
        db -= np.median(db, axis=1, keepdims=True)
        db[: self._leak] = 0.0
        result: np.ndarray = db.astype(np.float32)
        return result


@dataclass(frozen=True)
class CellMask:
    """The label cells the search reads: inside the rig's field of view less a margin
    (so every candidate pose still sees them) and between :data:`_MIN_RANGE_M` and the
    radar's range.
    ``xy`` float64 (H, W, 2) cell centres (LiDAR frame), ``inside`` bool (H, W)."""

    xy: np.ndarray
    inside: np.ndarray

    @staticmethod
    def build(grid: GridSpec, radar: RadarConfig, offset_range_m: float) -> CellMask:
        height, width = grid.shape
        x = grid.x_min_m + (np.arange(height) + 0.5) * grid.res_m
        y = grid.y_min_m + (np.arange(width) + 0.5) * grid.res_m
        gx, gy = np.meshgrid(x, y, indexing="ij")
        yaw = math.radians(radar.yaw_deg)
        dx, dy = gx - radar.x_m, gy - radar.y_m
        forward = math.cos(yaw) * dx + math.sin(yaw) * dy
        left = -math.sin(yaw) * dx + math.cos(yaw) * dy
        r = np.hypot(forward, left)
        azimuth = np.degrees(np.arctan2(left, forward))
        far = (radar.n_range - 2) * radar.range_gate_m - 2 * offset_range_m
        inside = (
            (forward > 0)
            & (np.abs(azimuth) <= radar.hfov_deg / 2 - _FOV_MARGIN_DEG)
            & (r >= _MIN_RANGE_M)
            & (r <= far)
        )
        return CellMask(np.stack([gx, gy], -1), inside)

    def cells(self, state: np.ndarray) -> np.ndarray:
        """float64 (n, 2) centres of the occupied cells of one label state grid."""
        occupied: np.ndarray = self.xy[self.inside & (state == 3)]
        return occupied


@dataclass
class MountSamples:
    """What the mount search reads, for F frames and N occupied cells.

    ``cells_xy`` float64 (N, 2) occupied cell centres (LiDAR frame at the LiDAR's
    instant) and ``cell_frame`` int64 (N,) their frame; ``maps`` / ``mirrored_maps``
    float32 (F, R, K) (see :class:`RadarMaps`); ``dt_s`` (F,) radar stamp minus LiDAR
    stamp (before the time offset), ``speed_mps``, ``lateral_mps`` and ``yaw_rate_rps``
    (F,) the LiDAR's velocity (along its x and y axes) and yaw rate at the frame;
    ``moving`` bool (F,) whether the radar moved (:data:`MOVING_MIN_SPEED_MPS`);
    ``block`` int64 (F,) the jackknife stretch of each frame."""

    cells_xy: np.ndarray
    cell_frame: np.ndarray
    maps: np.ndarray
    mirrored_maps: np.ndarray
    dt_s: np.ndarray
    speed_mps: np.ndarray
    lateral_mps: np.ndarray
    yaw_rate_rps: np.ndarray
    moving: np.ndarray
    block: np.ndarray

    _PER_FRAME = (
        "maps",
        "mirrored_maps",
        "dt_s",
        "speed_mps",
        "lateral_mps",
        "yaw_rate_rps",
        "moving",
        "block",
    )

    @property
    def n_frames(self) -> int:
        return int(self.maps.shape[0])

    def subset(self, frames: np.ndarray) -> MountSamples:
        """The samples of ``frames`` (sorted indices), renumbered from 0."""
        renumber = np.full(self.n_frames, -1, np.int64)
        renumber[frames] = np.arange(len(frames))
        keep = renumber[self.cell_frame] >= 0
        return MountSamples(
            self.cells_xy[keep],
            renumber[self.cell_frame[keep]],
            *(getattr(self, name)[frames] for name in self._PER_FRAME),
        )

    @staticmethod
    def concat(parts: list[MountSamples]) -> MountSamples:
        """One sample set of several (frames renumbered, blocks kept apart)."""
        frame_base = np.cumsum([0] + [p.n_frames for p in parts])
        block_base = np.cumsum([0] + [int(p.block.max()) + 1 if p.n_frames else 0 for p in parts])
        per_frame = {
            name: np.concatenate([getattr(p, name) for p in parts])
            for name in MountSamples._PER_FRAME
        }
        per_frame["block"] = np.concatenate(
            [p.block + b for p, b in zip(parts, block_base, strict=False)]
        )
        return MountSamples(
            np.concatenate([p.cells_xy for p in parts]),
            np.concatenate([p.cell_frame + b for p, b in zip(parts, frame_base, strict=False)]),
            **per_frame,
        )


@dataclass(frozen=True)
class MountFit:
    """The mount found: ``yaw_deg``, ``x_m``, ``y_m`` (LiDAR frame) with jackknife
    ``*_uncertainty``, or None for all with ``reason``; ``mirrored`` when the rx-reversed
    maps agree better; the ``agreement`` (dB, :func:`fit_mount`) at the estimate and at
    the rig's pose."""

    yaw_deg: float | None
    x_m: float | None
    y_m: float | None
    yaw_uncertainty_deg: float | None
    x_uncertainty_m: float | None
    y_uncertainty_m: float | None
    mirrored: bool | None
    agreement_db: float | None
    rig_agreement_db: float | None
    frames: int
    reason: str = ""

    @staticmethod
    def insufficient(frames: int, reason: str, mirrored: bool | None = None) -> MountFit:
        return MountFit(None, None, None, None, None, None, mirrored, None, None, frames, reason)


class _Problem:
    """The agreement of a pose over a chosen set of frames, cells moved to the radar's
    instant: each frame's occupied cells weigh 1 / (frames x its cells)."""

    def __init__(
        self, samples: MountSamples, tau_s: float, frames: np.ndarray, maps: np.ndarray
    ) -> None:
        keep = np.isin(samples.cell_frame, frames)
        frame = samples.cell_frame[keep]
        count = np.bincount(frame, minlength=samples.n_frames).astype(np.float64)
        self.xy = np.ascontiguousarray(
            _to_radar_instant(samples, samples.cells_xy[keep], frame, tau_s)
        )
        self.frame = frame.astype(np.int64)
        self.weight = 1.0 / (len(frames) * count[frame])
        self.maps = maps

    def agreement(self, yaw_deg: float, x_m: float, y_m: float, grid: RadarMaps) -> float:
        return float(
            pose_agreement(
                self.xy,
                self.frame,
                self.weight,
                self.maps,
                math.radians(yaw_deg),
                x_m,
                y_m,
                grid.range_gate_m,
                float(grid.sines[0]),
                grid.du,
            )
        )


def _to_radar_instant(
    samples: MountSamples, xy: np.ndarray, frame: np.ndarray, tau_s: float
) -> np.ndarray:
    """Cell centres moved from the LiDAR's instant to the radar's: the LiDAR moved
    ``v dt`` and turned ``omega dt`` in between."""
    dt = samples.dt_s[frame] - tau_s
    turn = samples.yaw_rate_rps[frame] * dt
    dx = xy[:, 0] - samples.speed_mps[frame] * dt
    dy = xy[:, 1] - samples.lateral_mps[frame] * dt
    c, s = np.cos(turn), np.sin(turn)
    return np.stack([c * dx + s * dy, -s * dx + c * dy], 1)


def _structure_reason(samples: MountSamples, frames: np.ndarray, radar: RadarConfig) -> str:
    """Why the occupied cells cannot pin a pose down ('' when they can)."""
    keep = np.isin(samples.cell_frame, frames)
    xy = samples.cells_xy[keep]
    if len(xy) < 400:
        return "too few occupied cells in the labels"
    dx, dy = xy[:, 0] - radar.x_m, xy[:, 1] - radar.y_m
    yaw = math.radians(radar.yaw_deg)
    forward = math.cos(yaw) * dx + math.sin(yaw) * dy
    left = -math.sin(yaw) * dx + math.cos(yaw) * dy
    azimuth = np.degrees(np.arctan2(left, forward))
    half = radar.hfov_deg / 2 - _FOV_MARGIN_DEG
    quarters = np.clip(((azimuth + half) / (2 * half) * 4).astype(np.int64), 0, 3)
    counts = np.bincount(quarters, minlength=4)
    if np.count_nonzero(counts >= 10) < 3:
        return "occupied cells at too few azimuths (needs structure across the field of view)"
    r = np.hypot(dx, dy)
    if (r < _SPLIT_RANGE_M).sum() < 10 or (r >= _SPLIT_RANGE_M).sum() < 10:
        return "occupied cells at too few ranges (needs structure nearer and farther than 25 m)"
    return ""


def _coarse(
    problem: _Problem,
    radar: RadarConfig,
    grid: RadarMaps,
    yaw_range_deg: float,
    offset_range_m: float,
) -> tuple[float, float, float, float]:
    """(agreement, yaw, x, y) of the best grid pose."""

    def value(yaw: float, x: float, y: float) -> float:
        return problem.agreement(yaw, x, y, grid)

    x0, y0 = radar.x_m, radar.y_m
    yaws = radar.yaw_deg + np.arange(-yaw_range_deg, yaw_range_deg + 1e-9, 0.5)
    yaw = float(max(yaws, key=lambda a: value(float(a), x0, y0)))
    offsets = np.arange(-offset_range_m, offset_range_m + 1e-9, 0.2)
    best = max(
        ((value(yaw, x0 + dx, y0 + dy), x0 + dx, y0 + dy) for dx in offsets for dy in offsets),
        key=lambda t: t[0],
    )
    x, y = float(best[1]), float(best[2])
    yaws = yaw + np.arange(-1.0, 1.0 + 1e-9, 0.25)
    yaw = float(max(yaws, key=lambda a: value(float(a), x, y)))
    return value(yaw, x, y), yaw, x, y


def _refine(
    problem: _Problem,
    grid: RadarMaps,
    start: tuple[float, float, float],
    steps: tuple[float, float, float],
    max_evals: int,
) -> tuple[float, float, float, float]:
    """(agreement, yaw, x, y) after Nelder-Mead from ``start`` (scipy), in units of
    ``steps``."""
    from scipy.optimize import minimize

    scale = np.asarray(steps)
    origin = np.asarray(start)

    def cost(z: np.ndarray) -> float:
        yaw, x, y = origin + z * scale
        return -problem.agreement(float(yaw), float(x), float(y), grid)

    result = minimize(
        cost,
        np.zeros(3),
        method="Nelder-Mead",
        options={
            "initial_simplex": np.vstack([np.zeros(3), np.eye(3)]),
            "xatol": 0.02,
            "fatol": 1e-7,
            "maxfev": max_evals,
        },
    )
    yaw, x, y = origin + result.x * scale
    return -float(result.fun), float(yaw), float(x), float(y)


def _subset(n: int) -> np.ndarray:
    every = np.arange(n)
    return every if n <= _COARSE_FRAMES else np.linspace(0, n - 1, _COARSE_FRAMES).astype(np.int64)


def check_structure(samples: MountSamples, radar: RadarConfig) -> str:
    """Why the samples cannot pin a mount down ('' when they can)."""
    n = samples.n_frames
    if n < MIN_FRAMES:
        return f"too few labelled frames ({n} < {MIN_FRAMES})"
    return _structure_reason(samples, np.arange(n), radar)


def mirror_test(
    samples: MountSamples,
    radar: RadarConfig,
    grid: RadarMaps,
    tau_s: float,
    *,
    yaw_range_deg: float = 5.0,
    offset_range_m: float = 1.0,
) -> tuple[bool, tuple[float, float, float]]:
    """Whether the rx-reversed maps agree better (coarse search of both on up to 150
    frames), and the better coarse pose (yaw, x, y)."""
    subset = _subset(samples.n_frames)
    plain = _coarse(
        _Problem(samples, tau_s, subset, samples.maps), radar, grid, yaw_range_deg, offset_range_m
    )
    flipped = _coarse(
        _Problem(samples, tau_s, subset, samples.mirrored_maps),
        radar,
        grid,
        yaw_range_deg,
        offset_range_m,
    )
    mirrored = flipped[0] > plain[0]
    best = flipped if mirrored else plain
    return mirrored, (best[1], best[2], best[3])


def moving_frames(samples: MountSamples) -> MountSamples:
    """The frames in which the radar moved when there are at least :data:`MIN_FRAMES`
    of them, else every frame (see the module docstring)."""
    moving = np.flatnonzero(samples.moving)
    return samples.subset(moving) if moving.size >= MIN_FRAMES else samples


def fit_mount(
    samples: MountSamples,
    radar: RadarConfig,
    grid: RadarMaps,
    tau_s: float,
    mirrored: bool,
    start: tuple[float, float, float],
    *,
    yaw_range_deg: float = 5.0,
    offset_range_m: float = 1.0,
) -> MountFit:
    """The mount of ``radar`` (the rig's, the search's centre) that best explains the
    samples (see the module docstring), searched from the coarse pose ``start`` on the
    maps ``mirrored`` says; ``tau_s`` the time offset left in the stamps."""
    n = samples.n_frames
    every = np.arange(n)
    why = check_structure(samples, radar)
    if why:
        return MountFit.insufficient(n, why, mirrored)
    maps = samples.mirrored_maps if mirrored else samples.maps
    full = _Problem(samples, tau_s, every, maps)
    best = _refine(full, grid, start, (0.5, 0.15, 0.15), 200)
    rig_agreement = full.agreement(radar.yaw_deg, radar.x_m, radar.y_m, grid)
    yaw, x, y = best[1:]
    if (
        abs(yaw - radar.yaw_deg) > yaw_range_deg + 0.5
        or abs(x - radar.x_m) > offset_range_m + 0.2
        or abs(y - radar.y_m) > offset_range_m + 0.2
    ):
        return MountFit.insufficient(n, "the best pose lies on the edge of the search", mirrored)
    blocks = np.unique(samples.block)
    if blocks.size < 3:
        return MountFit.insufficient(n, "too few stretches of frames to judge the spread", mirrored)
    leave_out = []
    for b in blocks:
        part = _Problem(samples, tau_s, every[samples.block != b], maps)
        leave_out.append(_refine(part, grid, (yaw, x, y), (0.2, 0.05, 0.05), 80)[1:])
    spread = np.asarray(leave_out)
    k = blocks.size
    sigma = np.sqrt((k - 1) / k * ((spread - spread.mean(0)) ** 2).sum(0))
    if sigma[0] > MAX_YAW_SPREAD_DEG or max(sigma[1], sigma[2]) > MAX_OFFSET_SPREAD_M:
        return MountFit.insufficient(
            n,
            f"the estimate is not stable across the frames (spread yaw {sigma[0]:.2f} deg, "
            f"x {sigma[1]:.2f} m, y {sigma[2]:.2f} m)",
            mirrored,
        )
    return MountFit(
        yaw,
        x,
        y,
        float(sigma[0]),
        float(sigma[1]),
        float(sigma[2]),
        mirrored,
        best[0],
        rig_agreement,
        n,
    )
