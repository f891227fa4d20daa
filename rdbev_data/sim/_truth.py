"""Ground truth of simulated sequences: object footprints on the BEV grid per LiDAR scan.

For each LiDAR scan (at its stamp, the scene time of the scan) every object's
footprint (the convex hull of its mesh seen from above) is put in the LiDAR frame and
rasterised onto the label grid (:class:`~rdbev_data.config.GridSpec`): a cell holds the
object's class code (:class:`~._objects.SurfaceClass`, 0 for no object) when its square
overlaps the footprint by any area (exact convex-polygon/square test).  This is the whole
occupancy, seen or not; LiDAR labels only see what the LiDAR hits, so they hold a subset
of these cells plus ground-removal noise.

:class:`TruthWriter` collects a sequence and writes one ``.npz`` (no pickle, fixed zip
timestamps so identical runs give identical files).
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import GridSpec
from ._objects import SurfaceClass
from ._scene import Scene, Snapshot

__all__ = ["TruthFrame", "TruthWriter", "load_truth", "rasterize_polygon", "truth_frame"]

# Footprint hulls are taken at this height above the object's ground point.
_FOOTPRINT_Z_M = 0.5
_EPS = 1e-9


def rasterize_polygon(polygon_xy: np.ndarray, grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (int64) of the grid cells whose square overlaps the convex
    polygon (K, 2) (grid frame x, y; K >= 3, any winding) by a positive area."""
    poly = np.asarray(polygon_xy, np.float64)
    res = grid.res_m
    i0 = max(int(np.floor((poly[:, 0].min() - grid.x_min_m) / res)), 0)
    i1 = min(int(np.floor((poly[:, 0].max() - grid.x_min_m) / res)), grid.height - 1)
    j0 = max(int(np.floor((poly[:, 1].min() - grid.y_min_m) / res)), 0)
    j1 = min(int(np.floor((poly[:, 1].max() - grid.y_min_m) / res)), grid.width - 1)
    if i0 > i1 or j0 > j1 or len(poly) < 3:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    grid_rows, grid_cols = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    rows, cols = grid_rows.ravel(), grid_cols.ravel()
    cx = grid.x_min_m + (rows + 0.5) * res
    cy = grid.y_min_m + (cols + 0.5) * res
    half = res / 2
    ok = (cx + half > poly[:, 0].min() + _EPS) & (cx - half < poly[:, 0].max() - _EPS)
    ok &= (cy + half > poly[:, 1].min() + _EPS) & (cy - half < poly[:, 1].max() - _EPS)
    edges = np.roll(poly, -1, axis=0) - poly
    for ex, ey in edges:
        length = np.hypot(ex, ey)
        if length < _EPS:
            continue
        nx, ny = -ey / length, ex / length
        proj = poly[:, 0] * nx + poly[:, 1] * ny
        lo, hi = proj.min(), proj.max()
        centre = cx * nx + cy * ny
        extent = half * (abs(nx) + abs(ny))
        ok &= (centre + extent > lo + _EPS) & (centre - extent < hi - _EPS)
    return rows[ok], cols[ok]


@dataclass
class TruthFrame:
    """Truth of one LiDAR scan: ``occupancy`` uint8 (H, W) class codes and the objects
    (LiDAR frame): ids, classes, pose (x, y, yaw) float32 (M, 3), size (M, 3) l, w, h,
    velocity (M, 2) m/s in LiDAR axes (world velocity, not relative to the ego)."""

    occupancy: np.ndarray
    object_id: np.ndarray
    object_class: np.ndarray
    object_pose: np.ndarray
    object_size: np.ndarray
    object_velocity: np.ndarray
    lidar_pose_world: np.ndarray


def truth_frame(scene: Scene, snapshot: Snapshot, grid: GridSpec) -> TruthFrame:
    """Rasterise every object of ``scene`` at ``snapshot`` in the ego LiDAR frame."""
    occupancy = np.zeros(grid.shape, np.uint8)
    lidar = snapshot.lidar_pose
    ids, classes, poses, sizes, vels = [], [], [], [], []
    reach = np.hypot(
        max(abs(grid.x_min_m), abs(grid.x_max_m)), max(abs(grid.y_min_m), abs(grid.y_max_m))
    )
    for i, obj in enumerate(scene.objects):
        pose = snapshot.poses[i]
        centre = lidar.apply_inverse(pose.translation[None])[0]
        radius = float(np.hypot(*obj.shape.size_lwh[:2]))
        if np.hypot(centre[0], centre[1]) > reach + radius:
            continue
        hull = obj.shape.footprint_xy
        hull3 = np.column_stack([hull, np.full(len(hull), _FOOTPRINT_Z_M)])
        local = lidar.apply_inverse(pose.apply(hull3))[:, :2]
        rows, cols = rasterize_polygon(local, grid)
        if len(rows) == 0:
            continue
        occupancy[rows, cols] = int(obj.shape.kind)
        heading = lidar.rotation.T @ pose.rotation[:, 0]
        velocity = lidar.rotation.T @ np.array([*snapshot.velocities[i], 0.0])
        ids.append(obj.object_id)
        classes.append(int(obj.shape.kind))
        poses.append((centre[0], centre[1], np.arctan2(heading[1], heading[0])))
        sizes.append(obj.shape.size_lwh)
        vels.append(velocity[:2])
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = lidar.rotation, lidar.translation
    return TruthFrame(
        occupancy,
        np.asarray(ids, np.int32),
        np.asarray(classes, np.uint8),
        np.asarray(poses, np.float32).reshape(-1, 3),
        np.asarray(sizes, np.float32).reshape(-1, 3),
        np.asarray(vels, np.float32).reshape(-1, 2),
        matrix,
    )


@dataclass
class TruthWriter:
    """Collects the truth of one sequence, then writes it as ``.npz``.

    Arrays: ``occupancy`` uint8 (n, H, W); ``lidar_time_ns`` int64 (n,) (log time, what
    ingest stores as lidar/time_ns), ``lidar_stamp_ns`` (n,) (header stamp, the scene
    time); ``lidar_pose_world`` float64 (n, 4, 4); objects flattened over frames with
    ``object_offsets`` int64 (n + 1,); ``grid`` float64 (res, x_min, x_max, y_min, y_max);
    ``class_names`` (code -> name).
    """

    grid: GridSpec
    frames: list[TruthFrame] = field(default_factory=list)
    time_ns: list[int] = field(default_factory=list)
    stamp_ns: list[int] = field(default_factory=list)

    def add(self, frame: TruthFrame, time_ns: int, stamp_ns: int) -> None:
        self.frames.append(frame)
        self.time_ns.append(time_ns)
        self.stamp_ns.append(stamp_ns)

    def arrays(self) -> dict[str, np.ndarray]:
        g = self.grid
        h, w = g.shape
        counts = [len(f.object_id) for f in self.frames]

        def cat(name: str, shape: tuple[int, ...], dtype: type) -> np.ndarray:
            parts = [getattr(f, name) for f in self.frames]
            return np.concatenate(parts).astype(dtype) if parts else np.zeros((0, *shape), dtype)

        names = [c.name.lower() for c in SurfaceClass]
        names[SurfaceClass.GROUND] = "none"
        return {
            "occupancy": (
                np.stack([f.occupancy for f in self.frames])
                if self.frames
                else np.zeros((0, h, w), np.uint8)
            ),
            "lidar_time_ns": np.asarray(self.time_ns, np.int64),
            "lidar_stamp_ns": np.asarray(self.stamp_ns, np.int64),
            "lidar_pose_world": (
                np.stack([f.lidar_pose_world for f in self.frames])
                if self.frames
                else np.zeros((0, 4, 4))
            ),
            "object_offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            "object_id": cat("object_id", (), np.int32),
            "object_class": cat("object_class", (), np.uint8),
            "object_pose": cat("object_pose", (3,), np.float32),
            "object_size": cat("object_size", (3,), np.float32),
            "object_velocity": cat("object_velocity", (2,), np.float32),
            "grid": np.array([g.res_m, g.x_min_m, g.x_max_m, g.y_min_m, g.y_max_m], np.float64),
            "class_names": np.array(names),
        }

    def write(self, path: str | Path) -> Path:
        """Write the ``.npz``; zip members get a fixed date so the bytes are reproducible."""
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, array in self.arrays().items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.ascontiguousarray(array), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, buf.getvalue())
        tmp.replace(out)
        return out


def load_truth(path: str | Path) -> dict[str, np.ndarray]:
    """Read a truth ``.npz`` (never with pickle) into a dict of arrays."""
    with np.load(Path(path), allow_pickle=False) as data:
        return {name: data[name] for name in data.files}
