"""Forked jobs: work in a child process that reports back, and is killed when it cannot stop."""

import logging
import multiprocessing
import os
import re
import signal
import threading
import time

import numpy as np

from engine.errors import ArgumentError
from engine.server.context import Limits
from engine.server.jobs import Jobs
from engine.server.forked import KILL_AFTER, run_forked
from tests.helpers import local_context
from tests.server.test_job_lifecycle import wait_until


def recording_jobs(**limits):
    events = []
    jobs = Jobs(lambda topic, payload: events.append((topic, dict(payload))), Limits(**limits), workers=1)
    return jobs, events


def hold_the_interpreter_lock(progress, cancelled):
    """One compiled call that keeps Python's lock for a minute: catastrophic regex backtracking."""
    progress(0.1, message="backtracking")
    re.match(r"(a+)+$", "a" * 40 + "b")


def test_a_forked_job_holding_the_interpreter_lock_is_killed_and_nothing_is_left_running():
    jobs, _ = recording_jobs(max_jobs=1)
    stuck = jobs.submit("stuck", hold_the_interpreter_lock, forked=True)
    assert wait_until(lambda: stuck.message == "backtracking", 10)
    ticks = []   # the engine's threads keep running: the lock is held in the child, not here
    ticker = threading.Thread(target=lambda: [ticks.append(time.sleep(0.01)) for _ in range(20)])
    ticker.start()
    ticker.join(2)
    assert len(ticks) == 20
    start = time.monotonic()
    jobs.cancel(stuck.id)
    assert wait_until(lambda: stuck.state == "cancelled", 3)
    assert time.monotonic() - start < KILL_AFTER + 1.0   # the regex alone would run for minutes
    assert stuck.message.startswith("killed")
    assert wait_until(lambda: not stuck.thread.is_alive(), 2)
    assert jobs.health()["killed_running"] == 0 and not multiprocessing.active_children()
    after = jobs.submit("after", lambda progress, cancelled: {"ok": True}, forked=True)
    assert wait_until(lambda: after.state == "done", 10) and after.result == {"ok": True}


def test_a_forked_job_reports_progress_and_logs_and_returns_its_arrays():
    jobs, events = recording_jobs()
    seen = []

    class Keep(logging.Handler):
        def emit(self, record):
            seen.append((record.name, record.levelno, record.getMessage()))

    handler = Keep()
    logger = logging.getLogger("engine.core.test_forked")
    logger.addHandler(handler)
    parent = os.getpid()

    def work(progress, cancelled):
        logger.warning("from pid %s", "child" if os.getpid() != parent else "parent")
        for k in range(3):
            progress((k + 1) / 3, frame=k, message=f"frame {k + 1}/3")
            time.sleep(0.06)   # past the publishing interval
        return {"vertices": np.arange(12.0).reshape(4, 3), "frames": 3}

    try:
        job = jobs.submit("walk", work, forked=True)
        assert wait_until(lambda: job.state == "done", 10)
    finally:
        logger.removeHandler(handler)
    np.testing.assert_array_equal(job.result["vertices"], np.arange(12.0).reshape(4, 3))
    assert ("engine.core.test_forked", logging.WARNING, "from pid child") in seen
    frames = [p.get("frame") for topic, p in events if p["state"] == "running" and "frame" in p]
    assert frames and set(frames) <= {0, 1, 2}
    assert events[-1][1]["state"] == "done"


def test_a_forked_job_that_stops_by_itself_is_cancelled_not_killed():
    started, cancel = threading.Event(), threading.Event()

    def work(progress, cancelled):
        progress(0.0)
        while not cancelled():
            time.sleep(0.01)
        raise ArgumentError("stopped")   # a coded error on the way out of a cancel reads as the cancel

    outcome = []
    runner = threading.Thread(target=lambda: outcome.append(
        run_forked(work, lambda *report: started.set(), cancel, kill_after=10.0)))
    runner.start()
    assert started.wait(10)
    cancel.set()
    runner.join(10)
    assert outcome == [("cancelled", None, None, None)]   # no "killed: ..." message


def test_a_forked_job_whose_worker_dies_fails_with_a_code_and_the_next_one_runs():
    jobs, _ = recording_jobs()
    dead = jobs.submit("walk", lambda progress, cancelled: os.kill(os.getpid(), signal.SIGKILL), forked=True)
    assert wait_until(lambda: dead.state == "failed", 10)
    assert dead.error["code"] == "job_worker_died" and "SIGKILL" in dead.error["message"]
    coded = jobs.submit("walk", lambda progress, cancelled: (_ for _ in ()).throw(ArgumentError("no", code="x_y")),
                        forked=True)
    assert wait_until(lambda: coded.state == "failed", 10) and coded.error["code"] == "x_y"


def test_an_engine_walk_runs_forked_and_leaves_the_engines_deformer_as_it_was(tmp_path):
    ctx = local_context(tmp_path)
    V = np.array([[x, y, z] for x in np.linspace(0, 1, 6) for y in np.linspace(0, 1, 6) for z in (0.0, 0.1)])
    from scipy.spatial import ConvexHull
    ctx.call("mesh.upload", {"mesh": "m", "vertices": V.tolist(), "faces": ConvexHull(V).simplices.tolist()})
    ctx.call("handle.set", {"mesh": "m", "handle": "a", "vertices": np.flatnonzero(V[:, 0] < 0.1).tolist()})
    ctx.call("handle.set", {"mesh": "m", "handle": "b", "vertices": np.flatnonzero(V[:, 0] > 0.9).tolist()})
    deformer = ctx.state.entry("m").deformer()
    job = ctx.jobs.get(ctx.call("walk", {"mesh": "m", "left_foot": "a", "right_foot": "b", "steps": 2,
                                         "up": [0, 1, 0], "direction": [0, 0, 1]})["job"])
    assert job.forked
    assert wait_until(lambda: job.state not in ("queued", "running"), 60)
    assert job.state == "done" and job.result["vertices"].shape[1:] == (len(V), 3)
    assert deformer.last_stats is None or "refine" not in deformer.last_stats   # refined in the child only


def test_a_job_that_cannot_fork_runs_on_its_thread(monkeypatch):
    import engine.server.forked as forked

    def no_fork():
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(forked.os, "fork", no_fork)
    jobs, _ = recording_jobs()
    job = jobs.submit("walk", lambda progress, cancelled: {"pid": os.getpid()}, forked=True)
    assert wait_until(lambda: job.state == "done", 10)
    assert job.result == {"pid": os.getpid()} and not job.forked


def test_many_forked_jobs_at_once_all_end_and_free_their_slots():
    """Each fork's child is reaped by its own thread only (multiprocessing's registry reaped
    other threads' children, whose jobs then stayed running with their slots held)."""
    jobs = Jobs(lambda topic, payload: None, Limits(max_jobs=200), workers=4)
    submitted = [jobs.submit("walk", lambda progress, cancelled: {"ok": True}, forked=True) for _ in range(120)]
    assert wait_until(lambda: all(j.state == "done" for j in submitted), 60)
    assert jobs.health()["running"] == 0


def test_forked_jobs_start_while_another_thread_multiplies_matrices():
    """OpenBLAS joins its threads before a fork; a product keeping them busy on another thread
    froze the whole engine at the next forked job, unless BLAS runs on one thread."""
    jobs, _ = recording_jobs()
    A = np.random.default_rng(0).random((400, 400))
    stop = threading.Event()
    busy = threading.Thread(target=lambda: [A @ A for _ in iter(stop.is_set, True)], daemon=True)
    busy.start()
    try:
        for _ in range(30):
            job = jobs.submit("walk", lambda progress, cancelled: {"ok": True}, forked=True)
            assert wait_until(lambda: job.state == "done", 10)
    finally:
        stop.set()
