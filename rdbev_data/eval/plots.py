"""PR-curve figures like the paper's Fig. "pr_bands" (needs the ``viz`` extra).

matplotlib is imported only here, on first use, and drawn through the Agg canvas of a
:class:`~matplotlib.figure.Figure` (no pyplot, so no global backend is changed).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import EvalError
from .result import EvalResult, PRCurve

__all__ = [
    "plot_pr_bands",
    "plot_pr_overall",
    "pr_bands_figure",
    "pr_overall_figure",
    "write_plots",
]


def _figure(width_in: float, height_in: float) -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise EvalError(
            "plots need matplotlib: install the viz extra (pip install 'rdbev-data[viz]')"
        ) from None
    fig = Figure(figsize=(width_in, height_in), dpi=120)
    FigureCanvasAgg(fig)  # attaches itself as fig.canvas
    return fig


def _ap_text(ap: float | None) -> str:
    return "AP -" if ap is None else f"AP {ap:.2f}"


def _draw(ax: Any, curve: PRCurve | None, label: str, **style: Any) -> None:
    if curve is None:
        ax.plot([], [], label=f"{label} (no positives)", **style)
        return
    ax.step(curve.recall, curve.precision, where="post", label=label, **style)


def _axes(ax: Any, title: str) -> None:
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")


def pr_bands_figure(result: EvalResult) -> Any:
    """The figure of :func:`plot_pr_bands` (a matplotlib Figure with an Agg canvas)."""
    fig = _figure(9.0, 4.0)
    panels = {"range_m": "range bands (from the radar)", "azimuth_deg": "absolute azimuth bands"}
    axes = fig.subplots(1, len(panels))
    for ax, (quantity, title) in zip(axes, panels.items(), strict=True):
        _draw(ax, result.curve, f"Overall ({_ap_text(result.ap)})", color="black", linestyle="--")
        for band in result.bands:
            if band.definition.get("quantity") == quantity:
                _draw(ax, band.curve, f"{band.label} ({_ap_text(band.ap)})")
        _axes(ax, title)
    fig.suptitle(
        f"{result.method}: PR curves in M_sup ({result.split}, {result.res} m)", fontsize=11
    )
    fig.tight_layout()
    return fig


def plot_pr_bands(result: EvalResult, out: str | Path) -> Path:
    """One PNG: PR curves of the range bands (left) and azimuth bands (right), each panel
    with the overall curve dashed; the legend gives each curve's AP."""
    path = Path(out)
    pr_bands_figure(result).canvas.print_png(str(path))
    return path


def pr_overall_figure(results: Sequence[EvalResult]) -> Any:
    """The figure of :func:`plot_pr_overall`."""
    fig = _figure(5.0, 4.0)
    ax = fig.subplots()
    for r in results:
        _draw(ax, r.curve, f"{r.method} ({_ap_text(r.ap)})")
    _axes(ax, f"PR curves in M_sup ({results[0].split}, {results[0].res} m)")
    fig.tight_layout()
    return fig


def plot_pr_overall(results: Sequence[EvalResult], out: str | Path) -> Path:
    """One PNG: the overall PR curve of every result, AP in the legend."""
    path = Path(out)
    pr_overall_figure(results).canvas.print_png(str(path))
    return path


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower() or "method"


def write_plots(results: Sequence[EvalResult], out_dir: str | Path) -> list[Path]:
    """``pr_bands_<method>.png`` per result, plus ``pr_overall.png`` comparing all."""
    if not results:
        raise EvalError("no results to plot")
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    seen: dict[str, int] = {}
    for r in results:
        slug = _slug(r.method)
        seen[slug] = seen.get(slug, 0) + 1
        if seen[slug] > 1:
            slug = f"{slug}-{seen[slug]}"
        paths.append(plot_pr_bands(r, folder / f"pr_bands_{slug}.png"))
    paths.append(plot_pr_overall(results, folder / "pr_overall.png"))
    return paths
