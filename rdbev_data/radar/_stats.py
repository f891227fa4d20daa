"""Counters of the cube assembler, per UDP port: what ``rdbev inspect`` reports."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ._bulk import BAD_REASONS

__all__ = ["AssemblyStats", "FRAME_REASONS", "PortStats"]

# Why a frame is incomplete, in the order they are checked (a frame gets the first).
FRAME_REASONS: tuple[str, ...] = (
    "bad_header",  # start-of-frame or footer headers unreadable or inconsistent
    "missing_start",  # the start-of-frame datagram never arrived
    "counter_jump",  # message counters inconsistent with one frame (sensor restart, mixing)
    "missing_data",  # cube bytes up to the volume did not all arrive
    "missing_footer",  # all data arrived but the footer did not
)


def _zeros(keys: tuple[str, ...]) -> dict[str, int]:
    return dict.fromkeys(keys, 0)


@dataclass
class PortStats:
    """Counters of one UDP port (-1: port not known).

    ``bad_by_reason`` counts bad datagrams by :data:`~._bulk.BAD_REASONS`;
    ``app_protocols`` and ``port_ids`` count good datagrams by application protocol and
    by the port id of their port header (app 8 datagrams, app 5 start and footer).
    ``frames_incomplete`` = sum of ``incomplete_by_reason``; of those, ``frames_dropped``
    (by reason) were not returned and ``frames_kept_incomplete`` were (keep_incomplete).
    ``duplicate_datagrams`` repeated a message counter inside an open frame;
    ``late_datagrams`` belonged to a frame already finished; ``frames_lost`` counts
    frame counters skipped entirely, ``frame_counter_resets`` large jumps of it.
    """

    datagrams: int = 0
    bytes: int = 0
    bad_by_reason: dict[str, int] = field(default_factory=lambda: _zeros(BAD_REASONS))
    app_protocols: dict[int, int] = field(default_factory=dict)
    port_ids: dict[int, int] = field(default_factory=dict)
    segmented_datagrams: int = 0
    duplicate_datagrams: int = 0
    late_datagrams: int = 0
    frames_complete: int = 0
    frames_incomplete: int = 0
    incomplete_by_reason: dict[str, int] = field(default_factory=lambda: _zeros(FRAME_REASONS))
    frames_dropped: dict[str, int] = field(default_factory=lambda: _zeros(FRAME_REASONS))
    frames_kept_incomplete: int = 0
    frames_fallback_order: int = 0
    frames_lost: int = 0
    frame_counter_resets: int = 0

    @property
    def bad_datagrams(self) -> int:
        return sum(self.bad_by_reason.values())

    @property
    def valid_datagrams(self) -> int:
        return self.datagrams - self.bad_datagrams

    @property
    def crc_errors(self) -> int:
        return self.bad_by_reason["crc"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every key a string, every value an int or a dict of ints."""
        return {
            "datagrams": self.datagrams,
            "valid_datagrams": self.valid_datagrams,
            "bytes": self.bytes,
            "bad_datagrams": self.bad_datagrams,
            "bad_by_reason": dict(self.bad_by_reason),
            "crc_errors": self.crc_errors,
            "app_protocols": {str(k): v for k, v in sorted(self.app_protocols.items())},
            "port_ids": {str(k): v for k, v in sorted(self.port_ids.items())},
            "segmented_datagrams": self.segmented_datagrams,
            "duplicate_datagrams": self.duplicate_datagrams,
            "late_datagrams": self.late_datagrams,
            "frames_complete": self.frames_complete,
            "frames_incomplete": self.frames_incomplete,
            "incomplete_by_reason": dict(self.incomplete_by_reason),
            "frames_dropped": dict(self.frames_dropped),
            "frames_kept_incomplete": self.frames_kept_incomplete,
            "frames_fallback_order": self.frames_fallback_order,
            "frames_lost": self.frames_lost,
            "frame_counter_resets": self.frame_counter_resets,
        }


_TOTALS = (
    "datagrams",
    "valid_datagrams",
    "bad_datagrams",
    "crc_errors",
    "frames_complete",
    "frames_incomplete",
    "frames_kept_incomplete",
    "duplicate_datagrams",
    "late_datagrams",
)


@dataclass
class AssemblyStats:
    """Per UDP port :class:`PortStats`, plus totals over all ports."""

    ports: dict[int, PortStats] = field(default_factory=dict)

    def port(self, udp_port: int) -> PortStats:
        """The counters of ``udp_port``, created on first use."""
        stats = self.ports.get(udp_port)
        if stats is None:
            stats = self.ports[udp_port] = PortStats()
        return stats

    def _total(self, name: str) -> int:
        return sum(int(getattr(p, name)) for p in self.ports.values())

    @property
    def datagrams(self) -> int:
        return self._total("datagrams")

    @property
    def bad_datagrams(self) -> int:
        return self._total("bad_datagrams")

    @property
    def crc_errors(self) -> int:
        return self._total("crc_errors")

    @property
    def frames_complete(self) -> int:
        return self._total("frames_complete")

    @property
    def frames_incomplete(self) -> int:
        return self._total("frames_incomplete")

    def to_dict(self) -> dict[str, Any]:
        """``{"ports": {"<udp port>": PortStats.to_dict()}, "totals": {...}}``."""
        totals: dict[str, Any] = {name: self._total(name) for name in _TOTALS}
        for name in ("bad_by_reason", "incomplete_by_reason", "frames_dropped"):
            merged: dict[str, int] = {}
            for p in self.ports.values():
                for key, value in getattr(p, name).items():
                    merged[key] = merged.get(key, 0) + value
            totals[name] = merged
        return {
            "ports": {str(k): v.to_dict() for k, v in sorted(self.ports.items())},
            "totals": totals,
        }
