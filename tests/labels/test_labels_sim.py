"""Labels of simulated scans against the simulator's true occupancy, inside M_sup.

The truth (rdbev_data.sim) marks every cell that a footprint overlaps by any area,
seen or not.  Measured on these 6 scans (3 scenes x 2, 0.5 m, default rig and label
config): precision 0.974 and recall 0.711 for the occupied class (810 true positives).
Every false positive lies next to a true footprint cell and most misses lie next to a
found cell (slivers of footprints whose returns fall in the neighbouring cell), so with
one cell of tolerance precision is 1.000 and recall 0.881.  The remaining misses are objects
that no LiDAR beam hit although the 2D ray over them reached farther (low objects
between beams), which a BEV ray caster cannot know.  The floors sit a few points under
the measurements so that a change to the kernels or the simulator that costs real
accuracy fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

sim = pytest.importorskip(
    "rdbev_data.sim", reason="the simulator (rdbev_data.sim) is not importable yet"
)

from rdbev_data.config import GridSpec  # noqa: E402
from rdbev_data.labels import FrameLabeler  # noqa: E402


def _dilate(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    padded = np.pad(mask, 1)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            out |= padded[1 + di : 1 + di + mask.shape[0], 1 + dj : 1 + dj + mask.shape[1]]
    return out


@pytest.mark.slow
def test_labels_agree_with_simulated_truth_inside_m_sup() -> None:
    grid = GridSpec(0.5)
    tp = fp = fn = fp_far = fn_far = 0
    for seed in range(3):
        seq = sim.SequenceSim(0, seconds=0.2, seed=seed)
        labeler = FrameLabeler(grid, seq.rig.radar, seq.rig.labels)
        for j in range(seq.n_lidar):
            states = labeler.label(seq.lidar_scan(j).scan.points())
            truth = seq.truth(j, grid).occupancy > 0
            sup, pred = states >= 2, states == 3
            assert not (pred & ~sup).any()
            tp += int((pred & truth).sum())
            fp += int((pred & ~truth).sum())
            fn += int((~pred & truth & sup).sum())
            fp_far += int((pred & ~_dilate(truth)).sum())
            fn_far += int((~pred & truth & sup & ~_dilate(pred)).sum())
    assert labeler.counters.frames == 2 and tp > 500
    precision, recall = tp / (tp + fp), tp / (tp + fn)
    assert precision >= 0.93, precision
    assert recall >= 0.6, recall
    assert tp / (tp + fp_far) >= 0.99  # within one cell
    assert tp / (tp + fn_far) >= 0.8
