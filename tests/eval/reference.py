"""Plain-numpy twins of the numba kernels of the evaluator (``rdbev_data/eval/_kernels.py``)
and of the beamform baseline (``rdbev_data/beamform.py``)."""

from __future__ import annotations

import numpy as np


def histograms_reference(probs, states, cell_bands, n_bands, binning):  # type: ignore[no-untyped-def]
    """The evaluator's histograms (``rdbev_data/eval/_kernels.py``) by np.bincount per
    mask: the definition the numba kernel must match exactly."""
    n_bins = binning.n_bins
    bins = binning.bins_of(probs).reshape(-1)
    s = states.reshape(-1)
    cb = np.broadcast_to(cell_bands.reshape(1, -1), states.reshape(states.shape[0], -1).shape)
    cb = cb.reshape(-1).astype(np.int64)
    hist = np.zeros((3 + 2 * n_bands, n_bins), np.int64)
    hist[0] = np.bincount(bins[s == 2], minlength=n_bins)
    hist[1] = np.bincount(bins[s == 3], minlength=n_bins)
    hist[2] = np.bincount(bins[s == 1], minlength=n_bins)
    for b in range(n_bands):
        inside = (cb >> b) & 1 == 1
        hist[3 + 2 * b] = np.bincount(bins[inside & (s == 2)], minlength=n_bins)
        hist[4 + 2 * b] = np.bincount(bins[inside & (s == 3)], minlength=n_bins)
    sup = s >= 2
    raw = binning.raw_bits(probs).reshape(-1).astype(np.int64)
    raw[raw == binning.neg_zero_bits] = 0
    low = raw & ((1 << binning.shift) - 1)
    pairs = np.unique(np.stack([bins[sup], low[sup]]), axis=1)
    mixed = np.bincount(pairs[0], minlength=n_bins) > 1
    return hist, mixed


def reference_power(cube: np.ndarray, steering: np.ndarray, chirps: list[int]) -> np.ndarray:
    """The beamforming kernel (``rdbev_data/beamform.py``) in plain numpy: the sum over
    chirps and Doppler of |a^H x|^2, in complex128."""
    x = cube[..., 0].astype(np.float64) + 1j * cube[..., 1].astype(np.float64)
    beams = np.einsum("kn,cnrd->ckrd", steering.conj().astype(np.complex128), x[chirps])
    return (np.abs(beams) ** 2).sum(axis=(0, 3)).T
