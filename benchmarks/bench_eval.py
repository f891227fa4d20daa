"""Speed of the streaming evaluator against scikit-learn, in one process.

1. The full evaluation (AP, F1 threshold, IoU, UHR, five bands, PR curves) on M cells
   (default 90 M; the paper's validation set at 0.5 m is 4,920 x 18,240 = 89.7 M)
   streamed in frame-size pieces, for float16 and float32 scores.  A pool of 64 frames
   is cycled, so memory does not depend on the number of frames; peak RSS is printed
   (measured before part 2 allocates its N-cell arrays).
2. AP on N cells (default 10 M, all in M_sup, 5 % occupied): scikit-learn's
   ``average_precision_score`` on one array (it sorts) against ``EvalAccumulator`` fed
   frame by frame (0.5 m frames, 18,240 cells); both APs are printed with their difference.

Run: ``python benchmarks/bench_eval.py [--cells 10000000] [--stream-cells 90000000]``.
Single-threaded; numba compilation is done (and timed) before the measurements.
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from rdbev_data.config import GridSpec, default_rig
from rdbev_data.eval import EvalAccumulator, EvalResult, binning_for

T = TypeVar("T")


def _frames(
    rng: np.random.Generator, n: int, grid: GridSpec, dtype: type, p: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Frames of states 0..3 drawn with probabilities ``p`` and logistic scores."""
    states = rng.choice(np.array([0, 1, 2, 3], np.uint8), size=(n, *grid.shape), p=p)
    logits = rng.normal(-2.5, 1.5, states.shape) + 2.0 * (states == 3)
    probs = (1.0 / (1.0 + np.exp(-logits))).astype(dtype)
    return probs, states


def _timed(work: Callable[[], T]) -> tuple[T, float]:
    """What ``work()`` returns, and the seconds it took."""
    t0 = time.perf_counter()
    out = work()
    return out, time.perf_counter() - t0


def _accumulate(
    acc: EvalAccumulator, probs: Sequence[np.ndarray], states: Sequence[np.ndarray], n: int
) -> None:
    for i in range(n):
        acc.update(probs[i % len(probs)], states[i % len(states)])


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_vs_sklearn(cells: int, grid: GridSpec) -> None:
    from sklearn.metrics import average_precision_score

    rng = np.random.default_rng(0)
    n_frames = max(1, cells // (grid.height * grid.width))
    probs, states = _frames(rng, n_frames, grid, np.float16, (0.0, 0.0, 0.95, 0.05))
    radar = default_rig().radar
    acc = EvalAccumulator.for_grid(grid, radar)

    def evaluate() -> EvalResult:
        _accumulate(acc, probs, states, n_frames)
        return acc.result()

    ours, t_ours = _timed(evaluate)
    m = states >= 2
    ref, t_sk = _timed(lambda: average_precision_score(states[m] == 3, probs[m].astype(np.float64)))
    total = n_frames * grid.height * grid.width
    print(
        f"[2] {total / 1e6:.1f} M cells, all in M_sup, float16: "
        f"ours {t_ours:.2f} s (all metrics, frame by frame), scikit-learn AP only "
        f"{t_sk:.2f} s: ratio {t_sk / t_ours:.1f}x; "
        f"AP ours {ours.ap:.8f} sklearn {ref:.8f} diff {abs(ours.ap - ref):.2e}"  # type: ignore[operator]
    )


def bench_stream(cells: int, grid: GridSpec, dtype: type) -> None:
    rng = np.random.default_rng(1)
    pool_probs, pool_states = _frames(rng, 64, grid, dtype, (0.4, 0.2, 0.38, 0.02))
    n_frames = cells // (grid.height * grid.width)
    acc = EvalAccumulator.for_grid(grid, default_rig().radar, binning=binning_for(dtype))
    _, t_update = _timed(lambda: _accumulate(acc, pool_probs, pool_states, n_frames))
    r, t_result = _timed(acc.result)
    total = n_frames * grid.height * grid.width
    print(
        f"[1] {total / 1e6:.1f} M cells streamed as {n_frames} frames, {np.dtype(dtype).name}: "
        f"{t_update + t_result:.2f} s ({t_update:.2f} s accumulate, {t_result:.3f} s metrics) "
        f"= {total / (t_update + t_result) / 1e6:.0f} M cells/s; AP {r.ap:.4f} IoU {r.iou:.4f} "
        f"UHR {r.uhr:.4f}; histogram {acc.hist.nbytes / 1e6:.1f} MB; "
        f"peak RSS {_peak_rss_mb():.0f} MB"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--cells", type=int, default=10_000_000)
    parser.add_argument("--stream-cells", type=int, default=90_000_000)
    args = parser.parse_args()
    grid = GridSpec(res_m=0.5)
    t0 = time.perf_counter()
    for dtype in (np.float16, np.float32):
        warm = EvalAccumulator.for_grid(grid, default_rig().radar, binning=binning_for(dtype))
        warm.update(np.zeros(grid.shape, dtype), np.zeros(grid.shape, np.uint8))
    print(f"numba warm-up (compile or cache load): {time.perf_counter() - t0:.2f} s")
    for dtype in (np.float16, np.float32):
        bench_stream(args.stream_cells, grid, dtype)
    bench_vs_sklearn(args.cells, grid)


if __name__ == "__main__":
    main()
