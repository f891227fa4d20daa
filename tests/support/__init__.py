"""What the tests share, importable as ``support.<module>`` from every test (pyproject's
pytest ``pythonpath`` puts ``tests/`` on ``sys.path``).

- :mod:`support.logs`: the one log builder: synthetic raw logs in every container,
  through the project's encoders (also used by ``benchmarks/bench_ingest.py``);
- :mod:`support.datasets`: the one dataset builder (a dataset on disk through the
  store's writer, from a frame function and label functions);
- :mod:`support.real_data`: where the real recordings are (``$RDBEV_TEST_DATA``);
- :mod:`support.captures`: hand-built pcap/pcapng files and independent parsers of them;
- :mod:`support.radar`: cube frames and SMS datagram streams;
- :mod:`support.hardening`, :mod:`support.fuzz_targets`: fault logs, the CLI contract
  check and the fuzz targets;
- :mod:`support.labels`, :mod:`support.store`, :mod:`support.export`,
  :mod:`support.model`, :mod:`support.fakes` (an in-memory dataset for the evaluator),
  :mod:`support.recordings` (reading ``rdbev view`` files back), :mod:`support.cli`
  (the one error line of a failed command);
- :mod:`support.dask_cluster`, :mod:`support.fake_dask`, :mod:`support.tasks`: a real
  Dask cluster, fake Dask failures and the tasks they run;
- :mod:`support.http_servers`, :mod:`support.range_http_server`: HTTP servers on
  127.0.0.1 for the remote-read tests; :mod:`support.s3`: a moto S3 server;
  :mod:`support.fault_servers`: a static server and an S3 proxy that fail a chosen share
  of requests, for the retry tests.

The plain-numpy twins of the numba kernels are not here: each lives beside the tests
of its package, in ``tests/<package>/reference.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["TESTS_DIR", "child_env"]

TESTS_DIR = Path(__file__).resolve().parents[1]


def child_env(**extra: str) -> dict[str, str]:
    """The environment for a child Python process that imports ``support``: this one's,
    with ``tests/`` first on ``PYTHONPATH``, plus ``extra``."""
    env = {**os.environ, **extra}
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR), *filter(None, [env.get("PYTHONPATH")])])
    return env
