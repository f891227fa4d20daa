"""Render one frame of an ``rdbev view`` recording (.rrd) to a PNG, from the recording alone.

    rdbev view demo_out/dataset.zarr --sequence SEQ --preds demo_out/preds/model-tiny.zarr -o seq.rrd
    python examples/view_snapshot.py seq.rrd --frame 40 -o docs/view_rerun.png

Reads the file back with Rerun's own reader (``rerun.chunk.RrdReader``) and draws, with
matplotlib, what the recording holds at that frame: the label grid map with the LiDAR
points in their colours, the HFOV outline and the radar frame, seen from above (x up, y
to the left); the RD tensors of each chirp; each predictions grid map; and the
beamformed range-azimuth tensor and its BEV map when the recording has them.  Nothing
is read from the dataset, so the picture shows exactly what a viewer gets.  Needs the
view and viz extras.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np


def read_frame(path: Path, frame: int | None) -> tuple[int, dict[str, dict[str, Any]]]:
    """The frame shown (the middle one when ``frame`` is None) and, per entity, its
    components at that frame, or its static ones."""
    from rerun.chunk import RrdReader

    # rdbev view writes no footer (rdbev_data.view._rerun); the reader scans the file
    warnings.filterwarnings("ignore", "RRD file has no footer")
    frames = sorted(
        {
            f
            for chunk in RrdReader(path).stream().filter(content="/log")
            for f in chunk.to_record_batch().column("frame").to_pylist()
        }
    )
    if not frames:
        raise SystemExit(f"{path}: no frames in the recording")
    chosen = frames[len(frames) // 2] if frame is None else frame
    if chosen not in frames:
        raise SystemExit(
            f"{path}: frame {chosen} is not in the recording ({frames[0]}..{frames[-1]})"
        )
    state: dict[str, dict[str, Any]] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.is_static:
            rows = list(range(batch.num_rows))
        else:
            rows = np.flatnonzero(batch.column("frame").to_numpy() == chosen).tolist()
        names = [
            n for n in batch.schema.names if n not in ("rerun.controls.RowId", "frame", "time")
        ]
        for k in rows:
            values = {n: batch.column(n)[k].as_py() for n in names}
            state.setdefault(chunk.entity_path, {}).update(
                {n: v for n, v in values.items() if v is not None}
            )
    return chosen, state


def grid_map(values: dict[str, Any]) -> tuple[np.ndarray, list[float]]:
    """A grid map as an image for imshow in the x-up, y-left view, and its extent."""
    fmt = values["GridMap:format"][0]
    channels = {1: 1, 2: 3, 3: 4}[fmt["color_model"]]
    dtype = {6: np.uint8, 34: np.float32}[fmt["channel_datatype"]]
    raw = np.array(values["GridMap:data"][0], np.uint8).view(dtype)
    image = raw.reshape(fmt["height"], fmt["width"], channels).squeeze(-1 if channels == 1 else ())
    cell = values["GridMap:cell_size"][0]
    x0, y0, _ = values["GridMap:translation"][0]
    # map image: columns along +x, first row at the far +y edge -> rows x (far first), columns y (left first)
    view = np.swapaxes(image, 0, 1)[::-1]
    return view, [y0 + fmt["height"] * cell, y0, x0, x0 + fmt["width"] * cell]


def tensor(values: dict[str, Any]) -> np.ndarray:
    data = values["Tensor:data"][0]
    return np.asarray(data["buffer"], np.float32).reshape([int(s) for s in data["shape"]])


def draw(path: Path, frame: int | None, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen, state = read_frame(path, frame)
    props = state.get("/__properties/rdbev", {})
    preds = sorted(e for e in state if e.startswith("/world/lidar/predictions/"))
    rd = tensor(state["/radar/rd"])
    # top row: the BEV layers; bottom row: the radar's own maps
    top = ["bev", *preds]
    if "/world/lidar/radar_power" in state:
        top.append("/world/lidar/radar_power")
    bottom = [f"rd{c}" for c in range(rd.shape[0])]
    if "/radar/range_azimuth" in state:
        bottom.append("ra")
    cols = max(len(top), len(bottom))
    fig, axes = plt.subplots(2, cols, figsize=(4.2 * cols, 8.4), dpi=100, squeeze=False)
    for row, names in enumerate((top, bottom)):
        for ax in axes[row, len(names) :]:
            ax.axis("off")
    outline = np.array(state["/world/lidar/hfov"]["LineStrips3D:strips"][0])
    radar = state["/world/lidar/radar"]
    placed = [(axes[0, k], p) for k, p in enumerate(top)]
    placed += [(axes[1, k], p) for k, p in enumerate(bottom)]
    for ax, panel in placed:
        if panel == "bev" or panel.startswith("/world/"):
            if panel == "bev":
                image, extent = grid_map(state["/world/lidar/labels"])
                ax.imshow(image, extent=extent, interpolation="nearest")
                pts = state["/world/lidar/points"]
                xyz = np.array(pts["Points3D:positions"], np.float32)
                rgb = np.array(pts["Points3D:colors"], np.uint32)
                colours = np.stack([(rgb >> s) & 255 for s in (24, 16, 8)], axis=1) / 255.0
                keep = (xyz[:, 0] >= extent[2]) & (xyz[:, 0] < extent[3])
                keep &= (xyz[:, 1] >= extent[1]) & (xyz[:, 1] < extent[0])
                ax.scatter(xyz[keep, 1], xyz[keep, 0], s=0.3, c=colours[keep], linewidths=0)
                ax.set_title("labels + LiDAR points", fontsize=9)
            else:
                image, extent = grid_map(state[panel])
                cmap = "magma" if panel.endswith("radar_power") else "viridis"
                ax.imshow(image, extent=extent, cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
                ax.set_title(panel.rsplit("/", 1)[-1].replace("_", " "), fontsize=9)
            ax.plot(outline[:, 1], outline[:, 0], color="white", linewidth=0.8)
            tx, ty, _ = radar["Transform3D:translation"][0]
            ax.plot([ty], [tx], marker="^", color="red", markersize=5)
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
            ax.set_xlabel("y [m] (left)")
            ax.set_ylabel("x [m] (forward)")
        elif panel.startswith("rd"):
            chirp = int(panel[2:])
            half = rd.shape[2] / 2 * props["doppler_bin_mps"][0]
            top = rd.shape[1] * props["range_gate_m"][0]
            ax.imshow(
                rd[chirp],
                origin="lower",
                aspect="auto",
                cmap="magma",
                vmin=-60,
                vmax=0,
                extent=[-half, half, 0, top],
                interpolation="nearest",
            )
            ax.set_title(f"RD magnitude, chirp {props['chirp_labels'][chirp]} [dB]", fontsize=9)
            ax.set_xlabel("radial velocity [m/s]")
            ax.set_ylabel("range [m]")
        else:
            ra = tensor(state["/radar/range_azimuth"])
            azimuth = props["azimuth_deg"]
            top = ra.shape[0] * props["range_gate_m"][0]
            ax.imshow(
                ra,
                origin="lower",
                aspect="auto",
                cmap="magma",
                vmin=0,
                vmax=1,
                extent=[azimuth[0], azimuth[-1], 0, top],
                interpolation="nearest",
            )
            ax.invert_xaxis()
            ax.set_title("range-azimuth power (normalised)", fontsize=9)
            ax.set_xlabel("azimuth [deg] (left)")
            ax.set_ylabel("range [m]")
    title = f"{props.get('sequence', ['?'])[0]} frame {chosen}, read back from {path.name}"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    print(f"wrote {out} (frame {chosen})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("recording", type=Path, help="an .rrd written by rdbev view")
    parser.add_argument("--frame", type=int, help="frame index (default: the middle one)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    args = parser.parse_args(argv)
    draw(args.recording, args.frame, args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
