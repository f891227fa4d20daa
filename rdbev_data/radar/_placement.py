"""Where the data bytes of a frame go, and which frames finished lately."""

from __future__ import annotations

from collections import deque

import numpy as np

from ._headers import DebugFlag

__all__ = ["RECENT_FRAMES", "RecentFrames", "exclusive_cumsum", "place_after_gap"]

RECENT_FRAMES = 128  # finished frame counters remembered per port, to spot late datagrams


class RecentFrames:
    """The last :data:`RECENT_FRAMES` finished frame counters of a port (a set with
    first-in first-out eviction)."""

    def __init__(self) -> None:
        self._order: deque[int] = deque()
        self._members: set[int] = set()

    def add(self, fc: int) -> None:
        if fc in self._members:
            return
        self._order.append(fc)
        self._members.add(fc)
        if len(self._order) > RECENT_FRAMES:
            self._members.discard(self._order.popleft())

    def __contains__(self, fc: object) -> bool:
        return fc in self._members


def exclusive_cumsum(values: np.ndarray, first: int) -> np.ndarray:
    """``first + sum(values[:i])`` for every i: where consecutive pieces start."""
    out = np.empty_like(values)
    if values.size:
        out[0] = first
        np.cumsum(values[:-1], out=out[1:])
        out[1:] += first
    return out


def place_after_gap(
    keys: np.ndarray, length: np.ndarray, dflag: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(kept rows mask, offsets after the start's data) for data with counter gaps.

    When all full data datagrams have one size u (and none is longer), datagram k
    starts at (k - 1) * u; otherwise only the gap-free prefix is placed.
    """
    sizes = np.unique(length[dflag == DebugFlag.DATA])
    if sizes.size == 1 and bool((length <= sizes[0]).all()):
        return np.ones(keys.size, dtype=bool), (keys - 1) * int(sizes[0])
    consecutive = keys == np.arange(1, keys.size + 1)
    n_ok = keys.size if consecutive.all() else int(np.argmin(consecutive))
    keep = np.zeros(keys.size, dtype=bool)
    keep[:n_ok] = True
    return keep, exclusive_cumsum(length[keep], 0)
