"""The JSON Schemas (draft 2020-12) of dataset format 1.0, shipped in ``rdbev_schemas``.

``dataset`` is the root record, ``sequence`` a sequence group's attributes, ``labels``
a label group's attributes, ``index`` one row of ``index.parquet`` (with each column's
Arrow type under ``x-arrow-type``).
"""

from __future__ import annotations

import functools
import importlib.resources
import json
from typing import Any

from jsonschema import Draft202012Validator

__all__ = ["SCHEMA_NAMES", "load_schema", "schema_problems"]

SCHEMA_NAMES = ("dataset", "sequence", "labels", "index")


@functools.cache
def load_schema(name: str) -> dict[str, Any]:
    """The schema ``name`` (one of :data:`SCHEMA_NAMES`) as a dict."""
    if name not in SCHEMA_NAMES:
        raise ValueError(f"unknown schema {name!r}; known: {', '.join(SCHEMA_NAMES)}")
    text = (
        importlib.resources.files("rdbev_schemas")
        .joinpath(f"{name}.schema.json")
        .read_text("utf-8")
    )
    schema: dict[str, Any] = json.loads(text)
    return schema


@functools.cache
def _validator(name: str) -> Draft202012Validator:
    # The schemas ship with the package; tests check them against the metaschema.
    return Draft202012Validator(load_schema(name))


def schema_problems(record: Any, name: str, where: str) -> list[str]:
    """Every way ``record`` breaks schema ``name``, as lines starting with ``where``."""
    problems = []
    for error in sorted(_validator(name).iter_errors(record), key=lambda e: list(map(str, e.path))):
        field = "/".join(str(p) for p in error.path) or "(record)"
        problems.append(f"{where}: {field}: {_short(error.message)} (schema {name}.schema.json)")
    return problems


def _short(message: str, limit: int = 200) -> str:
    return message if len(message) <= limit else message[: limit - 3] + "..."
