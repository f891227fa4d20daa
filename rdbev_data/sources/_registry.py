"""Format registry and detection: a new container is one reader class and one line here."""

from __future__ import annotations

from pathlib import Path

from rdbev_data.errors import UnsupportedFormatError

from ._base import LogNotFoundError, LogReader, ReaderBase, read_head
from ._mcap import McapLogReader
from ._pcap import PcapReader
from ._pcapng import PcapngReader
from ._rosbag import Rosbag1Reader, Rosbag2Reader

__all__ = ["READERS", "detect_format", "open_log"]

READERS: dict[str, type[ReaderBase]] = {
    PcapReader.format: PcapReader,
    PcapngReader.format: PcapngReader,
    Rosbag1Reader.format: Rosbag1Reader,
    Rosbag2Reader.format: Rosbag2Reader,
    McapLogReader.format: McapLogReader,
}

_HEAD_BYTES = 16


def detect_format(path: str | Path) -> str:
    """The format of a log, from its magic bytes (the extension only names what the file
    should have been when its content is unknown)."""
    path = Path(path)
    if not path.exists():
        raise LogNotFoundError(f"{str(path)!r}: no such file or folder; check the path")
    head = b""
    if path.is_file():
        head = read_head(path, _HEAD_BYTES)
    for name, cls in READERS.items():
        if cls.sniff(path, head):
            return name
    if path.is_dir():
        raise UnsupportedFormatError(
            f"{str(path)!r}: a folder without metadata.yaml is not a ROS 2 bag; open it with "
            "open_recording() to read the log files inside it"
        )
    expected = [name for name, cls in READERS.items() if path.suffix.lower() in cls.extensions]
    hint = (
        f"the extension says {expected[0]!r} but the content does not match: the file is "
        "damaged or misnamed"
        if expected
        else f"supported formats are {sorted(READERS)!r}"
    )
    raise UnsupportedFormatError(
        f"{str(path)!r}: unknown log format (starts with {head[:8].hex()!r} at byte 0); {hint}"
    )


def open_log(path: str | Path, *, strict: bool = False) -> LogReader:
    """Open one log file (or ROS 2 bag directory) with the reader of its format.

    ``strict=True`` raises :class:`TruncatedLogError` at a cut instead of recording it in
    ``reader.truncated_at`` / ``reader.warnings`` (messages before the cut are delivered
    either way).
    """
    return READERS[detect_format(path)](path, strict=strict)
