"""Counters of the cube assembler, per UDP port: what ``rdbev inspect`` reports."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, overload

from ._bulk import BAD_REASONS
from ._headers import PORT_ID_CUBE, PORT_ID_FOOTER, PORT_ID_TARGET_LIST, AppProtocol

__all__ = ["APP_PROTOCOL_NAMES", "AssemblyStats", "FRAME_REASONS", "PORT_NAMES", "PortStats"]

# What the application protocol byte of the transport header says, as the vendor's
# communication library names its protocol types (docs/RADAR_WIRE_FORMAT.md, sources);
# rdbev decodes 5 (cubes) and reads the port header of 8.
APP_PROTOCOL_NAMES: dict[int, str] = {
    AppProtocol.DEBUG: "debug stream",
    AppProtocol.LOG: "log messages",
    7: "alive",
    AppProtocol.PORT_DATA: "port data",
    9: "interview",
    10: "download",
    11: "time sync",
    12: "data stream",
    13: "instruction",
}
# What a port id names, as far as public documents name it (the same sources).
PORT_NAMES: dict[int, str] = {
    PORT_ID_CUBE: "radar cube",  # start of a cube frame (debug stream)
    46: "instructions",  # requests to and responses from the sensor
    PORT_ID_FOOTER: "cube bin properties",  # end of a cube frame (debug stream)
    PORT_ID_TARGET_LIST: "target list",
}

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
    by the port id of their port header (app 8 datagrams, app 5 start and footer);
    :attr:`holds_cube` says whether any is part of a cube stream (app 5).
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

    @property
    def holds_cube(self) -> bool:
        """Whether the port carried debug-stream datagrams, the only ones with cubes."""
        return self.app_protocols.get(AppProtocol.DEBUG, 0) > 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every key a string; values are ints, dicts of ints, the names of
        the application protocols and port ids seen (``"unknown"`` for one no public
        document names) and ``holds_cube``."""
        return {
            "datagrams": self.datagrams,
            "valid_datagrams": self.valid_datagrams,
            "bytes": self.bytes,
            "bad_datagrams": self.bad_datagrams,
            "bad_by_reason": dict(self.bad_by_reason),
            "crc_errors": self.crc_errors,
            "app_protocols": {str(k): v for k, v in sorted(self.app_protocols.items())},
            "port_ids": {str(k): v for k, v in sorted(self.port_ids.items())},
            "app_protocol_names": {
                str(k): APP_PROTOCOL_NAMES.get(k, "unknown") for k in sorted(self.app_protocols)
            },
            "port_names": {str(k): PORT_NAMES.get(k, "unknown") for k in sorted(self.port_ids)},
            "holds_cube": self.holds_cube,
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


class _Total:
    """A read-only attribute of :class:`AssemblyStats`: the sum over its ports of the
    :class:`PortStats` attribute of the same name."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, stats: None, owner: type) -> _Total: ...

    @overload
    def __get__(self, stats: AssemblyStats, owner: type | None = None) -> int: ...

    def __get__(self, stats: AssemblyStats | None, owner: type | None = None) -> int | _Total:
        return self if stats is None else stats._total(self.name)

    def __set__(self, stats: AssemblyStats, value: int) -> None:
        raise AttributeError(
            f"AssemblyStats.{self.name} is a total over the ports; set it on one port: "
            f"stats.port(udp_port).{self.name}"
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

    datagrams = _Total()
    bad_datagrams = _Total()
    crc_errors = _Total()
    frames_complete = _Total()
    frames_incomplete = _Total()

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
