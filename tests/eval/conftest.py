"""Fixtures of the evaluator tests (helpers live in support/fakes.py)."""

from __future__ import annotations

import pytest

from rdbev_data.config import GridSpec


@pytest.fixture
def small_grid() -> GridSpec:
    return GridSpec(res_m=2.0)
