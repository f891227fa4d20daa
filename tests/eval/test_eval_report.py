"""Tables (text, Markdown, compare) and PR-curve plots."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from rdbev_data.config import GridSpec, default_rig
from rdbev_data.errors import EvalError
from rdbev_data.eval import EvalAccumulator, EvalResult, band_table, format_report, main_table
from rdbev_data.eval.plots import pr_bands_figure, pr_overall_figure, write_plots


def _result(method: str, seed: int, constant: bool = False) -> EvalResult:
    rng = np.random.default_rng(seed)
    grid = GridSpec(res_m=2.0)
    states = rng.integers(0, 4, (4, *grid.shape)).astype(np.uint8)
    if constant:
        probs = np.full(states.shape, 0.25, np.float16)
    else:
        probs = np.clip(rng.random(states.shape) * 0.8 + 0.2 * (states == 3), 0, 1).astype(
            np.float16
        )
    acc = EvalAccumulator.for_grid(grid, default_rig().radar)
    acc.update(probs, states)
    return acc.result(method=method, res="2.0", split="val", sequences=1)


def test_main_table_text_and_markdown() -> None:
    ours, prior = _result("Ours", 0), _result("Random prior", 1, constant=True)
    text = main_table([prior, ours])
    lines = text.splitlines()
    assert lines[1].split() == ["Method", "AP", "↑", "IoU", "↑", "UHR", "↓"]
    assert lines[3].split()[:2] == ["Random", "prior"] and lines[3].split()[3:] == ["-", "-"]
    assert lines[4].split() == ["Ours", f"{ours.ap:.2f}", f"{ours.iou:.2f}", f"{ours.uhr:.2f}"]
    assert set(lines[0]) == {"-"} and len(lines) == 6
    md = main_table([prior, ours], "markdown", digits=3)
    assert md.splitlines()[0] == "| Method | AP ↑ | IoU ↑ | UHR ↓ |"
    assert md.splitlines()[1] == "| --- | ---: | ---: | ---: |"
    assert md.splitlines()[3] == f"| Ours | {ours.ap:.3f} | {ours.iou:.3f} | {ours.uhr:.3f} |"
    assert f"| Random prior | {prior.ap:.3f} | - | - |" in md
    with pytest.raises(EvalError, match="table format 'html' is not one of"):
        main_table([ours], "html")


def test_band_table_rows() -> None:
    r = _result("Ours", 2)
    rows = [line.split("  ")[0].strip() for line in band_table(r).splitlines()]
    labels = [x for x in rows if x and not x.startswith("-")]
    assert labels == [
        "Band",
        "Overall",
        "0-20 m",
        "20-40 m",
        "40-60 m",
        "Center (0-15 deg)",
        "Edges (15-32 deg)",
    ]
    md = band_table(r, "markdown").splitlines()
    assert md[0] == "| Band | AP ↑ | IoU ↑ | pos_frac |"
    b = r.band("20-40m")
    assert md[4] == f"| 20-40 m | {b.ap:.2f} | {b.iou:.2f} | {b.pos_frac:.2f} |"


def test_format_report_single_and_compare() -> None:
    one = format_report([_result("Ours", 3)])
    assert one.startswith("split val; 2.0 m grid; 4 frames;") and "Overall" in one
    assert "F1 thresholds: Ours 0." in one
    both = format_report([_result("A", 3), _result("B", 4)], "markdown")
    assert "Overall" not in both and "| A |" in both and "| B |" in both
    with pytest.raises(EvalError, match="no results to report"):
        format_report([])


def test_none_prints_dash() -> None:
    empty = EvalAccumulator((2, 2)).result(method="Empty")
    assert main_table([empty]).splitlines()[3].split() == ["Empty", "-", "-", "-"]


def test_plots(tmp_path: Path) -> None:
    results = [_result("Ours", 5), _result("Ours", 6), _result("Random prior", 7, constant=True)]
    fig = pr_bands_figure(results[0])
    left, right = (ax.get_legend_handles_labels()[1] for ax in fig.axes)
    b = results[0].band("0-20m")
    assert left[0] == f"Overall (AP {results[0].ap:.2f})" and left[1] == f"0-20 m (AP {b.ap:.2f})"
    assert len(left) == 4 and len(right) == 3 and right[1].startswith("Center (0-15 deg) (AP ")
    assert len(pr_overall_figure(results).axes[0].lines) == 3
    paths = write_plots(results, tmp_path / "figs")
    assert [p.name for p in paths] == [
        "pr_bands_ours.png",
        "pr_bands_ours-2.png",
        "pr_bands_random-prior.png",
        "pr_overall.png",
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(EvalError, match="no results to plot"):
        write_plots([], tmp_path)


def test_plots_without_matplotlib(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(EvalError, match=r"plots need matplotlib: install the viz extra"):
        write_plots([_result("Ours", 8)], tmp_path)
