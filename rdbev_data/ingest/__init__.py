"""Ingest: raw logs -> paired, split Zarr dataset (``rdbev ingest``), and log inspection
(``rdbev inspect``).

Pipeline: sources -> stream selection -> pass 1 (frame times) -> pairing -> sequence
cuts -> pass 2 (decode and stream into the store) -> split -> index and root record.
"""

from ._inspect import inspect_logs
from ._pipeline import IngestOptions, IngestReport, expand_inputs, ingest
from ._select import StreamSelection, select_streams

__all__ = [
    "IngestOptions",
    "IngestReport",
    "StreamSelection",
    "expand_inputs",
    "ingest",
    "inspect_logs",
    "select_streams",
]
