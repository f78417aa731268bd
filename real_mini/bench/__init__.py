"""``real-mini bench``: speed and memory against the project's budgets.

:mod:`~real_mini.bench.measure` (budgets, timing, memory), :mod:`~real_mini.bench.cases`
(what is measured), :mod:`~real_mini.bench.report` (the run and its tables).
"""

from real_mini.bench.report import run_benchmarks

__all__ = ["run_benchmarks"]
