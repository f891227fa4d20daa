"""The ``rdbev`` command line: a thin click layer over :mod:`rdbev_data`."""
