"""The error of the view writers."""

from __future__ import annotations

from ..errors import RdbevError

__all__ = ["ViewError"]


class ViewError(RdbevError, ValueError):
    """A recording cannot be written (bad frame range, output type, missing extra)."""
