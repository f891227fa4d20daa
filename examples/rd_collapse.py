"""How much of the cube the paper's RD-structure ablations leave.

    python examples/rd_collapse.py DATASET [--split val] [--frames 8]

The paper's Doppler-collapsed (range-collapsed) input replaces every value by its
complex mean over the Doppler (range) axis.  Under a window that is zero at its first
sample, as the periodic Hann of the simulator, the mean over all bins of a windowed DFT
is ``w[0] x[0] = 0``: the collapse removes every scatterer and leaves only noise and
int16 rounding.  The script prints, over ``--frames`` frames spread across the split,
the mean power per cell of the cube and of each collapsed cube (all chirps and rx), and
their ratio.
"""

from __future__ import annotations

import argparse

import numpy as np

from rdbev_data.store import open_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--split", default="val")
    parser.add_argument("--frames", type=int, default=8)
    args = parser.parse_args()
    dataset = open_dataset(args.dataset)
    infos = dataset.sequences(args.split)
    if not infos:
        raise SystemExit(f"error: {args.dataset} has no {args.split!r} sequences")
    picks = [(info.id, i) for info in infos for i in range(info.n_frames)]
    chosen = np.linspace(0, len(picks) - 1, min(args.frames, len(picks))).round().astype(int)
    cell, doppler, range_ = [], [], []
    for k in chosen:
        seq_id, frame = picks[k]
        cube = np.asarray(dataset.sequence(seq_id).cube(frame), np.float64)
        z = cube[..., 0] + 1j * cube[..., 1]  # (chirp, rx, range, doppler)
        cell.append(np.mean(np.abs(z) ** 2))
        doppler.append(np.mean(np.abs(z.mean(axis=-1)) ** 2))
        range_.append(np.mean(np.abs(z.mean(axis=-2)) ** 2))
    full = float(np.mean(cell))
    print(f"{args.dataset} ({args.split}, {len(chosen)} frames): mean cell power {full:.1f}")
    for name, values in (("Doppler-collapsed", doppler), ("range-collapsed", range_)):
        power = float(np.mean(values))
        print(f"  {name}: {power:.3f} per cell, {power / full:.1e} of the cube's")


if __name__ == "__main__":
    main()
