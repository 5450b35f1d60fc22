"""Batch jobs: scenes x walk-parameter grids x outputs, run as tasks on a Dask cluster.

:mod:`~engine.batch.jobfile` reads and plans job files (``docs/batch.md``),
:mod:`~engine.batch.tasks` is what a worker runs, :mod:`~engine.batch.runner` drives Dask and
:mod:`~engine.batch.report` writes the reports. Batches need the library only, never the
engine's server.
"""

from engine.batch.jobfile import load_job, plan
from engine.batch.report import summary, write_report
from engine.batch.runner import cluster, run_batch
from engine.batch.tasks import run_task

__all__ = ["cluster", "load_job", "plan", "run_batch", "run_task", "summary", "write_report"]
