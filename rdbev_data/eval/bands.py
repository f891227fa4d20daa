"""Evaluation bands: range and absolute-azimuth sectors measured from the radar.

A band selects BEV cells by the range or the absolute azimuth of the cell centre, seen
from the radar (position and yaw from the rig's radar extrinsics, expressed in the
LiDAR-frame grid; 2-D, the radar height is ignored).  The paper's bands
(:data:`PAPER_BANDS`) are range 0-20, 20-40, 40-60 m and absolute azimuth 0-15, 15-32 deg.
Bands are half-open ``[lo, hi)`` except where ``closed_hi`` is set (the last band of
each kind), so 60.0 m belongs to "40-60m" and 32.0 deg to "15-32deg".  Cells farther
than 60 m from the radar (the grid corners) lie in no range band; they still count in
the overall numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import GridSpec, RadarConfig
from ..errors import EvalError
from ..labels import radar_polar_grid

__all__ = [
    "BANDS_VERSION",
    "PAPER_BANDS",
    "Band",
    "band_bits",
    "cell_polar",
]

BANDS_VERSION = "paper-1.0"
_QUANTITIES = ("range_m", "azimuth_deg")
MAX_BANDS = 16


@dataclass(frozen=True)
class Band:
    """Cells whose ``quantity`` (``"range_m"`` or ``"azimuth_deg"``, absolute) lies in
    ``[lo, hi)`` (``[lo, hi]`` when ``closed_hi``); ``label`` is the table row text."""

    name: str
    quantity: str
    lo: float
    hi: float
    label: str
    closed_hi: bool = False

    def __post_init__(self) -> None:
        if self.quantity not in _QUANTITIES:
            raise EvalError(
                f"band {self.name!r}: quantity {self.quantity!r} is not one of {_QUANTITIES}"
            )
        if not self.hi > self.lo:
            raise EvalError(f"band {self.name!r}: hi {self.hi!r} must exceed lo {self.lo!r}")

    def contains(self, values: np.ndarray) -> np.ndarray:
        """Boolean mask of ``values`` (same units as ``quantity``) inside the band."""
        upper = values <= self.hi if self.closed_hi else values < self.hi
        return (values >= self.lo) & upper

    def to_dict(self) -> dict[str, object]:
        return {key: getattr(self, key) for key in ("quantity", "lo", "hi", "closed_hi", "label")}


PAPER_BANDS: tuple[Band, ...] = (
    Band("0-20m", "range_m", 0.0, 20.0, "0-20 m"),
    Band("20-40m", "range_m", 20.0, 40.0, "20-40 m"),
    Band("40-60m", "range_m", 40.0, 60.0, "40-60 m", closed_hi=True),
    Band("0-15deg", "azimuth_deg", 0.0, 15.0, "Center (0-15 deg)"),
    Band("15-32deg", "azimuth_deg", 15.0, 32.0, "Edges (15-32 deg)", closed_hi=True),
)


def cell_polar(grid: GridSpec, radar: RadarConfig) -> tuple[np.ndarray, np.ndarray]:
    """Range and azimuth of every cell centre seen from the radar.

    Returns ``(range_m, azimuth_deg)``, each float64 (H, W): ``range_m`` the 2-D distance
    from the radar origin (``radar.x_m``, ``radar.y_m`` in the LiDAR frame) to the cell
    centre, ``azimuth_deg`` the bearing relative to the radar boresight (``yaw_deg``) in
    (-180, 180], positive to the left.  This is the labels' geometry
    (:func:`rdbev_data.labels.radar_polar_grid`, which also defines the HFOV), so the
    bands and the HFOV mask cannot disagree.
    """
    return radar_polar_grid(grid, radar)


def band_bits(range_m: np.ndarray, azimuth_deg: np.ndarray, bands: Sequence[Band]) -> np.ndarray:
    """uint16 (H, W) membership mask: bit b set where the cell lies in ``bands[b]``."""
    if len(bands) > MAX_BANDS:
        raise EvalError(f"{len(bands)} bands given; at most {MAX_BANDS} are supported")
    names = [band.name for band in bands]
    if len(set(names)) != len(names):
        raise EvalError(f"band names must be unique, got {names!r}")
    if range_m.shape != azimuth_deg.shape:
        raise EvalError(f"range shape {range_m.shape} != azimuth shape {azimuth_deg.shape}")
    bits = np.zeros(range_m.shape, dtype=np.uint16)
    for b, band in enumerate(bands):
        values = range_m if band.quantity == "range_m" else np.abs(azimuth_deg)
        bits |= np.where(band.contains(values), np.uint16(1 << b), np.uint16(0))
    return bits
