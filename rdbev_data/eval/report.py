"""Tables like the paper's: the main table (Method | AP | IoU | UHR) and the band table
(Band | AP | IoU | pos_frac), as aligned plain text or Markdown.

A missing value (None: undefined, see :mod:`rdbev_data.eval.metrics`) prints as "-".
For a method whose scores are constant (``constant_scores``, e.g. the random prior)
the F1 threshold selects every cell, so, as in the paper's Table I, IoU and UHR print
as "-" (the JSON output still holds the numbers).
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import EvalError
from .result import EvalResult

__all__ = ["FORMATS", "band_table", "caption", "format_report", "main_table"]

FORMATS = ("text", "markdown")


def _num(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _render(header: list[str], rows: list[list[str] | None], fmt: str) -> str:
    """Rows of cells (None = a horizontal rule, text only); first column left-aligned."""
    if fmt not in FORMATS:
        raise EvalError(f"table format {fmt!r} is not one of {FORMATS}")
    body = [row for row in rows if row is not None]
    if fmt == "markdown":
        lines = ["| " + " | ".join(header) + " |"]
        lines.append("|" + "|".join([" --- "] + [" ---: "] * (len(header) - 1)) + "|")
        lines += ["| " + " | ".join(row) + " |" for row in body]
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = [c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True)]
        return "  ".join([first, *rest]).rstrip()

    rule = "-" * (sum(widths) + 2 * (len(widths) - 1))
    lines = [rule, line(header), rule]
    lines += [rule if row is None else line(row) for row in rows]
    lines.append(rule)
    return "\n".join(lines)


def main_table(results: Sequence[EvalResult], fmt: str = "text", digits: int = 2) -> str:
    """Method | AP | IoU | UHR, one row per result (the paper's Table I)."""
    rows: list[list[str] | None] = []
    for r in results:
        iou = None if r.constant_scores else r.iou
        uhr = None if r.constant_scores else r.uhr
        rows.append([r.method, _num(r.ap, digits), _num(iou, digits), _num(uhr, digits)])
    return _render(["Method", "AP ↑", "IoU ↑", "UHR ↓"], rows, fmt)


def band_table(result: EvalResult, fmt: str = "text", digits: int = 2) -> str:
    """Band | AP | IoU | pos_frac: overall, then range bands, then azimuth bands."""
    hide_iou = result.constant_scores
    rows: list[list[str] | None] = [
        [
            "Overall",
            _num(result.ap, digits),
            _num(None if hide_iou else result.iou, digits),
            _num(result.pos_frac, digits),
        ]
    ]
    kind = None
    for band in result.bands:
        quantity = band.definition.get("quantity")
        if quantity != kind:
            rows.append(None)
            kind = quantity
        rows.append(
            [
                band.label,
                _num(band.ap, digits),
                _num(None if hide_iou else band.iou, digits),
                _num(band.pos_frac, digits),
            ]
        )
    return _render(["Band", "AP ↑", "IoU ↑", "pos_frac"], rows, fmt)


def caption(results: Sequence[EvalResult]) -> str:
    """One line saying what was evaluated: split, resolution, frames, cells, threshold."""
    first = results[0]
    parts = [
        f"split {first.split}",
        f"{first.res} m grid",
        f"{first.frames} frames",
        f"{first.cells} M_sup cells",
        f"{first.unknown_cells} unknown cells",
    ]
    thresholds = ", ".join(
        f"{r.method} {r.threshold:.4g}" if r.threshold is not None else f"{r.method} -"
        for r in results
    )
    return "; ".join(parts) + f"; F1 thresholds: {thresholds}"


def format_report(results: Sequence[EvalResult], fmt: str = "text", digits: int = 2) -> str:
    """The caption, then for one result the main and band tables, for several the main
    (compare) table."""
    if not results:
        raise EvalError("no results to report")
    parts = [caption(results), main_table(results, fmt, digits)]
    if len(results) == 1:
        parts.append(band_table(results[0], fmt, digits))
    return "\n\n".join(parts)
