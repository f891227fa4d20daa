"""The Foxglove recording (``.mcap``) of a view, written with ``foxglove-sdk``.

Every topic uses a Foxglove schema (protobuf, the schema embedded in the file) or a
JSON schema, so Foxglove opens the file without extensions.  Frames: ``lidar`` (the
reference) and ``radar`` (on ``/tf``).

| topic | schema | what |
|---|---|---|
| ``/tf`` | ``foxglove.FrameTransforms`` | lidar -> radar, the rig's extrinsics (once) |
| ``/hfov`` | ``foxglove.SceneUpdate`` | the radar HFOV outline at ground height (once) |
| ``/lidar/points`` | ``foxglove.PointCloud`` | x, y, z, intensity (float32), state, red, green, blue, alpha (uint8) |
| ``/labels`` | ``foxglove.Grid`` | state, red, green, blue, alpha (uint8) per cell |
| ``/predictions/<name>`` | ``foxglove.Grid`` | probability (float32) per cell |
| ``/radar/power_bev`` | ``foxglove.Grid`` | beamformed power on the BEV grid (float32) |
| ``/radar/rd/<chirp>`` | ``foxglove.RawImage`` | RD magnitude, rgb8 magma over -60..0 dB, range up |
| ``/radar/range_azimuth`` | ``foxglove.RawImage`` | beamformed power, rgb8 magma, range up, left azimuths left |
| ``/frame`` | JSON schema | sequence, split, index, radar and LiDAR times, offset_ms |
| ``/log`` | ``foxglove.Log`` | one line per frame |

Grids lie at ground height with the pose at the corner of cell (0, 0); a Foxglove grid's
rows run along its y axis and columns along x, so a label grid ``state[i, j]`` (rows x,
columns y) is written transposed (``column_count`` = H).  Log times: LiDAR data and
labels at the scan's time, radar data and predictions at the radar frame's time, the
frame record and the log line at the LiDAR time; each message's ``timestamp`` is its
log time.  The MCAP metadata record ``rdbev`` names the dataset, sequence and split.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import ViewError
from ._frames import ViewFrame, colour_map_rgb
from ._scene import ViewScene

__all__ = ["FRAME_SCHEMA", "POINT_FIELDS", "FoxgloveSink"]

_RD_RANGE_DB = (-60.0, 0.0)
_LAYER_STEP_M = 0.02

POINT_FIELDS = (
    ("x", 0, "Float32"),
    ("y", 4, "Float32"),
    ("z", 8, "Float32"),
    ("intensity", 12, "Float32"),
    ("state", 16, "Uint8"),
    ("red", 17, "Uint8"),
    ("green", 18, "Uint8"),
    ("blue", 19, "Uint8"),
    ("alpha", 20, "Uint8"),
)
"""PointCloud fields (name, byte offset, numeric type); one point is 24 bytes."""
_POINT_DTYPE = np.dtype(
    {
        "names": [f[0] for f in POINT_FIELDS],
        "formats": ["<f4"] * 4 + ["u1"] * 5,
        "offsets": [f[1] for f in POINT_FIELDS],
        "itemsize": 24,
    }
)
_LABEL_FIELDS = (("state", 0), ("red", 1), ("green", 2), ("blue", 3), ("alpha", 4))

FRAME_SCHEMA: dict[str, Any] = {
    "title": "rdbev.Frame",
    "type": "object",
    "properties": {
        "sequence": {"type": "string"},
        "split": {"type": "string"},
        "index": {"type": "integer", "description": "frame index in the sequence"},
        "radar_time_ns": {"type": "integer"},
        "lidar_time_ns": {"type": "integer"},
        "offset_ms": {"type": "number", "description": "radar minus LiDAR time"},
    },
}


def _foxglove() -> tuple[Any, Any, Any]:
    try:
        import foxglove
        from foxglove import channels, messages
    except ImportError:
        raise ViewError(
            "writing .mcap needs foxglove-sdk, in the view extra: pip install 'rdbev-data[view]'"
        ) from None
    return foxglove, channels, messages


class FoxgloveSink:
    """Writes one MCAP file to ``path``; :meth:`write` each frame, then :meth:`close`."""

    suffix = ".mcap"

    def __init__(self, path: Path, scene: ViewScene) -> None:
        fg, ch, msg = _foxglove()
        self._msg = msg
        self.scene = scene
        self.counts: Counter[str] = Counter()
        self._context = fg.Context()
        self._writer = fg.open_mcap(path, allow_overwrite=True, context=self._context)
        ctx = self._context
        self._channels: dict[str, Any] = {
            "/tf": ch.FrameTransformsChannel("/tf", context=ctx),
            "/hfov": ch.SceneUpdateChannel("/hfov", context=ctx),
            "/lidar/points": ch.PointCloudChannel("/lidar/points", context=ctx),
            "/frame": fg.Channel("/frame", schema=FRAME_SCHEMA, context=ctx),
            "/log": ch.LogChannel("/log", context=ctx),
        }
        if scene.labels:
            self._channels["/labels"] = ch.GridChannel("/labels", context=ctx)
        for name in scene.prediction_names:
            topic = f"/predictions/{name}"
            self._channels[topic] = ch.GridChannel(topic, context=ctx)
        for label in scene.rig.radar.chirp_labels:
            topic = f"/radar/rd/{label}"
            self._channels[topic] = ch.RawImageChannel(topic, context=ctx)
        if scene.azimuth_deg is not None:
            self._channels["/radar/range_azimuth"] = ch.RawImageChannel(
                "/radar/range_azimuth", context=ctx
            )
            self._channels["/radar/power_bev"] = ch.GridChannel("/radar/power_bev", context=ctx)
        self._writer.write_metadata(
            "rdbev",
            {
                "dataset": scene.dataset,
                "dataset_id": scene.dataset_id,
                "sequence": scene.sequence_id,
                "split": scene.split,
                "first_frame": str(scene.frames[0]),
                "last_frame": str(scene.frames[-1]),
                "chirp_labels": ",".join(scene.rig.radar.chirp_labels),
                "range_gate_m": repr(scene.rig.radar.range_gate_m),
                "doppler_bin_mps": repr(scene.rig.radar.doppler_bin_mps),
                "azimuth_deg": ""
                if scene.azimuth_deg is None
                else ",".join(f"{a:.4f}" for a in scene.azimuth_deg),
                "toolkit_version": scene.toolkit_version,
            },
        )
        self._static_logged = False

    def _log(self, topic: str, message: Any, time_ns: int) -> None:
        self._channels[topic].log(message, log_time=time_ns)
        self.counts[topic] += 1

    def _stamp(self, time_ns: int) -> Any:
        from foxglove.messages import Timestamp

        if time_ns < 0:
            raise ViewError(
                f"{self.scene.dataset}: sequence {self.scene.sequence_id!r} has a time of "
                f"{time_ns} ns, before 1970; MCAP times are unsigned: write .rrd instead"
            )
        return Timestamp(time_ns // 1_000_000_000, time_ns % 1_000_000_000)

    def _log_static(self, time_ns: int) -> None:
        msg, scene = self._msg, self.scene
        x, y, z = scene.radar_translation_m
        qx, qy, qz, qw = scene.radar_quaternion_xyzw
        transform = msg.FrameTransform(
            timestamp=self._stamp(time_ns),
            parent_frame_id="lidar",
            child_frame_id="radar",
            translation=msg.Vector3(x=x, y=y, z=z),
            rotation=msg.Quaternion(x=qx, y=qy, z=qz, w=qw),
        )
        self._log("/tf", msg.FrameTransforms(transforms=[transform]), time_ns)
        outline = [
            msg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            for p in scene.hfov_outline_lidar
        ]
        entity = msg.SceneEntity(
            timestamp=self._stamp(time_ns),
            frame_id="lidar",
            id="hfov",
            lines=[
                msg.LinePrimitive(
                    type=msg.LinePrimitiveLineType.LineStrip,
                    thickness=0.1,
                    points=outline,
                    color=msg.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                )
            ],
        )
        self._log("/hfov", msg.SceneUpdate(entities=[entity]), time_ns)

    def _grid(self, time_ns: int, data: np.ndarray, fields: list[Any], layer: int) -> Any:
        """A grid message of ``data`` (H, W, cell bytes) uint8 in the stored layout."""
        msg, scene = self._msg, self.scene
        grid = scene.grid
        cells = np.ascontiguousarray(np.swapaxes(data, 0, 1))  # rows y, columns x
        return msg.Grid(
            timestamp=self._stamp(time_ns),
            frame_id="lidar",
            pose=msg.Pose(
                position=msg.Vector3(
                    x=grid.x_min_m, y=grid.y_min_m, z=scene.ground_z_m + layer * _LAYER_STEP_M
                ),
                orientation=msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            column_count=grid.height,
            cell_size=msg.Vector2(x=grid.res_m, y=grid.res_m),
            row_stride=grid.height * cells.shape[2],
            cell_stride=cells.shape[2],
            fields=fields,
            data=cells.tobytes(),
        )

    def _float_grid(self, time_ns: int, values: np.ndarray, name: str, layer: int) -> Any:
        msg = self._msg
        data = values.astype("<f4")[..., None].view(np.uint8)
        field = msg.PackedElementField(
            name=name, offset=0, type=msg.PackedElementFieldNumericType.Float32
        )
        return self._grid(time_ns, data, [field], layer)

    def _image(self, time_ns: int, rgb: np.ndarray) -> Any:
        rgb = np.ascontiguousarray(rgb[::-1])  # range up: the nearest gate in the last row
        return self._msg.RawImage(
            timestamp=self._stamp(time_ns),
            frame_id="radar",
            width=rgb.shape[1],
            height=rgb.shape[0],
            encoding="rgb8",
            step=rgb.shape[1] * 3,
            data=rgb.tobytes(),
        )

    def write(self, frame: ViewFrame) -> None:
        msg, scene = self._msg, self.scene
        lidar_t, radar_t = frame.lidar_time_ns, frame.radar_time_ns
        if not self._static_logged:
            self._log_static(min(lidar_t, radar_t))
            self._static_logged = True
        self._log("/lidar/points", self._points(frame), lidar_t)
        if frame.state is not None:
            from ..viz import state_rgb

            cells = np.concatenate(
                [
                    frame.state[..., None],
                    state_rgb(frame.state),
                    np.full((*frame.state.shape, 1), 255, np.uint8),
                ],
                axis=2,
            )
            fields = [
                msg.PackedElementField(
                    name=name, offset=offset, type=msg.PackedElementFieldNumericType.Uint8
                )
                for name, offset in _LABEL_FIELDS
            ]
            self._log("/labels", self._grid(lidar_t, cells, fields, 0), lidar_t)
        self._log(
            "/frame",
            {
                "sequence": scene.sequence_id,
                "split": scene.split,
                "index": frame.index,
                "radar_time_ns": radar_t,
                "lidar_time_ns": lidar_t,
                "offset_ms": frame.offset_ns / 1e6,
            },
            lidar_t,
        )
        self._log(
            "/log",
            msg.Log(
                timestamp=self._stamp(lidar_t),
                level=msg.LogLevel.Info,
                message=f"{scene.sequence_id} ({scene.split}) frame {frame.index}: "
                f"offset {frame.offset_ns / 1e6:+.3f} ms",
                name="rdbev view",
            ),
            lidar_t,
        )
        for label, db in zip(scene.rig.radar.chirp_labels, frame.rd_db, strict=True):
            rgb = colour_map_rgb(db, *_RD_RANGE_DB, "magma")
            self._log(f"/radar/rd/{label}", self._image(radar_t, rgb), radar_t)
        for layer, (name, prob) in enumerate(
            zip(scene.prediction_names, frame.predictions, strict=True), start=1
        ):
            topic = f"/predictions/{name}"
            self._log(topic, self._float_grid(radar_t, prob, "probability", layer), radar_t)
        if frame.range_azimuth is not None:
            # azimuth grows to the left, so the first angle is the rightmost column
            rgb = colour_map_rgb(frame.range_azimuth[:, ::-1], 0.0, 1.0, "magma")
            self._log("/radar/range_azimuth", self._image(radar_t, rgb), radar_t)
        if frame.power_bev is not None:
            layer = len(scene.prediction_names) + 1
            grid = self._float_grid(radar_t, frame.power_bev, "power", layer)
            self._log("/radar/power_bev", grid, radar_t)

    def _points(self, frame: ViewFrame) -> Any:
        msg = self._msg
        pts = frame.points_lidar
        packed = np.zeros(pts.shape[0], _POINT_DTYPE)
        for k, name in enumerate(("x", "y", "z", "intensity")):
            packed[name] = pts[:, k]
        if frame.point_state is not None:
            packed["state"] = frame.point_state
        packed["red"], packed["green"], packed["blue"] = frame.point_rgb.T
        packed["alpha"] = 255
        fields = [
            msg.PackedElementField(
                name=name, offset=offset, type=getattr(msg.PackedElementFieldNumericType, kind)
            )
            for name, offset, kind in POINT_FIELDS
        ]
        return msg.PointCloud(
            timestamp=self._stamp(frame.lidar_time_ns),
            frame_id="lidar",
            pose=msg.Pose(
                position=msg.Vector3(x=0.0, y=0.0, z=0.0),
                orientation=msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            point_stride=_POINT_DTYPE.itemsize,
            fields=fields,
            data=packed.tobytes(),
        )

    def close(self) -> dict[str, int]:
        """Finish the file; the number of messages per topic."""
        self._writer.close()
        return dict(sorted(self.counts.items()))

    def abort(self) -> None:
        """Stop writing (the caller removes the partial file)."""
        self._writer.close()
