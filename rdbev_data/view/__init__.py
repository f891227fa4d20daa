"""``rdbev view``: play a sequence in the viewers radar people use, Rerun and Foxglove.

:func:`write_view` streams the frames of one sequence (:class:`ViewSource`, one
:class:`ViewFrame` at a time) into a Rerun recording (``.rrd``, :class:`RerunSink`) or a
Foxglove MCAP file (``.mcap``, :class:`FoxgloveSink`, Foxglove's own schemas): LiDAR
points, the label grid, the RD maps per chirp, the beamformed range-azimuth power, each
predictions store's probabilities, the radar HFOV and the rig's frames, on the
sensors' times.  ``rerun-sdk`` and ``foxglove-sdk`` are the ``view`` extra and are
imported only by the writer that needs them.
"""

from ._errors import ViewError
from ._foxglove import FRAME_SCHEMA, POINT_FIELDS, FoxgloveSink
from ._frames import (
    OUTSIDE_GRID,
    POINT_COLOURS,
    ViewFrame,
    ViewSource,
    open_view_source,
    parse_frame_range,
    point_cells,
    rd_magnitude_db,
)
from ._rerun import APPLICATION_ID, RerunSink, grid_map_image
from ._scene import ViewScene, hfov_outline, radar_quaternion_xyzw
from ._write import SINKS, ViewReport, ViewSink, spawn_viewer, viewer_command, write_view

__all__ = [
    "APPLICATION_ID",
    "FRAME_SCHEMA",
    "OUTSIDE_GRID",
    "POINT_COLOURS",
    "POINT_FIELDS",
    "SINKS",
    "FoxgloveSink",
    "RerunSink",
    "ViewError",
    "ViewFrame",
    "ViewReport",
    "ViewScene",
    "ViewSink",
    "ViewSource",
    "grid_map_image",
    "hfov_outline",
    "open_view_source",
    "parse_frame_range",
    "point_cells",
    "radar_quaternion_xyzw",
    "rd_magnitude_db",
    "spawn_viewer",
    "viewer_command",
    "write_view",
]
