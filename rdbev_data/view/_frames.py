"""Frames of one sequence, read one at a time and turned into what a viewer shows.

:func:`open_view_source` checks the request (sequence, frame range, rx, predictions
stores against the dataset and the label grid) and returns a :class:`ViewSource`;
iterating it reads frame after frame from the dataset (one cube, one LiDAR scan, one
label grid and one probability grid per store at a time, so memory does not grow with
the sequence) and yields :class:`ViewFrame` records.  The range-azimuth map is
:mod:`rdbev_data.beamform`'s Bartlett power over all chirps and Doppler bins,
normalised per frame (:func:`~rdbev_data.beamform.normalise_power`) and sampled onto
the BEV grid (:func:`~rdbev_data.beamform.sample_bev`).  Display conventions follow
:mod:`rdbev_data.viz`: RD magnitude in dB relative to each chirp's peak with zero
Doppler centred, label colours :data:`rdbev_data.viz.STATE_COLOURS`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..beamform import (
    BevSampler,
    azimuth_grid,
    bev_sampler,
    leakage_gates,
    normalise_power,
    range_azimuth_power,
    sample_bev,
    steering_vectors,
)
from ..config import GridSpec, RadarConfig, format_res
from ..errors import ConfigError, EvalError
from ..eval import method_name, open_predictions
from ..store import CheckedArray, open_dataset
from ..viz import STATE_COLOURS
from ._errors import ViewError
from ._scene import ViewScene

__all__ = [
    "OUTSIDE_GRID",
    "POINT_COLOURS",
    "ViewFrame",
    "ViewSource",
    "colour_map_rgb",
    "open_view_source",
    "parse_frame_range",
    "point_cells",
    "rd_magnitude_db",
]

POINT_COLOURS = ("state", "height")
"""How LiDAR points are coloured: by the label state of their cell, or by height."""

OUTSIDE_GRID = 255
"""``ViewFrame.point_state`` of a point outside the BEV grid."""

_OUTSIDE_RGB = np.array([150, 150, 150], np.uint8)  # grey: black (outside HFOV) hides points
_HEIGHT_SPAN_M = 4.0  # height colours run from the ground to this far above it
_GRID_FIELDS = ("res_m", "x_min_m", "x_max_m", "y_min_m", "y_max_m")


@dataclass(frozen=True)
class ViewFrame:
    """One paired frame, ready to log.

    ``points_lidar`` float32 (N, 4) x, y, z, intensity in the LiDAR frame;
    ``point_state`` uint8 (N,) label state of each point's cell (:data:`OUTSIDE_GRID`
    outside the grid), None without labels; ``point_rgb`` uint8 (N, 3) their colours.
    ``state`` uint8 (H, W) label states (rows x, columns y, as stored), None without
    labels.  ``rd_db`` float32 (chirp, range, doppler) RD magnitude in dB relative to
    each chirp's peak, Doppler FFT-shifted (zero Doppler at column D // 2).
    ``range_azimuth`` float32 (range, K) beamformed power normalised to [0, 1] and
    ``power_bev`` float32 (H, W) that map sampled onto the BEV grid, None when not shown.
    ``predictions`` float32 (H, W) probabilities, one per store of the scene.
    """

    index: int
    radar_time_ns: int
    lidar_time_ns: int
    points_lidar: np.ndarray
    point_state: np.ndarray | None
    point_rgb: np.ndarray
    state: np.ndarray | None
    rd_db: np.ndarray
    range_azimuth: np.ndarray | None
    power_bev: np.ndarray | None
    predictions: tuple[np.ndarray, ...]

    @property
    def offset_ns(self) -> int:
        """Pairing offset, radar time minus LiDAR time (the index's ``offset_ns``)."""
        return self.radar_time_ns - self.lidar_time_ns


def parse_frame_range(text: str | None, n_frames: int) -> range:
    """``"A:B"`` (Python slice bounds, either may be empty, negatives count from the
    end) -> the frame indices it selects of ``n_frames``; None -> every frame."""
    if text is None:
        selected = range(n_frames)
    else:
        start, sep, stop = text.partition(":")
        bounds = (start.strip(), stop.strip())
        if not sep or not all(re.fullmatch(r"-?\d*", b) for b in bounds):
            raise ViewError(f"--frames {text!r} must look like A:B (e.g. 0:100, 50:, :-10)")
        selected = range(n_frames)[slice(*(int(b) if b else None for b in bounds))]
    if len(selected) == 0:
        raise ViewError(
            f"--frames {text!r} selects no frame of the {n_frames} in the sequence; "
            f"give A:B with 0 <= A < B <= {n_frames}"
        )
    return selected


def rd_magnitude_db(cube: np.ndarray, rx: int | None = None) -> np.ndarray:
    """float32 (chirp, range, doppler) RD magnitude in dB relative to each chirp's peak,
    Doppler FFT-shifted, of one rx or (``rx`` None) the mean magnitude over rx.

    ``cube`` is int16 (chirp, rx, range, doppler, 2) with the last axis (real, imag);
    for one rx each chirp equals :func:`rdbev_data.viz.rd_magnitude_db`.
    """
    z = cube.astype(np.float32)
    mag = np.hypot(z[..., 0], z[..., 1])
    mag = mag.mean(axis=1) if rx is None else mag[:, rx]
    db = 20.0 * np.log10(np.fft.fftshift(mag, axes=-1) + 1.0)
    return (db - db.max(axis=(1, 2), keepdims=True)).astype(np.float32)


def point_cells(points_lidar: np.ndarray, grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (int64 (N,)) of each point's grid cell, -1 for points outside."""
    rows = np.floor((points_lidar[:, 0] - grid.x_min_m) / grid.res_m)
    cols = np.floor((points_lidar[:, 1] - grid.y_min_m) / grid.res_m)
    inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
    return np.where(inside, rows, -1).astype(np.int64), np.where(inside, cols, -1).astype(np.int64)


def _colormap(name: str) -> Any:
    try:
        from matplotlib import colormaps
    except ImportError:
        raise ViewError("rdbev view needs the view extra: pip install 'rdbev-data[view]'") from None
    return colormaps[name]


def colour_map_rgb(values: np.ndarray, lo: float, hi: float, name: str) -> np.ndarray:
    """uint8 (..., 3) colours of ``values`` on matplotlib's colormap ``name`` over
    [lo, hi] (clipped)."""
    scaled = np.clip((np.asarray(values, np.float64) - lo) / (hi - lo), 0.0, 1.0)
    rgba: np.ndarray = _colormap(name)(scaled, bytes=True)
    return rgba[..., :3]


@dataclass(frozen=True)
class _Beamformer:
    """What the range-azimuth maps of a rig need, computed once."""

    steering: np.ndarray
    chirps: tuple[int, ...]
    n_leakage: int
    sampler: BevSampler

    @classmethod
    def for_rig(cls, radar: RadarConfig, grid: GridSpec) -> tuple[_Beamformer, np.ndarray]:
        """The beamformer and its azimuths (rad); :class:`ConfigError` when the rig's
        rx geometry cannot be beamformed."""
        azimuth = azimuth_grid(radar)
        steering = steering_vectors(radar, azimuth)
        sampler = bev_sampler(grid, radar, azimuth, radar.n_range)
        return cls(steering, tuple(range(radar.n_chirps)), leakage_gates(radar), sampler), azimuth

    def maps(self, cube: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(range, K) normalised power and its (H, W) BEV sampling."""
        power = normalise_power(
            range_azimuth_power(cube, self.steering, self.chirps), self.n_leakage
        )
        return power, sample_bev(power, self.sampler)


@dataclass(frozen=True)
class _Store:
    location: str
    name: str
    method: str
    probs: CheckedArray


class ViewSource:
    """The frames of one request; iterate for :class:`ViewFrame` records, one read at a
    time.  ``notes`` say what was left out of the request and why.  Build it with
    :func:`open_view_source`."""

    def __init__(
        self,
        scene: ViewScene,
        seq: Any,
        label_key: str | None,
        stores: Sequence[_Store],
        beamformer: _Beamformer | None,
        notes: Sequence[str] = (),
    ) -> None:
        self.scene = scene
        self._seq = seq
        self._label_key = label_key
        self._stores = tuple(stores)
        self._beamformer = beamformer
        self.notes = tuple(notes)

    def __len__(self) -> int:
        return len(self.scene.frames)

    def __iter__(self) -> Iterator[ViewFrame]:
        for i in self.scene.frames:
            yield self.read(i)

    def read(self, i: int) -> ViewFrame:
        """Frame ``i`` of the sequence."""
        scene, seq = self.scene, self._seq
        points = np.asarray(seq.points(i), np.float32)
        state = None
        if self._label_key is not None:
            state = np.asarray(seq.labels(self._label_key)[i], np.uint8)
        point_state, point_rgb = self._point_colours(points, state)
        cube = np.asarray(seq.cube(i))
        power, power_bev = (None, None) if self._beamformer is None else self._beamformer.maps(cube)
        return ViewFrame(
            index=int(i),
            radar_time_ns=int(seq.radar_time_ns[i]),
            lidar_time_ns=int(seq.lidar_time_ns[i]),
            points_lidar=points,
            point_state=point_state,
            point_rgb=point_rgb,
            state=state,
            rd_db=rd_magnitude_db(cube, scene.rx),
            range_azimuth=power,
            power_bev=power_bev,
            predictions=tuple(np.asarray(s.probs[i], np.float32) for s in self._stores),
        )

    def _point_colours(
        self, points: np.ndarray, state: np.ndarray | None
    ) -> tuple[np.ndarray | None, np.ndarray]:
        point_state = None
        if state is not None:
            rows, cols = point_cells(points, self.scene.grid)
            inside = rows >= 0
            point_state = np.full(points.shape[0], OUTSIDE_GRID, np.uint8)
            point_state[inside] = state[rows[inside], cols[inside]]
        if self.scene.point_colours == "state" and point_state is not None:
            rgb = np.empty((points.shape[0], 3), np.uint8)
            known = (point_state != OUTSIDE_GRID) & (point_state != 0)
            rgb[known] = STATE_COLOURS[point_state[known]]
            rgb[~known] = _OUTSIDE_RGB
            return point_state, rgb
        ground = self.scene.ground_z_m
        return point_state, colour_map_rgb(points[:, 2], ground, ground + _HEIGHT_SPAN_M, "viridis")


def open_view_source(
    dataset: str | Path | Any,
    sequence_id: str,
    *,
    frames: str | None = None,
    res: float = 0.5,
    preds: Sequence[str | Path] = (),
    rx: int | None = None,
    point_colours: str = "state",
    beamform: bool = True,
    storage_options: dict[str, Any] | None = None,
) -> ViewSource:
    """Check a view request against the dataset and open what it reads.

    ``dataset`` is a path, a URL (read through fsspec with ``storage_options``) or an
    opened :class:`~rdbev_data.store.Dataset`.  Labels at ``res`` are shown when the
    sequence has them (``ViewScene.labels`` says whether); each of ``preds`` must be a
    predictions store of this dataset at ``res`` holding the sequence.  With
    ``beamform`` the range-azimuth maps are computed, unless the rig's rx geometry
    cannot be beamformed (``ViewSource.notes`` says why they are left out).
    """
    if point_colours not in POINT_COLOURS:
        raise ViewError(f"point colours {point_colours!r} is not one of {POINT_COLOURS}")
    if not (isinstance(res, int | float) and math.isfinite(res) and 0 < res < 1000):
        raise ViewError(f"--res {res!r} must be a resolution in metres in (0, 1000), like 0.5")
    ds = (
        open_dataset(dataset, storage_options=storage_options)
        if isinstance(dataset, str | Path)
        else dataset
    )
    seq = ds.sequence(sequence_id)
    rig = ds.rig
    if rx is not None and not (isinstance(rx, int) and 0 <= rx < rig.radar.n_rx):
        raise ViewError(
            f"--rx {rx!r} is not an rx of the radar (0..{rig.radar.n_rx - 1}); "
            "leave it out for the mean over rx"
        )
    selected = parse_frame_range(frames, seq.n_frames)
    key = format_res(float(res))
    label_key = key if key in seq.label_resolutions() else None
    grid = _label_grid(seq, label_key, float(res))
    names = _unique_names([_store_name(p) for p in preds])
    stores = [
        _open_store(str(p), name, ds, seq, key, grid, storage_options)
        for p, name in zip(preds, names, strict=True)
    ]
    notes = []
    if point_colours == "state" and label_key is None:
        point_colours = "height"
        notes.append(
            f"no labels at {key} m in {seq.id!r}: label grid left out, points coloured by "
            f"height (build them with `rdbev labels DATASET --res {key}`)"
        )
    beamformer, azimuth = None, None
    if beamform:
        try:
            beamformer, azimuth = _Beamformer.for_rig(rig.radar, grid)
        except ConfigError as exc:
            notes.append(f"range-azimuth maps left out: {exc}")
    scene = ViewScene(
        dataset=ds.location,
        dataset_id=str(ds.dataset_id),
        sequence_id=seq.id,
        split=seq.split,
        frames=selected,
        rig=rig,
        grid=grid,
        labels=label_key is not None,
        prediction_names=tuple(names),
        prediction_methods=tuple(s.method for s in stores),
        rx=rx,
        point_colours=point_colours,
        azimuth_deg=None if azimuth is None else np.degrees(azimuth),
        toolkit_version=__version__,
    )
    return ViewSource(scene, seq, label_key, stores, beamformer, notes)


def _label_grid(seq: Any, label_key: str | None, res: float) -> GridSpec:
    """The grid the labels were built on (their record), else the default grid at ``res``."""
    if label_key is not None:
        recorded = seq.label_attrs(label_key).get("grid")
        if isinstance(recorded, dict) and all(k in recorded for k in _GRID_FIELDS):
            return GridSpec(**{k: float(recorded[k]) for k in _GRID_FIELDS})
    return GridSpec(res_m=res)


def _store_name(path: str | Path) -> str:
    stem = str(path).rstrip("/").rsplit("/", 1)[-1].removesuffix(".zarr")
    return re.sub(r"[^A-Za-z0-9_-]+", "_", stem) or "preds"


def _unique_names(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return out


def _open_store(
    location: str,
    name: str,
    ds: Any,
    seq: Any,
    key: str,
    grid: GridSpec,
    storage_options: dict[str, Any] | None,
) -> _Store:
    preds = open_predictions(location, storage_options)
    if preds.res != key:
        raise EvalError(
            f"{location}: predictions are for resolution {preds.res} m, not {key} m; "
            f"view with --res {preds.res}"
        )
    if preds.dataset_id != ds.dataset_id:
        raise EvalError(
            f"{location}: predictions were made for dataset {preds.dataset_id!r}, "
            f"but {ds.location} is dataset {ds.dataset_id!r}"
        )
    for field in _GRID_FIELDS:
        if getattr(preds.grid, field) != getattr(grid, field):
            raise EvalError(
                f"{location}: predictions grid has {field} = {getattr(preds.grid, field)!r}, "
                f"the labels grid {getattr(grid, field)!r}; predictions were made for another grid"
            )
    probs = preds.probs(seq.id)
    if tuple(probs.shape) != (seq.n_frames, *grid.shape):
        raise EvalError(
            f"{location}: sequence {seq.id!r} predictions have shape {tuple(probs.shape)}, "
            f"the dataset needs {(seq.n_frames, *grid.shape)}; rewrite the store"
        )
    return _Store(
        location,
        name,
        method_name(preds.producer),
        CheckedArray(probs, location, f"sequences/{seq.id}/prob"),
    )
