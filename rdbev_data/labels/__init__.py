"""Visibility-aware BEV labels (``docs/FORMAT.md``, "Label semantics"; paper, section
"Visibility-Aware Supervision").

Per frame: ground removal (:func:`ground_model`: height threshold, or a RANSAC plane),
one pass over the returns that bins them by azimuth from the LiDAR origin and marks
occupied cells (:func:`scan_points`), one ray per bin ending at its nearest non-ground
return or else its farthest ground return (:func:`ray_ends`), exact grid traversal of
each ray (:func:`march_rays`), and the state grid inside the radar HFOV
(:func:`compose_states`): uint8 0 outside the HFOV, 1 unknown, 2 free, 3 occupied;
M_sup = state >= 2.  :func:`label_frame` and :class:`FrameLabeler` compose these;
:func:`build_labels` labels every sequence of a dataset at one resolution.  The
definitions (bins, ties, traversal) are in the docstring of ``_kernels``.
"""

from ._build import LABEL_ALGORITHM, LabelsReport, SequenceLabelStats, build_labels
from ._frame import FrameLabeler, FrameLabels, LabelCounters, label_frame
from ._ground import MAX_PLANE_TILT_DEG, GroundModel, fit_ground_plane, ground_mask, ground_model
from ._hfov import hfov_arc, hfov_mask, radar_polar_grid
from ._kernels import (
    MIN_RANGE_M,
    STATE_FREE,
    STATE_OCCUPIED,
    STATE_OUTSIDE,
    STATE_UNKNOWN,
    BinTable,
    bin_table,
    compose_states,
    march_rays,
    ray_ends,
    scan_points,
)

__all__ = [
    "LABEL_ALGORITHM",
    "MAX_PLANE_TILT_DEG",
    "MIN_RANGE_M",
    "STATE_FREE",
    "STATE_OCCUPIED",
    "STATE_OUTSIDE",
    "STATE_UNKNOWN",
    "BinTable",
    "FrameLabeler",
    "FrameLabels",
    "GroundModel",
    "LabelCounters",
    "LabelsReport",
    "SequenceLabelStats",
    "bin_table",
    "build_labels",
    "compose_states",
    "fit_ground_plane",
    "ground_mask",
    "ground_model",
    "hfov_arc",
    "hfov_mask",
    "label_frame",
    "march_rays",
    "radar_polar_grid",
    "ray_ends",
    "scan_points",
]
