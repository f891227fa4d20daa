"""``KEY=VALUE,KEY=VALUE`` texts: the ``--faults`` and ``--mount-error`` options."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

from ..errors import SimError

__all__ = ["parse_key_values"]


def parse_key_values(
    text: str,
    what: str,
    fields: Mapping[str, str],
    example: str,
    integers: Collection[str] = (),
) -> dict[str, Any]:
    """``{field: number}`` of a comma-separated ``KEY=VALUE`` text (empty items skipped).

    Keys are case-insensitive and ``fields`` maps each (in the order an error lists them)
    to its field; the fields in ``integers`` take integers, the others floats.  A bad
    item, a field given twice or a value that is no number raises :class:`SimError`
    naming ``what`` and the item, with ``example``.
    """
    values: dict[str, Any] = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        key, sep, raw = item.partition("=")
        key = key.strip().lower()
        if not sep or key not in fields:
            raise SimError(
                f"{what} {item!r} is not KEY=VALUE with KEY one of {', '.join(fields)}; "
                f"e.g. {example}"
            )
        field = fields[key]
        if field in values:
            raise SimError(f"{what} {field!r} given twice in {text!r}")
        try:
            values[field] = int(raw) if field in integers else float(raw)
        except ValueError:
            raise SimError(f"{what} {key}={raw.strip()!r} is not a number") from None
    return values
