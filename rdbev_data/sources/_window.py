"""Sequential reading of a file in windows for record-walking kernels.

A kernel walks the complete records of ``buf[pos:end]`` and reports where it stopped and
why (:data:`END`, :data:`INCOMPLETE` with the bytes it needs, :data:`FULL` when its output
arrays are full, :data:`CORRUPT`, :data:`SPECIAL` for a record the Python side handles).
:class:`Window` keeps the unread tail and appends the next bytes of the file, so memory
stays bounded by the window size whatever the file size.
"""

from __future__ import annotations

from io import BufferedIOBase

import numba
import numpy as np

__all__ = [
    "CORRUPT",
    "END",
    "FULL",
    "INCOMPLETE",
    "SPECIAL",
    "WINDOW_BYTES",
    "Window",
    "stop_before_record",
]

END, INCOMPLETE, FULL, CORRUPT, SPECIAL = 0, 1, 2, 3, 4
WINDOW_BYTES = 16 << 20


@numba.njit(cache=True, nogil=True, inline="always")
def stop_before_record(
    pos: int, end: int, n: int, cap: int, header_bytes: int, need: int
) -> tuple[int, int]:
    """The checks every walker makes before the record at ``pos``, having written ``n``
    of ``cap`` records: ``(status, need)`` to return with (:data:`END` at ``end``,
    :data:`FULL`, :data:`INCOMPLETE` needing ``need`` bytes when fewer than
    ``header_bytes`` are left), or ``(-1, 0)`` when the record header can be read."""
    if pos == end:
        return END, 0
    if n == cap:
        return FULL, 0
    if pos + header_bytes > end:
        return INCOMPLETE, need
    return -1, 0


class Window:
    """``buf`` holds file bytes ``[base, base + len(buf))``; ``eof`` once the file is spent."""

    def __init__(self, f: BufferedIOBase, offset: int, window_bytes: int = WINDOW_BYTES) -> None:
        self._f = f
        self._window_bytes = window_bytes
        f.seek(offset)
        self.base = offset
        self.buf = np.empty(0, np.uint8)
        self.eof = False
        self.fill(0)

    def fill(self, pos: int, need: int = 0) -> int:
        """Drop ``buf[:pos]``, read at least ``need`` more bytes from ``pos`` on (or a
        window's worth); returns the new position of ``pos`` (0)."""
        keep = self.buf[pos:]
        want = max(self._window_bytes, need - keep.shape[0])
        new = np.empty(keep.shape[0] + want, np.uint8)
        new[: keep.shape[0]] = keep
        view = new.data[keep.shape[0] :]
        got = 0
        while got < want:
            k = self._f.readinto(view[got:])
            if not k:
                break
            got += k
        self.eof = got < want
        self.base += pos
        self.buf = new[: keep.shape[0] + got]
        return 0

    @property
    def end(self) -> int:
        return int(self.buf.shape[0])
