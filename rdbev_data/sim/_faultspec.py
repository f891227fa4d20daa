"""Fault specifications as text, the ``--faults`` option of ``rdbev simulate``."""

from __future__ import annotations

from typing import Any

from ..errors import SimError
from ..radar import FaultSpec

__all__ = ["FAULT_KEYS", "parse_fault_spec"]

# text key -> FaultSpec field
FAULT_KEYS: dict[str, str] = {
    "drop": "drop",
    "dup": "duplicate",
    "duplicate": "duplicate",
    "reorder": "reorder",
    "corrupt": "corrupt",
    "truncate": "truncate",
    "distance": "max_reorder_distance",
    "max_reorder_distance": "max_reorder_distance",
}


def parse_fault_spec(text: str) -> FaultSpec:
    """``"drop=0.01,dup=0.005,reorder=0.01,corrupt=0.001"`` -> a
    :class:`rdbev_data.radar.FaultSpec` (rates are per datagram; ``distance`` is the
    largest reorder distance in datagrams).  Keys: see :data:`FAULT_KEYS`."""
    values: dict[str, Any] = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        key, sep, raw = item.partition("=")
        key = key.strip().lower()
        if not sep or key not in FAULT_KEYS:
            raise SimError(
                f"fault {item!r} is not KEY=VALUE with KEY one of {', '.join(sorted(FAULT_KEYS))}; "
                "e.g. drop=0.01,dup=0.005"
            )
        field = FAULT_KEYS[key]
        if field in values:
            raise SimError(f"fault {field!r} given twice in {text!r}")
        try:
            values[field] = int(raw) if field == "max_reorder_distance" else float(raw)
        except ValueError:
            raise SimError(f"fault {key}={raw.strip()!r} is not a number") from None
    if not values:
        raise SimError(f"no faults in {text!r}; give e.g. drop=0.01,dup=0.005")
    return FaultSpec(**values)
