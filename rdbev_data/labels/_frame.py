"""One frame's label grid: ground removal, binning, ray marching, HFOV, states.

:class:`FrameLabeler` holds what depends only on the grid, the rig and the label
configuration (bin table, HFOV mask, the arc of bins that can reach the HFOV) and
labels frames one after the other; :func:`label_frame` is the one-call form.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..config import GridSpec, LabelConfig, RadarConfig
from ..errors import LabelError
from ._ground import GroundModel, ground_model
from ._hfov import hfov_arc, hfov_mask
from ._kernels import BinTable, bin_table, compose_states, march_rays, ray_ends, scan_points

__all__ = ["FrameLabeler", "FrameLabels", "LabelCounters", "label_frame"]


@dataclass
class FrameLabels:
    """Everything one frame produced: ``states`` uint8 (H, W) and the masks behind it,
    ``occupied`` and ``observed`` uint8 (H, W) (``observed`` is only complete for bins that
    can reach the HFOV unless the labeler was made with ``hfov_only=False``), the ground
    rule used and ``counts`` (ground, non-ground, ignored, outside the bins used)."""

    states: np.ndarray
    occupied: np.ndarray
    observed: np.ndarray
    ground: GroundModel
    counts: np.ndarray


@dataclass
class LabelCounters:
    """Running totals over the frames a labeler saw (reported, never silently dropped)."""

    frames: int = 0
    points: int = 0
    ground_points: int = 0
    ignored_points: int = 0
    plane_fallbacks: int = 0

    def to_dict(self) -> dict[str, int]:
        return dict(self.__dict__)

    def add(self, other: LabelCounters) -> None:
        """Add the totals of ``other`` to these."""
        for name, value in other.to_dict().items():
            setattr(self, name, getattr(self, name) + value)


@dataclass
class FrameLabeler:
    """Labels frames on one grid for one rig radar and label configuration.

    ``hfov_mask`` reuses a precomputed mask (bool (H, W)); ``hfov_only`` (default True)
    skips the bins whose wedge meets no HFOV cell, which leaves every state unchanged
    (outside the HFOV the state is 0) and saves most of the work for a forward radar.
    """

    grid: GridSpec
    radar: RadarConfig
    config: LabelConfig = field(default_factory=LabelConfig)
    hfov_mask: np.ndarray | None = None
    hfov_only: bool = True
    counters: LabelCounters = field(default_factory=LabelCounters)

    def __post_init__(self) -> None:
        self.table: BinTable = bin_table(self.config.bin_deg)
        if self.hfov_mask is None:
            self.hfov_mask = _cached_hfov(self.grid, self.radar)
        mask = np.asarray(self.hfov_mask)
        if mask.shape != self.grid.shape:
            raise LabelError(
                f"hfov_mask has shape {mask.shape!r} but the grid at {self.grid.res_m!r} m is "
                f"{self.grid.shape!r}; pass the mask of this grid or none"
            )
        self.hfov: np.ndarray = np.ascontiguousarray(mask, dtype=np.bool_)
        self.hfov_mask = self.hfov
        arc = None
        if self.hfov_only:
            arc = _cached_arc(self.grid, self.config.bin_deg, self.hfov.tobytes())
        self.arc: tuple[int, int] = arc if arc is not None else (-1, -1)

    def label(self, points: np.ndarray) -> np.ndarray:
        """State grid uint8 (H, W) of one frame's ``points`` float32 (N, >=3)."""
        return self.label_detail(points).states

    def label_detail(self, points: np.ndarray) -> FrameLabels:
        """:meth:`label` with the intermediate masks and counts."""
        points = _check_points(points)
        ground = ground_model(points, self.config)
        occupied, bin_key, bin_cell, counts = scan_frame(
            points, ground, self.table, self.grid, self.arc
        )
        observed = observed_cells(bin_key, bin_cell, self.table, self.grid)
        states = compose_states(
            occupied, observed, self.hfov, self.config.occluded_occupied_observed
        )
        c = self.counters
        c.frames += 1
        c.points += int(points.shape[0])
        c.ground_points += int(counts[0])
        c.ignored_points += int(counts[2])
        c.plane_fallbacks += ground.method == "height-fallback"
        return FrameLabels(states, occupied, observed, ground, counts)


def scan_frame(
    points: np.ndarray,
    ground: GroundModel,
    table: BinTable,
    grid: GridSpec,
    arc: tuple[int, int] = (-1, -1),
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`scan_points` of one frame's ``points`` on ``grid``: ``occupied``,
    ``bin_key``, ``bin_cell``, ``counts``; ``arc`` the (first, last) bin used, (-1, -1)
    every bin."""
    plane, threshold = ground.plane, ground.threshold_m
    bcos, bsin = table.boundary_cos, table.boundary_sin
    first, last = arc
    x0, y0, res = grid.x_min_m, grid.y_min_m, grid.res_m
    height, width = grid.shape
    return scan_points(
        points, plane, threshold, bcos, bsin, first, last, x0, y0, res, height, width
    )


def observed_cells(
    bin_key: np.ndarray, bin_cell: np.ndarray, table: BinTable, grid: GridSpec
) -> np.ndarray:
    """Observed mask uint8 (H, W): each bin's ray (:func:`ray_ends` of :func:`scan_frame`'s
    ``bin_key``, ``bin_cell``) marched through ``grid``."""
    end_r2, end_cell = ray_ends(bin_key, bin_cell)
    ccos, csin = table.centre_cos, table.centre_sin
    x0, y0, res = grid.x_min_m, grid.y_min_m, grid.res_m
    height, width = grid.shape
    return march_rays(end_r2, end_cell, ccos, csin, x0, y0, res, height, width)


@lru_cache(maxsize=16)
def _cached_hfov(grid: GridSpec, radar: RadarConfig) -> np.ndarray:
    mask = hfov_mask(grid, radar)
    mask.setflags(write=False)
    return mask


@lru_cache(maxsize=16)
def _cached_arc(grid: GridSpec, bin_deg: float, mask_bytes: bytes) -> tuple[int, int] | None:
    mask = np.frombuffer(mask_bytes, dtype=np.bool_).reshape(grid.shape)
    return hfov_arc(grid, mask, bin_table(bin_deg))


@lru_cache(maxsize=16)
def _cached_labeler(grid: GridSpec, radar: RadarConfig, config: LabelConfig) -> FrameLabeler:
    return FrameLabeler(grid, radar, config)


def _check_points(points: np.ndarray) -> np.ndarray:
    if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] < 3:
        shape = getattr(points, "shape", None)
        raise LabelError(
            f"points must be an array (N, 4) of x, y, z, intensity; got shape {shape!r}"
        )
    if points.dtype.kind != "f" or points.dtype.itemsize not in (4, 8):
        raise LabelError(f"points must be float32 (or float64), got dtype {points.dtype.name!r}")
    if not points.dtype.isnative:
        points = points.astype(points.dtype.newbyteorder("="))
    return points


def label_frame(
    points: np.ndarray,
    grid: GridSpec,
    radar_cfg: RadarConfig,
    label_cfg: LabelConfig | None = None,
    hfov_mask: np.ndarray | None = None,
) -> np.ndarray:
    """State grid uint8 (H, W) of one frame (0 outside HFOV, 1 unknown, 2 free, 3 occupied).

    ``points`` float32 (N, 4) x, y, z, intensity in the LiDAR frame.  ``hfov_mask``
    reuses a precomputed :func:`~rdbev_data.labels.hfov_mask`; without it the mask (and
    the rest of the per-grid setup) is cached per (grid, radar, config).  For many
    frames a :class:`FrameLabeler` does the same without the cache lookup.
    """
    config = label_cfg if label_cfg is not None else LabelConfig()
    if hfov_mask is None:
        return _cached_labeler(grid, radar_cfg, config).label(points)
    return FrameLabeler(grid, radar_cfg, config, hfov_mask=hfov_mask).label(points)
