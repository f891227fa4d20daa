"""Evaluation as in the paper: predictions store, metrics, baselines, tables and plots.

- :mod:`.predictions`: the predictions store (format "rdbev-predictions" 1.0),
  :class:`PredictionWriter` / :func:`open_predictions`; a task in another process
  writes one sequence with :func:`write_sequence_group` to its :class:`SequenceTarget`.
- :mod:`.metrics`: AP (:func:`average_precision`), F1 threshold, IoU, UHR, pos_frac,
  each defined once with its formula; :mod:`.binning` says how scores are histogrammed
  (exact for float16).
- :mod:`.accumulate`: :class:`EvalAccumulator`, streaming over frames in constant memory.
- :mod:`.bands`: range and azimuth bands measured from the radar (:data:`PAPER_BANDS`).
- :func:`evaluate`: a dataset's labels against a predictions store -> :class:`EvalResult`;
  :func:`open_dataset_arg` opens a dataset given as a path or URL (or passes one on).
- :mod:`.baselines`: random prior, range-energy projection, beamform and cell prior,
  :func:`run_baseline`.
- :mod:`.report` (tables) and :mod:`.plots` (PR curves; needs the viz extra).
"""

from .accumulate import EvalAccumulator
from .bands import PAPER_BANDS, Band, cell_polar
from .baselines import BASELINES, range_energy_frame, run_baseline
from .binning import FLOAT16, FLOAT32, ScoreBinning, binning_for
from .evaluation import SPLITS, evaluate, open_dataset_arg
from .metrics import average_precision
from .plots import write_plots
from .predictions import (
    PREDICTIONS_FORMAT,
    PREDICTIONS_FORMAT_VERSION,
    Predictions,
    PredictionWriter,
    SequenceTarget,
    method_name,
    open_predictions,
    write_sequence_group,
)
from .report import band_table, format_report, main_table
from .result import METRICS_VERSION, BandResult, EvalResult, PRCurve

__all__ = [
    "BASELINES",
    "FLOAT16",
    "FLOAT32",
    "METRICS_VERSION",
    "PAPER_BANDS",
    "PREDICTIONS_FORMAT",
    "PREDICTIONS_FORMAT_VERSION",
    "SPLITS",
    "Band",
    "BandResult",
    "EvalAccumulator",
    "EvalResult",
    "PRCurve",
    "PredictionWriter",
    "Predictions",
    "ScoreBinning",
    "SequenceTarget",
    "average_precision",
    "band_table",
    "binning_for",
    "cell_polar",
    "evaluate",
    "format_report",
    "main_table",
    "method_name",
    "open_dataset_arg",
    "open_predictions",
    "range_energy_frame",
    "run_baseline",
    "write_plots",
    "write_sequence_group",
]
