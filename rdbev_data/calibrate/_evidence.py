"""One sequence's evidence for calibration: speeds, radar maps and labelled cells.

:func:`sequence_evidence` is the per-sequence task of ``rdbev calibrate`` (one executor
task, like ``rdbev labels``): one pass over the frames reads each cube, LiDAR scan and
label grid and registers the scan on the previous one (:mod:`._odometry`).  Each cube's
Doppler x azimuth spectrum (:mod:`._doppler`) gives the radar's speed, searched around
the LiDAR's at the frame's time as soon as the LiDAR's intervals reach it (a spectrum
waits a frame or two, so memory does not grow with the sequence).  For the mount it
keeps, of every frame or of every ``mount_stride``-th one
(:data:`._run.MOUNT_FRAME_BUDGET`), the range x direction maps (:mod:`._mount`: the
echoes of the static world's Doppler band, placed where they came from; the band from
the radar's speed, its fold from the LiDAR's) and the occupied cells.  Nothing is
written.
"""

from __future__ import annotations

import collections
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import GridSpec, RadarConfig
from ._doppler import DopplerSpeed, single_tx_chirp
from ._mount import MOVING_MIN_SPEED_MPS, CellMask, MountSamples, RadarMaps
from ._odometry import LidarMotion, ScanRegistration

__all__ = ["SequenceEvidence", "grid_of", "sequence_evidence"]

ProgressFn = Callable[[str, int, int], None]
# Frames per jackknife stretch of the mount search.
_BLOCK_FRAMES = 12


@dataclass(frozen=True)
class SequenceEvidence:
    """What one sequence tells about the rig (times in int64 ns, LiDAR clock).

    ``radar_time_ns`` / ``radar_speed_mps`` (n,) per frame (NaN without a LiDAR speed to
    start from); ``lidar`` the scan-to-scan ego motion; ``mount`` the search samples.
    """

    seq_id: str
    frames: int
    radar_time_ns: np.ndarray
    radar_speed_mps: np.ndarray
    lidar: LidarMotion
    mount: MountSamples


def grid_of(attrs: dict[str, Any]) -> GridSpec:
    """The BEV grid of a label record."""
    grid = attrs.get("grid", {})
    return GridSpec(
        res_m=float(grid["res_m"]),
        x_min_m=float(grid["x_min_m"]),
        x_max_m=float(grid["x_max_m"]),
        y_min_m=float(grid["y_min_m"]),
        y_max_m=float(grid["y_max_m"]),
    )


def _at(times_ns: np.ndarray, motion: LidarMotion, values: np.ndarray) -> np.ndarray:
    if len(motion) == 0:
        return np.zeros(len(times_ns))
    if len(motion) == 1:
        return np.full(len(times_ns), float(values[0]))
    out: np.ndarray = np.interp(
        times_ns.astype(np.float64), motion.time_ns.astype(np.float64), values
    )
    return out


def sequence_evidence(
    location: str,
    seq_id: str,
    res_key: str,
    radar: RadarConfig,
    offset_range_m: float,
    storage_options: dict[str, Any] | None = None,
    mount_stride: int = 1,
    progress: ProgressFn | None = None,
) -> SequenceEvidence:
    """Gather one sequence's evidence (a top-level function, so processes can run it):
    every frame's radar speed and LiDAR motion, and the mount's maps and cells of every
    ``mount_stride``-th frame (frames 0, stride, 2 stride, ...)."""
    from ..store import open_dataset

    reader = open_dataset(location, storage_options).sequence(seq_id)
    labels = reader.labels(res_key)
    grid = grid_of(reader.label_attrs(res_key))
    mask = CellMask.build(grid, radar, offset_range_m)
    doppler = DopplerSpeed(radar)
    maps = RadarMaps(radar, single_tx_chirp(radar))
    registration = ScanRegistration()
    radar_ns = np.asarray(reader.radar_time_ns, np.int64)
    lidar_ns = np.asarray(reader.lidar_time_ns, np.int64)
    n = reader.n_frames
    stride = max(int(mount_stride), 1)
    kept = np.arange(0, n, stride)
    speeds = np.full(n, np.nan)
    # Spectra wait here until the LiDAR's intervals reach their frame's time, which then
    # fixes the prior their speed is searched around: a few frames, not the sequence.
    waiting: collections.deque[tuple[int, np.ndarray]] = collections.deque()
    plain, mirrored, moved = [], [], []
    cells, cell_frame = [], []
    for i in range(n):
        cube = reader.cube(i)
        spectrum = doppler.spectrum(cube)
        registration.add(
            reader.points(i),
            int(lidar_ns[i]),
            functools.partial(doppler.speed_score, spectrum),
        )
        waiting.append((i, spectrum))
        while waiting and registration.covers(int(radar_ns[waiting[0][0]])):
            _radar_speed(waiting.popleft(), registration, radar_ns, doppler, speeds)
        if i % stride == 0:
            # The speed over the last scan interval says whether the radar moved, and
            # sets the fold of the radar's own speed, which places the static world's
            # Doppler band.
            lidar_speed = registration.last_speed_mps
            moved.append(abs(lidar_speed) >= MOVING_MIN_SPEED_MPS)
            speed = doppler.best_speed(spectrum, lidar_speed) if i > 0 else None
            a, b = maps.maps(cube, speed)
            plain.append(a)
            mirrored.append(b)
            occupied = mask.cells(np.asarray(labels[i]))
            cells.append(occupied)
            cell_frame.append(np.full(len(occupied), len(plain) - 1, np.int64))
        if progress is not None:
            progress(seq_id, i + 1, n)
    while waiting:
        _radar_speed(waiting.popleft(), registration, radar_ns, doppler, speeds)
    motion = registration.motion()
    m = kept.size
    empty_map = np.zeros((0, radar.n_range, maps.sines.size), np.float32)
    samples = MountSamples(
        cells_xy=np.concatenate(cells) if m else np.zeros((0, 2)),
        cell_frame=np.concatenate(cell_frame) if m else np.zeros(0, np.int64),
        maps=np.stack(plain) if m else empty_map,
        mirrored_maps=np.stack(mirrored) if m else empty_map,
        dt_s=(radar_ns[kept] - lidar_ns[kept]).astype(np.float64) * 1e-9,
        speed_mps=_at(lidar_ns[kept], motion, motion.speed_mps),
        lateral_mps=_at(lidar_ns[kept], motion, motion.lateral_mps),
        yaw_rate_rps=_at(lidar_ns[kept], motion, motion.yaw_rate_rps),
        moving=np.asarray(moved, bool),
        block=np.arange(m, dtype=np.int64) // _BLOCK_FRAMES,
    )
    return SequenceEvidence(seq_id, n, radar_ns, speeds, motion, samples)


def _radar_speed(
    item: tuple[int, np.ndarray],
    registration: ScanRegistration,
    radar_ns: np.ndarray,
    doppler: DopplerSpeed,
    speeds: np.ndarray,
) -> None:
    """Frame ``item[0]``'s radar speed from its spectrum, searched around the LiDAR's
    speed at the frame's time (NaN while the LiDAR has none)."""
    i, spectrum = item
    prior = registration.speed_at(int(radar_ns[i]))
    if prior is not None:
        speeds[i] = doppler.best_speed(spectrum, prior)
