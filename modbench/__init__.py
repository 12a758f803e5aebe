"""modbench: a benchmark suite for modular transfer reinforcement learning on robot arms.

The Python API (README: "Python API"), the three steps of the command line:

- ``run_matrix(matrix, results, workers=1)``: run a matrix (a file, a shipped profile's name or a
  ``modbench.experiments.matrix.Matrix``) into a results folder; finished runs are skipped;
- ``load_results(results)``: every finished run of a results folder as one long pandas DataFrame;
- ``report(results, out=None)``: report.html, report.pdf, metrics.json and tables.md for a results
  folder.

Each loads the bundled tasks and agents first; bad input raises ``modbench.core.errors.ModbenchError``
with the one-line message the command line prints.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from modbench.experiments.matrix import Matrix
    from modbench.experiments.runner import MatrixReport
    from modbench.reporting.build import Outputs

from modbench.core.provenance import VERSION as __version__

__all__ = ["__version__", "load_results", "report", "run_matrix"]


def run_matrix(
    matrix: str | Path | Matrix, results: str | Path, workers: int = 1, backend: str = "local"
) -> MatrixReport:
    """Run the unfinished runs of ``matrix`` into ``results`` with ``workers`` processes (or Ray
    tasks, ``backend="ray"``); returns what finished, what was skipped and what failed."""
    from modbench.experiments import runner
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks
    from modbench.experiments.matrix import Matrix, load_matrix

    load_builtin_tasks()
    load_builtin_agents()
    loaded = matrix if isinstance(matrix, Matrix) else load_matrix(str(matrix))
    return runner.run_matrix(loaded, Path(results), workers, backend=backend)


def load_results(results: str | Path) -> Any:
    """Every finished run under ``results`` as one long pandas DataFrame (one row per run and
    epoch): the columns ``run``, ``scenario``, ``arm``, ``agent``, ``task``, ``seed``, then the curve's."""
    from modbench.experiments.store import load_results as load

    return load(Path(results))


def report(results: str | Path, out: str | Path | None = None) -> Outputs:
    """Write report.html, report.pdf, metrics.json and tables.md for ``results`` into ``out`` (default: the
    results folder); returns their paths."""
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks
    from modbench.reporting.build import build_report

    load_builtin_tasks()
    load_builtin_agents()
    return build_report(Path(results), Path(out) if out is not None else None)
