"""Error types of rdbev: one root, one subclass per concern.

Every error a user can cause (bad input file, bad option, bad dataset) is an
:class:`RdbevError`; the CLI prints its message as one line and exits 1.  Messages
name the file, the position and what to do.  Subclasses also inherit the standard
exception type where one fits, so callers may catch either.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DatasetError",
    "DatasetNotFoundError",
    "DecodeError",
    "EvalError",
    "LabelError",
    "ModelError",
    "RdbevError",
    "SimError",
    "SourceError",
    "UnsupportedFormatError",
    "WorkerError",
]


class RdbevError(Exception):
    """Root of every error rdbev raises on purpose."""


class ConfigError(RdbevError, ValueError):
    """A rig or stage configuration is invalid (unknown key, wrong type, bad value)."""


class SourceError(RdbevError):
    """A raw log cannot be read (missing, truncated, unknown container)."""


class UnsupportedFormatError(SourceError, ValueError):
    """A file is not in any log format rdbev reads."""


class DecodeError(RdbevError, ValueError):
    """A message or datagram could not be decoded."""


class DatasetError(RdbevError):
    """A dataset is malformed or does not fit the request."""


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    """No dataset at the given location."""


class LabelError(RdbevError):
    """Label generation failed or labels are missing."""


class WorkerError(RdbevError, RuntimeError):
    """A worker process of a parallel run died mid-task (killed, out of memory)."""


class EvalError(RdbevError, ValueError):
    """Predictions or labels do not fit the evaluation."""


class ModelError(RdbevError):
    """Training or prediction failed (bad checkpoint, missing torch, ...)."""


class SimError(RdbevError, ValueError):
    """Simulator options are invalid."""
