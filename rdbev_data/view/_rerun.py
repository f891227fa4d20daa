"""The Rerun recording (``.rrd``) of a view, written with ``rerun-sdk``.

Entities (static ones logged once, the others once per frame):

- ``world``: view coordinates x forward, y left, z up (static).
- ``world/lidar``: the LiDAR frame, the reference (identity transform and axes, static).
- ``world/lidar/radar``: the radar frame, the rig's extrinsics (transform and axes, static).
- ``world/lidar/hfov``: the radar HFOV outline at ground height (static).
- ``world/lidar/points``: LiDAR points with their colours.
- ``world/lidar/labels``: the label grid as an RGB grid map at ground height, colours of
  :data:`rdbev_data.viz.STATE_COLOURS`.
- ``world/lidar/predictions/<name>``: each store's probabilities, a one-channel float32
  grid map (viridis) just above the labels.
- ``world/lidar/radar_power``: the beamformed power sampled onto the BEV grid (magma).
- ``radar/rd``: RD magnitude, a tensor (chirp, range, doppler) of float16 dB.
- ``radar/range_azimuth``: beamformed power in [0, 1], a tensor (range, azimuth); the
  azimuths (degrees, positive left) are in the ``rdbev`` property ``azimuth_deg``.
- ``frame/offset_ms``: the pairing offset (radar minus LiDAR time) as a scalar.
- ``log``: one text line per frame (sequence, split, index, times, offset).

Grid maps take their image with column u along +x and row v along -y of the map (the
first row at the far +y edge), placed by their lower-left corner: a label grid
``state[i, j]`` (rows x, columns y) is logged as ``state.T[::-1]``.

Timelines: ``frame`` (the index in the sequence) and ``time`` (a timestamp, ns): LiDAR
data and labels at the LiDAR scan's time, radar data and predictions at the radar
frame's time, the offset and the log line at the LiDAR time.  The recording's
properties (``rdbev``) name the dataset, sequence and split; a default blueprint lays
out the 3D view, the RD and range-azimuth tensors, the offset plot and the log.
"""

from __future__ import annotations

import datetime
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import ViewError
from ._frames import ViewFrame
from ._scene import ViewScene

__all__ = ["APPLICATION_ID", "RerunSink", "grid_map_image"]

APPLICATION_ID = "rdbev-view"
# Memory that grew with the recording (``benchmarks/bench_view.py``): with a footer the
# SDK keeps every chunk's manifest (about 2.7 KB a chunk) until the file closes, and
# Rerun's default 200 ms flush tick made a chunk per entity per tick, so the memory grew
# with the wall time of the run; larger chunks (MBs) grew the SDK's heap instead.  So no
# footer (the viewer reads the file whole, as it reads any .rrd) and small chunks, cut by
# size only, so the file's layout does not depend on the machine's speed.
_FLUSH_BYTES = 256 * 2**10
_FLUSH_TICK = datetime.timedelta(days=1)
_RD_RANGE_DB = (-60.0, 0.0)
_LAYER_STEP_M = 0.02  # predictions and power drawn this far above the labels, in turn


def _rerun() -> Any:
    # The file sink warns on every file without a footer (read at import, from
    # RUST_LOG): the footer is left out on purpose (_FLUSH_BYTES), so that warning only.
    os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")
    try:
        import rerun as rr
    except ImportError:
        raise ViewError(
            "writing .rrd needs rerun-sdk, in the view extra: pip install 'rdbev-data[view]'"
        ) from None
    return rr


def grid_map_image(grid_values: np.ndarray) -> np.ndarray:
    """A BEV array (H, W, ...) with rows x and columns y as a grid-map image: columns
    along +x, rows from +y (first) to -y."""
    return np.ascontiguousarray(np.swapaxes(grid_values, 0, 1)[::-1])


class RerunSink:
    """Writes one recording to ``path``; :meth:`write` each frame, then :meth:`close`."""

    suffix = ".rrd"

    def __init__(self, path: Path, scene: ViewScene) -> None:
        rr = self._rr = _rerun()
        self.scene = scene
        self.counts: Counter[str] = Counter()
        self._rec = rr.RecordingStream(
            APPLICATION_ID,
            recording_id=f"{scene.dataset_id}:{scene.sequence_id}",
            batcher_config=rr.ChunkBatcherConfig(
                flush_tick=_FLUSH_TICK, flush_num_bytes=_FLUSH_BYTES
            ),
        )
        self._rec.set_log_time_enabled(False)
        self._rec.save(path, default_blueprint=self._blueprint(), write_footer=False)
        self._rec.send_property(
            "rdbev",
            rr.AnyValues(
                dataset=scene.dataset,
                dataset_id=scene.dataset_id,
                sequence=scene.sequence_id,
                split=scene.split,
                first_frame=scene.frames[0],
                last_frame=scene.frames[-1],
                chirp_labels=list(scene.rig.radar.chirp_labels),
                range_gate_m=scene.rig.radar.range_gate_m,
                doppler_bin_mps=scene.rig.radar.doppler_bin_mps,
                azimuth_deg=None if scene.azimuth_deg is None else scene.azimuth_deg.tolist(),
                toolkit_version=scene.toolkit_version,
            ),
        )
        self._log_static()

    def _log(self, entity: str, *archetypes: Any, static: bool = False) -> None:
        self._rec.log(entity, *archetypes, static=static)
        self.counts[f"/{entity}"] += 1

    def _log_static(self) -> None:
        rr, scene = self._rr, self.scene
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log("world/lidar", rr.Transform3D(), rr.TransformAxes3D(1.0), static=True)
        self._log(
            "world/lidar/radar",
            rr.Transform3D(
                translation=scene.radar_translation_m,
                quaternion=rr.Quaternion(xyzw=scene.radar_quaternion_xyzw),
            ),
            rr.TransformAxes3D(0.5),
            static=True,
        )
        self._log(
            "world/lidar/hfov",
            rr.LineStrips3D([scene.hfov_outline_lidar], colors=[[255, 255, 255]], radii=0.05),
            static=True,
        )

    def _blueprint(self) -> Any:
        import rerun.blueprint as rrb

        rr, scene = self._rr, self.scene
        radar_views = [
            rrb.TensorView(
                origin="radar/rd",
                name=f"RD magnitude [dB], {'mean over rx' if scene.rx is None else f'rx {scene.rx}'}",
                slice_selection=rrb.TensorSliceSelection(
                    width=rr.TensorDimensionSelection(2),
                    height=rr.TensorDimensionSelection(1, invert=True),
                    indices=[rr.TensorDimensionIndexSelection(0, 0)],
                ),
                scalar_mapping=rrb.TensorScalarMapping(colormap="magma"),
            )
        ]
        if scene.azimuth_deg is not None:
            radar_views.append(
                rrb.TensorView(
                    origin="radar/range_azimuth",
                    name="range-azimuth power",
                    slice_selection=rrb.TensorSliceSelection(
                        width=rr.TensorDimensionSelection(1, invert=True),
                        height=rr.TensorDimensionSelection(0, invert=True),
                    ),
                    scalar_mapping=rrb.TensorScalarMapping(colormap="magma"),
                )
            )
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="LiDAR frame"),
                rrb.Vertical(
                    *radar_views,
                    rrb.TimeSeriesView(origin="frame", name="pairing offset [ms]"),
                    rrb.TextLogView(origin="log", name="frames"),
                ),
                column_shares=[3, 2],
            ),
        )

    def _time(self, index: int, time_ns: int) -> None:
        self._rec.set_time("frame", sequence=index)
        self._rec.set_time("time", timestamp=np.datetime64(time_ns, "ns"))

    def _grid_map(self, values: np.ndarray, layer: int, colormap: str | None = None) -> Any:
        rr, scene = self._rr, self.scene
        image = grid_map_image(values)
        grid = scene.grid
        rgb = image.ndim == 3
        return rr.GridMap(
            data=image.tobytes(),
            format=rr.components.ImageFormat(
                width=image.shape[1],
                height=image.shape[0],
                color_model="RGB" if rgb else "L",
                channel_datatype="U8" if rgb else "F32",
            ),
            cell_size=grid.res_m,
            translation=[grid.x_min_m, grid.y_min_m, scene.ground_z_m + layer * _LAYER_STEP_M],
            colormap=colormap,
        )

    def write(self, frame: ViewFrame) -> None:
        rr, scene = self._rr, self.scene
        from ..viz import state_rgb

        self._time(frame.index, frame.lidar_time_ns)
        self._log(
            "world/lidar/points",
            rr.Points3D(frame.points_lidar[:, :3], colors=frame.point_rgb, radii=0.04),
        )
        if frame.state is not None:
            self._log("world/lidar/labels", self._grid_map(state_rgb(frame.state), 0))
        self._log("frame/offset_ms", rr.Scalars(frame.offset_ns / 1e6))
        self._log(
            "log",
            rr.TextLog(
                f"{scene.sequence_id} ({scene.split}) frame {frame.index}: "
                f"LiDAR {frame.lidar_time_ns} ns, radar {frame.radar_time_ns} ns, "
                f"offset {frame.offset_ns / 1e6:+.3f} ms"
            ),
        )
        self._time(frame.index, frame.radar_time_ns)
        self._log(
            "radar/rd",
            rr.Tensor(
                frame.rd_db.astype(np.float16),
                dim_names=["chirp", "range", "doppler"],
                value_range=_RD_RANGE_DB,
            ),
        )
        for layer, (name, prob) in enumerate(
            zip(scene.prediction_names, frame.predictions, strict=True), start=1
        ):
            self._log(
                f"world/lidar/predictions/{name}",
                self._grid_map(prob.astype(np.float32), layer, "viridis"),
            )
        if frame.range_azimuth is not None:
            self._log(
                "radar/range_azimuth",
                rr.Tensor(
                    frame.range_azimuth.astype(np.float32),
                    dim_names=["range", "azimuth"],
                    value_range=(0.0, 1.0),
                ),
            )
        if frame.power_bev is not None:
            self._log(
                "world/lidar/radar_power",
                self._grid_map(
                    frame.power_bev.astype(np.float32), len(scene.prediction_names) + 1, "magma"
                ),
            )

    def close(self) -> dict[str, int]:
        """Finish the file; the number of rows logged per entity."""
        self._rec.flush()
        self._rec.disconnect()
        return dict(sorted(self.counts.items()))

    def abort(self) -> None:
        """Stop writing (the caller removes the partial file)."""
        self._rec.disconnect()
