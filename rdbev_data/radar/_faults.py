"""Fault injection into SMS datagram lists, to test (and demonstrate) reassembly.

Each datagram suffers at most one damage (drop, corrupt, truncate, in that order of
precedence), then an undamaged one may be duplicated (the copy right after it), then
the list is reordered by swapping datagrams at most ``max_reorder_distance`` places
apart (each datagram moves at most once).  ``corrupt`` flips
one bit of the transport header (so the CRC or a header check always catches it);
``truncate`` cuts the datagram short of H + L.  Payload corruption is not injected:
the stream carries no payload CRC, so it could not be detected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SimError
from ._headers import DEBUG_HEADER_SIZE, MIN_TRANSPORT_HEADER, START_BYTE, AppProtocol

__all__ = ["FAULT_COUNTS", "FaultSpec", "inject_faults"]

FAULT_COUNTS: tuple[str, ...] = (
    "dropped",
    "corrupted",
    "truncated",
    "duplicated",
    "reordered",
    "frames_damaged",
)


@dataclass(frozen=True)
class FaultSpec:
    """Per-datagram fault probabilities; ``max_reorder_distance`` bounds how far
    (in datagrams) a reordered datagram moves."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    truncate: float = 0.0
    max_reorder_distance: int = 3

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder", "corrupt", "truncate"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise SimError(f"fault rate {name}={value!r} must be a probability in [0, 1]")
        if self.drop + self.corrupt + self.truncate > 1.0:
            raise SimError(
                f"drop + corrupt + truncate = {self.drop + self.corrupt + self.truncate!r} "
                "exceeds 1 (each datagram suffers at most one of them)"
            )
        if not (isinstance(self.max_reorder_distance, int) and self.max_reorder_distance >= 1):
            raise SimError(
                f"max_reorder_distance {self.max_reorder_distance!r} must be an int >= 1"
            )


def _frame_key(datagram: bytes) -> int | None:
    """Frame counter of a cube-stream datagram, None for anything else."""
    if len(datagram) < MIN_TRANSPORT_HEADER or datagram[0] != START_BYTE:
        return None
    h = datagram[2]
    if datagram[5] != AppProtocol.DEBUG or len(datagram) < h + DEBUG_HEADER_SIZE:
        return None
    return int.from_bytes(datagram[h : h + 4], "big")


def inject_faults(
    datagrams: list[bytes], spec: FaultSpec, rng: np.random.Generator
) -> tuple[list[bytes], dict[str, int]]:
    """Return the faulted datagrams and the counts of what was injected.

    Counts (:data:`FAULT_COUNTS`): ``dropped``, ``corrupted``, ``truncated``,
    ``duplicated``, ``reordered`` (swaps done) and ``frames_damaged`` (distinct cube
    frame counters with at least one dropped, corrupted or truncated datagram).
    """
    n = len(datagrams)
    u = rng.random(n)
    dup = rng.random(n) < spec.duplicate
    counts = dict.fromkeys(FAULT_COUNTS, 0)
    damaged: set[int] = set()
    out: list[bytes] = []
    cut_drop = spec.drop
    cut_corrupt = cut_drop + spec.corrupt
    cut_truncate = cut_corrupt + spec.truncate
    for i, datagram in enumerate(datagrams):
        roll = u[i]
        if roll < cut_truncate:
            key = _frame_key(datagram)
            if key is not None:
                damaged.add(key)
        if roll < cut_drop:
            counts["dropped"] += 1
            continue
        if roll < cut_corrupt:
            buf = bytearray(datagram)
            h = (
                buf[2]
                if len(buf) >= 3 and MIN_TRANSPORT_HEADER <= buf[2] <= len(buf)
                else min(len(buf), 12)
            )
            if h:
                bit = int(rng.integers(0, 8 * h))
                buf[bit // 8] ^= 1 << (bit % 8)
            datagram = bytes(buf)
            counts["corrupted"] += 1
        elif roll < cut_truncate:
            full = len(datagram)
            if len(datagram) >= 5:
                full = min(full, datagram[2] + ((datagram[3] << 8) | datagram[4]))
            datagram = datagram[: int(rng.integers(1, max(full, 2)))]
            counts["truncated"] += 1
        out.append(datagram)
        if dup[i] and roll >= cut_truncate:
            out.append(datagram)
            counts["duplicated"] += 1
    if spec.reorder > 0 and len(out) > 1:
        moves = np.flatnonzero(rng.random(len(out)) < spec.reorder)
        distance = rng.integers(1, spec.max_reorder_distance + 1, size=moves.size)
        touched = np.zeros(len(out), dtype=bool)  # each datagram moves at most once
        for i, d in zip(moves.tolist(), distance.tolist(), strict=True):
            j = min(i + d, len(out) - 1)
            if j != i and not touched[i] and not touched[j]:
                out[i], out[j] = out[j], out[i]
                touched[i] = touched[j] = True
                counts["reordered"] += 1
    counts["frames_damaged"] = len(damaged)
    return out, counts
