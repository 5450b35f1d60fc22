"""Running a batch on Dask ``distributed``: resume, submit, collect, report.

:func:`run_batch` skips the tasks a previous run finished (resume), submits the others to a
cluster (a ``LocalCluster`` unless given a scheduler address) with one retry, collects one
record per task and writes ``report.json`` and ``report.csv``. Dask is imported only when a
batch runs, so the engine starts without it.
"""

import json
import logging
import os
import time
import traceback
from contextlib import contextmanager, nullcontext
from pathlib import Path

from engine.batch.jobfile import RESULT, output_root, plan
from engine.batch.report import write_report
from engine.batch.tasks import base_record, run_task
from engine.core.files import Workspace
from engine.errors import Cancelled, RiglessError

def run_batch(job, out=None, scheduler=None, workers=None, client=None, progress=None, cancelled=None,
              host=None, port=None):
    """Run every unfinished task of ``job`` on Dask and write the reports.

    Parameters
    ----------
    job : Job
    out : str or os.PathLike, optional
        Output directory instead of the job's ``out``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); default a ``LocalCluster``.
    workers : int, optional
        ``LocalCluster`` worker processes; default the machine's cores.
    host, port : str, int, optional
        Where the ``LocalCluster``'s scheduler listens (see :func:`cluster`).
    client : distributed.Client, optional
        Use this client instead of connecting (``scheduler`` and ``workers`` are then unused).
    progress : callable(done, total, record), optional
        Called once per finished (or skipped) task.
    cancelled : callable() -> bool, optional
        Polled while waiting; when true, pending tasks are cancelled and ``cancelled`` raised.

    Returns
    -------
    Report
    """
    _checked_placement(workers, host, port)
    start = time.perf_counter()
    tasks = plan(job, out, run=f"{os.getpid()}-{time.time_ns()}")
    records = [_finished(t) for t in tasks]
    pending = [i for i, r in enumerate(records) if r is None]
    done = 0
    for record in filter(None, records):
        done += 1
        if progress is not None:
            progress(done, len(tasks), record)
    if pending:
        with nullcontext(client) if client is not None else cluster(scheduler, workers, host, port) as dask:
            for i, record in _submit(dask, [tasks[i] for i in pending], pending, cancelled):
                records[i] = record
                done += 1
                if progress is not None:
                    progress(done, len(tasks), record)
    root, anchor = output_root(job, out)
    return write_report(records, root, time.perf_counter() - start, Workspace(anchor))


def _finished(task):
    """The earlier record of the same task with all its outputs, marked ``skipped``; else ``None``."""
    directory = Path(task.directory)
    try:
        record = json.loads((directory / RESULT).read_text())
    except (OSError, ValueError):
        return None
    if (record.get("status") != "done" or record.get("fingerprint") != task.fingerprint
            or not all((directory / f"walk.{f}").exists() for f in task.outputs)):
        return None
    return {**record, **base_record(task), "status": "skipped"}


def _submit(dask, tasks, indices, cancelled):
    """Yield ``(index, record)`` as the tasks finish on the cluster, in completion order."""
    from distributed import as_completed

    futures = {dask.submit(attempt, t, retries=1, pure=False): (i, t) for i, t in zip(indices, tasks)}
    finished = as_completed(futures)
    try:
        while not finished.is_empty():
            if cancelled is not None and cancelled():
                raise Cancelled(f"batch cancelled with {finished.count()} task(s) unfinished")
            ready = finished.next_batch(block=False)
            if not ready:
                time.sleep(0.05)
            for future in ready:
                i, task = futures[future]
                if future.status == "finished":
                    yield i, future.result()
                else:
                    yield i, _failed(task, future.exception(), future.traceback())
    finally:
        dask.cancel(list(futures))


def attempt(task):
    """:func:`run_task` on a worker; a coded error (a bad scene, walk or export: it would fail
    the same way again) is returned as the failed record, so Dask retries only lost workers
    and bugs."""
    try:
        return run_task(task)
    except RiglessError as exc:
        return _failed(task, exc)


@contextmanager
def cluster(scheduler=None, workers=None, host=None, port=None):
    """A ``distributed.Client`` on the scheduler at ``scheduler``, or on a new ``LocalCluster``.

    The local cluster has ``workers`` processes (default: the machine's cores) of one thread
    each: the solvers release the GIL only partly, so processes give the parallelism. ``host``
    and ``port`` place its scheduler (default: loopback and a free port), e.g. so workers on
    other machines can join it.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise RiglessError(f"batch jobs need dask[distributed] ({exc})", code="not_available") from exc
    if scheduler:
        with _started(lambda: Client(scheduler), f"reach the Dask scheduler at {scheduler}") as dask:
            yield dask
        return
    # workers' own error logs are silenced: every failure is in the report, with its traceback
    placed = {k: v for k, v in (("host", host), ("scheduler_port", port)) if v is not None}
    local = _started(lambda: LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                                          dashboard_address=None, silence_logs=logging.CRITICAL, **placed),
                     f"start a LocalCluster on {host or 'loopback'}, port {port or '(any free)'}")
    with local, Client(local) as dask:
        yield dask


def _started(start, what):
    """``start()``, with a failure to reach or start a cluster as ``batch_cluster_failed``."""
    try:
        return start()
    except (OSError, RuntimeError, TimeoutError, ValueError) as exc:
        raise RiglessError(f"cannot {what}: {exc}", code="batch_cluster_failed") from exc


def _checked_placement(workers, host, port):
    """Refuse a worker count, host or port no cluster can have (``bad_argument``)."""
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise RiglessError(f"workers must be a positive integer, got {workers!r}", code="bad_argument")
    if port is not None and not (isinstance(port, int) and 0 <= port <= 65535):
        raise RiglessError(f"port must be in 0..65535 (0: any free one), got {port!r}", code="bad_argument")
    if host is not None and not (isinstance(host, str) and host.strip()):
        raise RiglessError(f"host must be an address or name, got {host!r}", code="bad_argument")


def _failed(task, exc, tb=None):
    """The record of a task that raised ``exc``; bugs (retried once) keep their traceback."""
    if isinstance(exc, RiglessError):
        error = exc.to_dict()
    else:
        error = {"code": "internal_error", "message": f"{type(exc).__name__}: {exc}",
                 "traceback": "".join(traceback.format_tb(tb)) if tb is not None else None}
    return {**base_record(task), "status": "failed", "outputs": [], "error": error}
