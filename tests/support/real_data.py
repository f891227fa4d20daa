"""Where the tests find the real recordings (published by others, not in the repository).

The folder is ``$RDBEV_TEST_DATA`` when that is set, else ``shared/data`` in the folder
that holds the repository.  It holds ``umrr_pcap/Radar_data_recording.pcapng`` and
``vls128_nebula/`` (the README's Development section says where each file comes from).
Tests that need a file skip, saying so, when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

__all__ = [
    "ENV_VAR",
    "UMRR_CAPTURE",
    "VLS128_BAG",
    "VLS128_REFERENCE_PCD",
    "missing_reason",
    "real_data_dir",
    "real_file",
]

ENV_VAR = "RDBEV_TEST_DATA"
_DEFAULT = Path(__file__).resolve().parents[3] / "shared" / "data"  # beside the repository

UMRR_CAPTURE = "umrr_pcap/Radar_data_recording.pcapng"
VLS128_BAG = "vls128_nebula/1614315746471294674_0.db3"
VLS128_REFERENCE_PCD = "vls128_nebula/1585897255376374245.pcd"


def real_data_dir() -> Path:
    """The folder of the real recordings: ``$RDBEV_TEST_DATA``, else the default."""
    value = os.environ.get(ENV_VAR, "")
    return Path(value).expanduser() if value else _DEFAULT


def missing_reason(path: Path) -> str:
    """The skip message for a recording that is not at ``path``."""
    return (
        f"real recording not found at {path}: set {ENV_VAR} to the folder holding "
        "umrr_pcap/ and vls128_nebula/ (README, Development, says where to get them)"
    )


def real_file(relative: str) -> Path:
    """``real_data_dir() / relative``, or skip the test when that file is absent."""
    path = real_data_dir() / relative
    if not path.exists():
        pytest.skip(missing_reason(path))
    return path
