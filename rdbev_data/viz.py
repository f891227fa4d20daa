"""Figures like the paper's: RD magnitude, LiDAR BEV ground truth, predictions.

matplotlib is the ``viz`` extra; it is imported only when a figure is drawn and the
Agg backend is used, so figures render headless.

Display conventions (the paper's qualitative figure): RD magnitude of one rx and
chirp, range on the vertical axis (near at the bottom), Doppler horizontal with zero
Doppler centred by an FFT shift, magnitude in dB normalised to its peak.  BEV panels
show x (forward) up and y (left) to the left.  Ground-truth colours: occupied yellow,
free teal, unknown purple, outside HFOV black.  These transforms are for display only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import GridSpec, format_res
from .errors import RdbevError

__all__ = [
    "STATE_COLOURS",
    "FrameRef",
    "draw_chirps",
    "draw_frame",
    "parse_frame_ref",
    "rd_magnitude_db",
    "state_rgb",
]

# label state -> RGB (uint8): 0 outside HFOV, 1 unknown, 2 free, 3 occupied
STATE_COLOURS = np.array(
    [[0, 0, 0], [94, 60, 153], [27, 158, 150], [253, 231, 37]],
    dtype=np.uint8,
)


class VizError(RdbevError, ValueError):
    """A figure cannot be drawn (bad frame reference, missing extra)."""


@dataclass(frozen=True)
class FrameRef:
    sequence_id: str
    index: int


def parse_frame_ref(text: str) -> FrameRef:
    """``"SEQ:IDX"`` -> :class:`FrameRef`."""
    seq, sep, idx = text.rpartition(":")
    if not sep or not seq or not idx.lstrip("-").isdigit():
        raise VizError(f"--frame {text!r} must look like SEQUENCE_ID:INDEX, e.g. seq_0000-000:12")
    return FrameRef(seq, int(idx))


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise VizError("figures need the viz extra: pip install 'rdbev-data[viz]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def rd_magnitude_db(cube: np.ndarray, chirp: int = 0, rx: int = 0) -> np.ndarray:
    """(R, D) float32 magnitude in dB relative to the peak, Doppler FFT-shifted.

    ``cube`` is int16 (chirp, rx, range, doppler, 2) with the last axis (real, imag).
    """
    z = cube[chirp, rx].astype(np.float32)
    mag = np.hypot(z[..., 0], z[..., 1])
    mag = np.fft.fftshift(mag, axes=1)
    db = 20.0 * np.log10(mag + 1.0)
    return (db - db.max()).astype(np.float32)


def state_rgb(state: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 colours of a label state grid."""
    if state.dtype != np.uint8 or state.max(initial=0) > 3:
        raise VizError(f"label states must be uint8 in 0..3, got {state.dtype} max {state.max()}")
    return STATE_COLOURS[state]


def _bev_extent(grid: GridSpec) -> list[float]:
    return [
        grid.y_min_m,
        grid.y_min_m + grid.width * grid.res_m,
        grid.x_min_m,
        grid.x_min_m + grid.height * grid.res_m,
    ]


def _bev_axes(ax: Any, title: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("y [m] (left)")
    ax.set_ylabel("x [m] (forward)")
    ax.invert_xaxis()


def _rd_panel(ax: Any, cube: np.ndarray, chirp: int, label: str, rig: Any) -> None:
    db = rd_magnitude_db(cube, chirp=chirp)
    r, d = db.shape
    half = d / 2 * rig.radar.doppler_bin_mps
    ax.imshow(
        db,
        origin="lower",
        aspect="auto",
        cmap="magma",
        vmin=-60,
        vmax=0,
        extent=[-half, half, 0, r * rig.radar.range_gate_m],
        interpolation="nearest",
    )
    ax.set_title(f"RD magnitude, rx 0, chirp {label} [dB]", fontsize=9)
    ax.set_xlabel("radial velocity [m/s]")
    ax.set_ylabel("range [m]")


def _prob_panel(ax: Any, prob: np.ndarray, grid: GridSpec, title: str) -> None:
    ax.imshow(
        prob,
        origin="lower",
        cmap="viridis",
        vmin=0,
        vmax=1,
        extent=_bev_extent(grid),
        interpolation="nearest",
    )
    _bev_axes(ax, title)


def _load(dataset: Any, ref: FrameRef, res: float) -> tuple[Any, np.ndarray, np.ndarray, GridSpec]:
    ids = {s.id for s in dataset.sequences()}
    if ref.sequence_id not in ids:
        raise VizError(f"sequence {ref.sequence_id!r} not in the dataset; sequences: {sorted(ids)}")
    seq = dataset.sequence(ref.sequence_id)
    if not 0 <= ref.index < seq.n_frames:
        raise VizError(
            f"frame {ref.index} out of range for {ref.sequence_id!r} (0..{seq.n_frames - 1})"
        )
    state = np.asarray(seq.labels(format_res(res))[ref.index])
    return seq, np.asarray(seq.cube(ref.index)), state, GridSpec(res_m=res)


def _prediction(path: str | Path, ref: FrameRef, grid: GridSpec) -> np.ndarray:
    from .eval import open_predictions

    preds = open_predictions(path)
    if preds.grid.shape != grid.shape:
        raise VizError(f"{path}: predictions are for a {preds.grid.shape} grid, not {grid.shape}")
    return np.asarray(preds.probs(ref.sequence_id)[ref.index], dtype=np.float32)


def draw_frame(
    dataset: Any,
    ref: FrameRef,
    out: str | Path,
    *,
    res: float = 0.5,
    preds: str | Path | None = None,
    baseline: bool = False,
    points: bool = False,
) -> dict[str, Any]:
    """The paper's qualitative panels for one frame, written as PNG to ``out``.

    Returns what was drawn: the panels, the figure size in pixels and the ground-truth
    state counts (so a caller can check the picture against the labels)."""
    plt = _pyplot()
    seq, cube, state, grid = _load(dataset, ref, res)
    rig = dataset.rig
    panels: list[str] = ["rd", "gt"]
    if preds is not None:
        panels.append("pred")
    if baseline:
        panels.append("range-energy")
    if points:
        panels.append("points")
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 4.2), dpi=100)
    axes = np.atleast_1d(axes)
    for ax, panel in zip(axes, panels, strict=True):
        if panel == "rd":
            _rd_panel(ax, cube, 0, rig.radar.chirp_labels[0], rig)
        elif panel == "gt":
            ax.imshow(
                state_rgb(state), origin="lower", extent=_bev_extent(grid), interpolation="nearest"
            )
            _bev_axes(ax, "LiDAR BEV GT")
        elif panel == "pred":
            _prob_panel(ax, _prediction(preds, ref, grid), grid, "radar BEV prediction")  # type: ignore[arg-type]
        elif panel == "range-energy":
            from .eval.baselines import range_energy_frame

            _prob_panel(
                ax, range_energy_frame(cube, grid, rig.radar), grid, "range-energy baseline"
            )
        else:
            pts = np.asarray(seq.points(ref.index))
            keep = (pts[:, 0] >= grid.x_min_m) & (pts[:, 0] < grid.x_max_m)
            keep &= (pts[:, 1] >= grid.y_min_m) & (pts[:, 1] < grid.y_max_m)
            ax.scatter(pts[keep, 1], pts[keep, 0], s=0.2, c=pts[keep, 2], cmap="viridis")
            ax.set_xlim(grid.y_min_m, grid.y_max_m)
            ax.set_ylim(grid.x_min_m, grid.x_max_m)
            _bev_axes(ax, "LiDAR points (colour: z)")
    fig.suptitle(f"{ref.sequence_id} frame {ref.index} ({format_res(res)} m grid)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    size = fig.canvas.get_width_height()
    plt.close(fig)
    counts = np.bincount(state.ravel(), minlength=4)
    return {
        "panels": panels,
        "size_px": list(size),
        "state_counts": counts.tolist(),
        "path": str(out),
    }


def draw_chirps(
    dataset: Any,
    ref: FrameRef,
    out: str | Path,
    *,
    res: float = 0.5,
    preds: dict[str, str | Path] | None = None,
) -> dict[str, Any]:
    """The paper's chirp figure: RD of chirp A and B (rx 0) on top; below, the
    predictions of models trained on A, B and A+B where given (``preds`` maps
    "A" / "B" / "AB" to prediction stores)."""
    plt = _pyplot()
    _, cube, state, grid = _load(dataset, ref, res)
    rig = dataset.rig
    preds = preds or {}
    n_cols = max(3, len(preds))
    fig, axes = plt.subplots(2, n_cols, figsize=(3.6 * n_cols, 8.0), dpi=100)
    for c in range(min(2, cube.shape[0])):
        _rd_panel(axes[0, c], cube, c, rig.radar.chirp_labels[c], rig)
    axes[0, 2].imshow(
        state_rgb(state), origin="lower", extent=_bev_extent(grid), interpolation="nearest"
    )
    _bev_axes(axes[0, 2], "LiDAR BEV GT")
    for ax in axes[0, 3:]:
        ax.axis("off")
    drawn = []
    for col, key in enumerate(("A", "B", "AB")):
        ax = axes[1, col]
        if key in preds:
            _prob_panel(ax, _prediction(preds[key], ref, grid), grid, f"prediction, chirps {key}")
            drawn.append(key)
        else:
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(out)
    size = fig.canvas.get_width_height()
    plt.close(fig)
    return {"size_px": list(size), "predictions": drawn, "path": str(out)}
