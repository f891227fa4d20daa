"""Fault specifications as text, the ``--faults`` option of ``rdbev simulate``."""

from __future__ import annotations

from ..errors import SimError
from ..radar import FaultSpec
from ._keyvalues import parse_key_values

__all__ = ["FAULT_KEYS", "parse_fault_spec"]

# text key -> FaultSpec field (sorted: errors list the keys in this order)
FAULT_KEYS: dict[str, str] = {
    "corrupt": "corrupt",
    "distance": "max_reorder_distance",
    "drop": "drop",
    "dup": "duplicate",
    "duplicate": "duplicate",
    "max_reorder_distance": "max_reorder_distance",
    "reorder": "reorder",
    "truncate": "truncate",
}


def parse_fault_spec(text: str) -> FaultSpec:
    """``"drop=0.01,dup=0.005,reorder=0.01,corrupt=0.001"`` -> a
    :class:`rdbev_data.radar.FaultSpec` (rates are per datagram; ``distance`` is the
    largest reorder distance in datagrams).  Keys: see :data:`FAULT_KEYS`."""
    example = "drop=0.01,dup=0.005"
    values = parse_key_values(text, "fault", FAULT_KEYS, example, {"max_reorder_distance"})
    if not values:
        raise SimError(f"no faults in {text!r}; give e.g. {example}")
    return FaultSpec(**values)
