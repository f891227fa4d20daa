"""The ``rdbev`` command line: a thin click layer over :mod:`rdbev_data`.

:func:`rename_options` is public for scripts that take the CLI's option names (the
example scripts in ``examples/``): it maps an old spelling to its new one with the CLI's
one-line deprecation warning.
"""

from ._common import rename_options

__all__ = ["rename_options"]
