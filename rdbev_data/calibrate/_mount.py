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

Maps: the single-TX chirp's Capon (minimum-variance) power ``1 / (a^H S_r^-1 a)``, with
``S_r`` the rx covariance of range gate r over the Doppler bins, on 8 direction sines
per main lobe.  Capon because the 8-rx delay-and-sum beam is 14 deg wide: its agreement
hardly changes when yaw and lateral offset trade against each other, and the search
slides along that ridge.  A moving radar sees its static world spread over Doppler, so
the covariance has the many snapshots Capon needs; a standing one sees it all in one
Doppler bin, where Capon's nulls misplace coherent echoes, so frames slower than
:data:`CAPON_MIN_SPEED_MPS` get delay-and-sum maps
(:func:`rdbev_data.beamform.range_azimuth_power`) and are used only when fewer than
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
changes with range, and near targets, sharpest in metres, dominate the agreement: the
best pose lies on a ridge (a small turn one way and a shift the other place them alike)
along which the agreement barely changes.  On the simulator's streets (five seeds) the
search slides down it consistently (yaw up to 0.5 deg to the right, y up to 0.14 m to
the left on 20 s drives), a bias the jackknife spread does not include.  Part of it is
the cut: the cells stop at the rig's field of view less a margin while the map runs on
to the field's edge, so structure that continues past the cut (parked cars along the
kerb) can be read further out at no loss.  Cutting the cells in each candidate pose's
own frame instead removed much of the lateral pull on those drives but favours poses
that take in bright cells, so it is not done.  What the data must hold: labelled,
occupied cells at several azimuths (three of the four quarters of the field of view) and
ranges (nearer and farther than 25 m), in at least :data:`MIN_FRAMES` frames; otherwise,
or when the jackknife spread is wider than :data:`MAX_YAW_SPREAD_DEG` /
:data:`MAX_OFFSET_SPREAD_M`, or the best pose lies on the edge of the search, there is
no estimate, only a reason.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..beamform import leakage_gates, range_azimuth_power, steering_vectors
from ..config import GridSpec, RadarConfig
from ._kernels import pose_agreement

__all__ = [
    "MAX_OFFSET_SPREAD_M",
    "MAX_YAW_SPREAD_DEG",
    "MIN_FRAMES",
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
_MIN_RANGE_M = 2.0
_SPLIT_RANGE_M = 25.0
_OVERSAMPLE = 8
_LOADING = 0.01
#: Frames slower than this (m/s) get delay-and-sum maps: standing, the static world
#: shares one Doppler bin, its echoes add coherently and Capon's nulls misplace them.
CAPON_MIN_SPEED_MPS = 1.0


class RadarMaps:
    """Range x direction-sine maps of cubes (dB above each gate's median), as the rig
    says the rx sit and with their order reversed."""

    def __init__(self, radar: RadarConfig, chirp: int) -> None:
        positions = np.asarray(radar.rx_positions_m, np.float64)
        n = positions.size
        aperture = float(np.ptp(positions)) * n / max(n - 1, 1)
        du = radar.wavelength_m / max(aperture, 1e-9) / _OVERSAMPLE
        u_max = math.sin(math.radians(min(radar.hfov_deg / 2, 89.0)))
        count = int(math.ceil(2 * u_max / du)) + 1
        self.sines = np.linspace(-u_max, u_max, count)
        self.du = float(self.sines[1] - self.sines[0])
        self.range_gate_m = radar.range_gate_m
        angles = np.arcsin(self.sines)
        mirrored = dataclasses.replace(
            radar,
            rx_positions_m=tuple(reversed(radar.rx_positions_m)),
            rx_gain=tuple(reversed(radar.rx_gain)),
            rx_phase_deg=tuple(reversed(radar.rx_phase_deg)),
        )
        self._steering = np.concatenate(
            [steering_vectors(radar, angles), steering_vectors(mirrored, angles)]
        )
        self._chirps = [chirp]
        self._leak = leakage_gates(radar)

    def maps(self, cube: np.ndarray, capon: bool) -> tuple[np.ndarray, np.ndarray]:
        """float32 (R, K) maps of one cube: (as the rig says, rx order reversed); Capon
        power when ``capon`` (a moving radar), else delay-and-sum."""
        k = self.sines.size
        if capon:
            power = self._capon(cube)
        else:
            power = range_azimuth_power(cube, self._steering, self._chirps).astype(np.float64)
        return self._excess_db(power[:, :k]), self._excess_db(power[:, k:])

    def _capon(self, cube: np.ndarray) -> np.ndarray:
        """float64 (R, 2K) Capon power ``1 / (a^H S_r^-1 a)`` with ``S_r`` the rx
        covariance of gate r over the chirp's Doppler bins, 1 % diagonal loading."""
        x = cube[self._chirps[0]].astype(np.float64)
        z = x[..., 0] + 1j * x[..., 1]  # (n_rx, R, D)
        n_rx = z.shape[0]
        cov = np.einsum("ird,jrd->rij", z, z.conj()) / max(z.shape[2], 1)
        level = np.real(np.trace(cov, axis1=1, axis2=2)) / n_rx
        cov += (_LOADING * level + 1e-9)[:, None, None] * np.eye(n_rx)[None]
        inverse = np.linalg.inv(cov)
        a = self._steering.astype(np.complex128)
        quadratic = np.einsum("ki,rij,kj->rk", a.conj(), inverse, a).real
        out: np.ndarray = 1.0 / np.maximum(quadratic, 1e-300)
        return out

    def _excess_db(self, power: np.ndarray) -> np.ndarray:
        floor = 1e-9 * max(float(power.max()), 1e-30)
        db = 10.0 * np.log10(power + floor)
        db -= np.median(db, axis=1, keepdims=True)
        db[: self._leak] = 0.0
        out: np.ndarray = db.astype(np.float32)
        return out


@dataclass(frozen=True)
class CellMask:
    """The label cells the search reads: inside the rig's field of view less a margin
    (so every candidate pose still sees them) and between 2 m and the radar's range.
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
    ``capon`` bool (F,) whether the maps are Capon's (a moving frame); ``block`` int64
    (F,) the jackknife stretch of each frame."""

    cells_xy: np.ndarray
    cell_frame: np.ndarray
    maps: np.ndarray
    mirrored_maps: np.ndarray
    dt_s: np.ndarray
    speed_mps: np.ndarray
    lateral_mps: np.ndarray
    yaw_rate_rps: np.ndarray
    capon: np.ndarray
    block: np.ndarray

    _PER_FRAME = (
        "maps",
        "mirrored_maps",
        "dt_s",
        "speed_mps",
        "lateral_mps",
        "yaw_rate_rps",
        "capon",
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
    """The frames with Capon maps when there are at least :data:`MIN_FRAMES` of them,
    else every frame (see the module docstring)."""
    moving = np.flatnonzero(samples.capon)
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
