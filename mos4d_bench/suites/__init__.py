"""Suites: versioned TOML files of a dataset, methods and a parameter grid, run cell by cell.

- :mod:`~mos4d_bench.suites.spec`: the typed specs (:class:`Suite`, :class:`~mos4d_bench.suites.spec.Cell`, ...).
- :mod:`~mos4d_bench.suites.schema`: a suite file read and checked into a :class:`Suite` (``docs/suite-schema.md``).
- :mod:`~mos4d_bench.suites.files`: finding suite files, expanding a suite into cells.
- :mod:`~mos4d_bench.suites.models`: the ``[train.NAME]`` models a suite needs.
- :mod:`~mos4d_bench.suites.cells`: one cell (its sequences, then the sums), resumable.
- :mod:`~mos4d_bench.suites.backends`: where cells run (this process, a pool, Ray).
- :mod:`~mos4d_bench.suites.run`: :func:`run_suite`, then the suite's table (:mod:`~mos4d_bench.suites.board`).
"""

from mos4d_bench.suites.files import expand_cells, find_suite, suites_dir
from mos4d_bench.suites.run import run_suite
from mos4d_bench.suites.schema import SuiteError, load_suite, parse_suite
from mos4d_bench.suites.spec import Cell, Suite

__all__ = ["Cell", "Suite", "SuiteError", "expand_cells", "find_suite", "load_suite", "parse_suite", "run_suite",
           "suites_dir"]
