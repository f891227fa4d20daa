"""The root record (``attributes["rdbev"]`` of the root group) and JSON helpers."""

from __future__ import annotations

import dataclasses
import datetime
import math
import uuid
from typing import Any

import numpy as np

from .. import __version__
from ..config import RigConfig, SplitConfig, SyncConfig, rig_to_dict
from ..errors import DatasetError
from ._layout import FORMAT_NAME, FORMAT_VERSION, SUPPORTED_MAJOR
from ._schemas import schema_problems

__all__ = ["check_root_record", "new_root_record", "now_iso", "plain_json"]

ROOT_KEY = "rdbev"


def now_iso() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def plain_json(value: Any, where: str) -> Any:
    """``value`` with numpy scalars and arrays, tuples and paths made plain JSON;
    anything else that JSON cannot hold is a :class:`DatasetError` naming ``where``."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int | np.integer) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, float | np.floating):
        number = float(value)
        if not math.isfinite(number):
            raise DatasetError(f"{where}: {number!r} is not a finite number; JSON cannot hold it")
        return number
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise DatasetError(f"{where}: key {key!r} is not text")
            out[key] = plain_json(item, f"{where}.{key}")
        return out
    if isinstance(value, list | tuple | np.ndarray):
        items = value.tolist() if isinstance(value, np.ndarray) else value
        return [plain_json(item, f"{where}[{i}]") for i, item in enumerate(items)]
    if hasattr(value, "__fspath__"):
        return str(value)
    raise DatasetError(f"{where}: {type(value).__name__} value {value!r} cannot be stored as JSON")


def new_root_record(
    *, rig: RigConfig, sync: SyncConfig, split: SplitConfig, sources: list[dict[str, Any]]
) -> dict[str, Any]:
    """The record of a dataset being written (``complete`` false until finalized)."""
    record = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "toolkit_version": __version__,
        "dataset_id": str(uuid.uuid4()),
        "created": now_iso(),
        "complete": False,
        "rig": rig_to_dict(rig),
        "sync": plain_json(dataclasses.asdict(sync), "sync"),
        "split": plain_json(dataclasses.asdict(split), "split"),
        "sources": plain_json(list(sources), "sources"),
    }
    problems = schema_problems(record, "dataset", "dataset record")
    if problems:
        raise DatasetError("; ".join(problems[:5]))
    return record


def check_root_record(attrs: dict[str, Any], where: str) -> dict[str, Any]:
    """The root record of an rdbev dataset, or a :class:`DatasetError` saying what is
    wrong with it and what to do."""
    record = attrs.get(ROOT_KEY)
    if not isinstance(record, dict) or record.get("format") != FORMAT_NAME:
        raise DatasetError(
            f"{where} is a zarr group but not an rdbev dataset (no attributes['rdbev'] with "
            f"format {FORMAT_NAME!r}); make one with `rdbev ingest`"
        )
    version = record.get("format_version")
    major = str(version).split(".")[0]
    if not isinstance(version, str) or major != str(SUPPORTED_MAJOR):
        raise DatasetError(
            f"{where}: dataset format_version {version!r} is not supported by rdbev "
            f"{__version__} (reads {SUPPORTED_MAJOR}.x): upgrade rdbev (pip install -U rdbev-data) "
            "or re-ingest the logs with this version"
        )
    if record.get("complete") is not True:
        raise DatasetError(
            f"{where}: the dataset is not finalized (an ingest was interrupted or is still "
            "running); rerun the same `rdbev ingest` command to finish it"
        )
    return record
