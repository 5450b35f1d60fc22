"""Long work as jobs on worker threads, so requests keep being answered while they run.

A job is a function ``work(progress, cancelled) -> dict``: it reports with
``progress(fraction, frame=None, message=None)`` and polls ``cancelled()`` to stop early. Its
state goes ``queued -> running -> done | failed | cancelled``; every change and (throttled)
progress is published on the ``job.<id>`` topic.

A *forked* job (``submit(..., forked=True)``: the deformation jobs, ``animate``, ``walk`` and
``motion.retarget``) runs its work in a child process forked when it gets its slot
(:mod:`engine.server.forked`): ``job.cancel`` tells the child, and a child still running
0.25 s later (in a loop that does not look at the flag, or a call into compiled code that
does not return) is killed with SIGKILL, which loses nothing since the child's work changes
nothing in the engine: the job ends ``cancelled`` with a message saying so, a warning goes out
on ``log``, and its slot and its place among the active jobs are freed. A child that dies
(the kernel's out-of-memory killer) fails its job with ``job_worker_died``, not the engine;
when no child can be forked, the work runs on the thread as below.

Other jobs (renders, whose frames come from a render worker process already, batches, plugin
jobs) run on the thread: ``job.cancel`` sets an event; work that has not stopped by itself
:data:`INTERRUPT_AFTER` seconds later is interrupted (an :class:`~engine.errors.Interrupted`
raised in its thread at the next Python bytecode), and work still running :data:`KILL_AFTER`
seconds after the cancel is killed as above, except that its thread is abandoned (counted in
:meth:`Jobs.health` until it ends; Python cannot stop a thread inside compiled code).

A job that ends cancelled or failed drops its work and result at once. Finished results are
kept by count, total bytes and age (``Limits.max_job_results``, ``max_result_bytes``,
``result_seconds``), the oldest going first and the newest always kept; an evicted job keeps
its status (``"evicted": true``) but its result is gone (``job_evicted``).
"""

import logging
import threading
import time
import uuid
import numpy as np

from engine.errors import Cancelled, Interrupted, RiglessError
from engine.pluginhost.isolation import interrupt
from engine.server.context import Limits
from engine.server.forked import run_forked, single_threaded

log = logging.getLogger(__name__)

STATES = ("queued", "running", "done", "failed", "cancelled")
_ACTIVE = ("queued", "running")
#: Seconds between two progress events of one job (state changes are always sent).
PROGRESS_INTERVAL = 0.05
#: Finished jobs whose status is remembered (their results are evicted sooner).
KEEP_STATUS = 1000
#: Seconds after ``job.cancel`` at which a thread's work that has not stopped is interrupted, and
#: killed (a forked job's child is killed at ``engine.server.forked.KILL_AFTER``).
INTERRUPT_AFTER, KILL_AFTER = 0.25, 1.0


class Job:
    """One unit of long work; read its fields through :meth:`status`."""

    def __init__(self, kind, work, mesh=None, forked=False):
        self.id = uuid.uuid4().hex[:12]
        self.kind = kind
        self.mesh = mesh  # the Mesh an animation job deforms (faces, UVs, name), for export
        self.state = "queued"
        self.progress = 0.0
        self.frame = None
        self.message = None
        self.result = None
        self.error = None
        self.evicted = False
        self.review = None  # {"status", "notes"} once reviewed (job.note)
        self.created = time.time()
        self.finished = None
        self.cancel_event = threading.Event()
        self.lock = threading.Lock()
        self.working = False  # inside work(): the only time an interrupt may be sent
        self.slot = False     # holds one of the workers' slots
        self.thread = None
        self.forked = forked  # its work runs in a forked child (engine.server.forked)
        self._work = work

    def status(self):
        """The ``job.status`` map."""
        out = {"job": self.id, "kind": self.kind, "state": self.state, "progress": self.progress}
        if self.mesh is not None:  # an animation job: the mesh it deforms, for reviews and renders
            out["mesh"] = self.mesh.name
        if self.frame is not None:
            out["frame"] = self.frame
        if self.message is not None:
            out["message"] = self.message
        if self.error is not None:
            out["error"] = self.error
        if self.evicted:
            out["evicted"] = True
        if self.review is not None:
            out["review"] = self.review
        return out


class Jobs:
    """Runs and tracks jobs.

    Parameters
    ----------
    publish : callable(topic: str, payload: dict)
        Thread-safe event sink (the engine's PUB socket).
    limits : engine.server.context.Limits, optional
        ``max_jobs`` queued plus running jobs at once (beyond that ``submit`` raises
        ``too_many_jobs``) and when finished results are evicted.
    workers : int
        Jobs running at the same time; the others wait as ``queued``.
    on_finish : callable(Job), optional
        Called once a job is done, failed or cancelled (the engine's ``after_job`` plugin hooks).
    on_forget : callable(list of str), optional
        Called with the ids of finished jobs whose status is no longer kept.
    before_fork : callable(), optional
        Called before a forked job's child is forked, to wait until no other engine thread is
        busy importing (the engine's warm-up, :meth:`engine.server.warmup.WarmUp.wait`).
    """

    def __init__(self, publish, limits=None, workers=2, on_finish=None, on_forget=None, before_fork=None):
        self.publish = publish
        self.on_finish = on_finish
        self.on_forget = on_forget
        self.before_fork = before_fork
        self.limits = limits or Limits()
        self._jobs = {}
        self._lock = threading.Lock()
        self._workers = workers
        self._running = 0     # slots taken
        self._slot_free = threading.Condition()
        self._abandoned = []  # threads of killed jobs
        single_threaded()     # no BLAS thread busy at a fork (engine.server.forked)

    def submit(self, kind, work, mesh=None, forked=False):
        """Queue ``work`` as a job of ``kind`` and return the :class:`Job` at once.

        The :class:`~engine.core.geometry.mesh.Mesh` of an animation job is kept with it, so its frames
        can be exported later with the mesh's faces, UVs and name. ``forked`` work runs in a
        child process (:mod:`engine.server.forked`), which is what lets a stuck job be killed;
        it must return plain data (pickled back) and change nothing in the engine.
        """
        with self._lock:
            active = sum(j.state in _ACTIVE for j in self._jobs.values())
            if active >= self.limits.max_jobs:
                raise RiglessError(f"{active} jobs are already queued or running (limit {self.limits.max_jobs}); "
                                   "wait for one to finish or cancel one", code="too_many_jobs")
            job = Job(kind, work, mesh, forked)
            self._jobs[job.id] = job
        self._announce(job)
        self._start(job)
        return job

    def get(self, job_id):
        """The :class:`Job` ``job_id``; ``unknown_job`` if there is none (or it was forgotten)."""
        self.evict()
        job = self._jobs.get(job_id) if isinstance(job_id, str) else None
        if job is None:
            raise RiglessError(f"no job '{job_id}': jobs live in this engine's memory only, so one from before a "
                               f"restart is gone, and of finished jobs the status of the last {KEEP_STATUS} is kept",
                               code="unknown_job")
        return job

    def result(self, job_id):
        """The result map of the finished job ``job_id``.

        Raises
        ------
        RiglessError
            The job's own error if it failed, ``job_cancelled``, ``job_not_done`` while it is
            queued or running, ``job_evicted`` once its result was dropped, ``unknown_job``.
        """
        job = self.get(job_id)
        if job.state == "failed":
            raise RiglessError(job.error["message"], code=job.error["code"])
        if job.state == "cancelled":
            raise RiglessError(f"job '{job.id}' was cancelled", code="job_cancelled")
        if job.state != "done":
            raise RiglessError(f"job '{job.id}' is {job.state} ({job.progress:.0%}); poll job.status "
                               f"or listen on topic job.{job.id}", code="job_not_done")
        result = job.result
        if result is None:
            raise RiglessError(f"the result of job '{job.id}' was evicted (finished results are kept by "
                               "count, total size and age: see --max-job-results)", code="job_evicted")
        return result

    def cancel(self, job_id):
        """Ask a job to stop: a queued job is cancelled at once, a running one within about a second."""
        job = self.get(job_id)
        with job.lock:
            job.cancel_event.set()
            queued = job.state == "queued"
        if queued:  # its thread, once it gets a slot, sees the event and leaves it cancelled
            self._finish(job, "cancelled")
        elif job.state == "running" and not job.forked:   # a forked job's thread kills its child itself
            for delay, action in ((INTERRUPT_AFTER, self._interrupt), (KILL_AFTER, self._kill)):
                timer = threading.Timer(delay, action, (job,))
                timer.daemon = True
                timer.start()
        return job

    def annotate(self, job_id, review):
        """Show ``review`` (``{"status", "notes"}``) in the status of job ``job_id``, if it is
        still known, and announce the status on its topic (the gateway's ``job.list`` reads it)."""
        job = self._jobs.get(job_id)
        if job is not None:
            job.review = review
            self._announce(job)

    def health(self):
        """``{"active", "running", "killed_running"}``: active jobs, slots taken, and threads of
        killed jobs still running (each burning a core until its compiled call returns)."""
        self._abandoned = [t for t in self._abandoned if t.is_alive()]
        return {"active": sum(j.state in _ACTIVE for j in list(self._jobs.values())), "running": self._running,
                "killed_running": len(self._abandoned)}

    def list(self):
        self.evict()
        return [j.status() for j in list(self._jobs.values())]

    def shutdown(self, timeout=5.0):
        """Cancel every active job and wait up to ``timeout`` seconds for them."""
        for job in list(self._jobs.values()):
            if job.state in _ACTIVE:
                self.cancel(job.id)
        deadline = time.monotonic() + timeout
        for job in list(self._jobs.values()):
            if job.thread is not None:
                job.thread.join(max(0.0, deadline - time.monotonic()))

    def evict(self):
        """Evict finished results past the limits, oldest first; forget the oldest statuses."""
        with self._lock:
            now = time.time()
            kept = sorted((j for j in self._jobs.values() if j.result is not None and j.state == "done"),
                          key=lambda j: j.finished)
            total = sum(result_bytes(j.result) for j in kept)
            for k, job in enumerate(kept[:-1]):
                over = len(kept) - k > self.limits.max_job_results or total > self.limits.max_result_bytes
                if over or now - job.finished > self.limits.result_seconds:
                    total -= result_bytes(job.result)
                    self._drop_result(job)
            if kept and now - kept[-1].finished > self.limits.result_seconds:
                self._drop_result(kept[-1])
            finished = [j for j in self._jobs.values() if j.state not in _ACTIVE]
            oldest = sorted(finished, key=lambda j: j.finished)[:max(0, len(finished) - KEEP_STATUS)]
            forgotten = [j.id for j in oldest]
            for job_id in forgotten:
                del self._jobs[job_id]
        if forgotten and self.on_forget is not None:
            self.on_forget(forgotten)

    def _drop_result(self, job):
        job.result, job.evicted = None, True
        self._announce(job)

    def _start(self, job):
        job.thread = threading.Thread(target=self._run, args=(job,), name=f"job-{job.id}", daemon=True)
        job.thread.start()

    def _run(self, job):
        try:
            if not self._take_slot(job):
                return  # cancel() finished it while it was queued
            self._announce(job)
            self._finish(job, *self._work(job))
        except Interrupted:  # landed after the work returned, before the job was finished
            self._finish(job, "cancelled")
        except Exception as exc:  # a failure of the job machinery itself: the job ends and frees its slot
            log.exception("job %s (%s): its thread failed", job.id, job.kind)
            self._finish(job, "failed", error={"code": "internal_error", "message": f"{type(exc).__name__}: {exc}"})

    def _take_slot(self, job):
        """Wait for a free worker slot and mark ``job`` running; False if it was cancelled first."""
        with self._slot_free:
            while self._running >= self._workers and not job.cancel_event.is_set():
                self._slot_free.wait()
            with job.lock:
                if job.cancel_event.is_set():
                    return False
                self._running += 1
                job.slot, job.state = True, "running"
            return True

    def _release_slot(self, job):
        with self._slot_free:
            if job.slot:
                job.slot = False
                self._running -= 1
            self._slot_free.notify_all()

    def _work(self, job):
        """Run the job's work; ``(state, result, error[, message])``."""
        last = [0.0]

        def progress(fraction, frame=None, message=None):
            job.progress = min(1.0, max(0.0, float(fraction)))
            job.frame, job.message = frame, message
            now = time.monotonic()
            if now - last[0] >= PROGRESS_INTERVAL:
                last[0] = now
                self._announce(job)

        if job.forked and self.before_fork is not None:
            self.before_fork()
        outcome = run_forked(job._work, progress, job.cancel_event, f"job {job.id} ({job.kind})") if job.forked else None
        if outcome is not None:
            if outcome[3] is not None:   # killed
                log.warning("job %s (%s): %s", job.id, job.kind, outcome[3])
            return outcome
        job.forked = False   # could not fork: a cancel now works as on any thread job
        try:
            job.working = True
            try:
                result = job._work(progress, job.cancel_event.is_set)
            finally:
                with job.lock:
                    job.working = False
            _checkpoint()
        except (Cancelled, Interrupted):
            return "cancelled", None, None
        except RiglessError as exc:
            if job.cancel_event.is_set():  # the work's own cancellation error
                return "cancelled", None, None
            return "failed", None, exc.to_dict()
        except Exception as exc:  # a job's bug must not take the engine down
            log.exception("job %s (%s) failed", job.id, job.kind)
            return "failed", None, {"code": "internal_error", "message": f"{type(exc).__name__}: {exc}"}
        if job.cancel_event.is_set():
            return "cancelled", None, None
        return "done", result, None

    def _finish(self, job, state, result=None, error=None, message=None):
        with job.lock:
            if job.state not in _ACTIVE:
                return  # finished already: a killed job's thread returning late
            job._work = None  # the closure holds the job's inputs (deformer, frames): free them now
            job.result, job.error, job.finished = result, error, time.time()
            if state == "done":
                job.progress = 1.0
            if message is not None:
                job.message = message
            job.state = state
        self._release_slot(job)
        self._announce(job)
        if self.on_finish is not None:
            self.on_finish(job)
        self.evict()

    def _interrupt(self, job):
        with job.lock:
            if job.working and job.thread is not None and job.thread.is_alive():
                log.warning("job %s (%s) did not stop within %.2f s of job.cancel: interrupting it",
                            job.id, job.kind, INTERRUPT_AFTER)
                interrupt(job.thread)

    def _kill(self, job):
        """End a job whose work is still running :data:`KILL_AFTER` seconds after the cancel."""
        if job.state != "running" or job.thread is None or not job.thread.is_alive():
            return
        log.warning("job %s (%s) did not stop within %.1f s of job.cancel (inside compiled code): killed, "
                    "its slot is freed and its thread abandoned", job.id, job.kind, KILL_AFTER)
        self._abandoned.append(job.thread)
        self._finish(job, "cancelled", message=f"killed: its work did not stop within {KILL_AFTER:.0f} s "
                                               "of job.cancel")

    def _announce(self, job):
        self.publish(f"job.{job.id}", job.status())


def _checkpoint():
    """A Python call: an interrupt still pending after the work returned is raised here."""


def result_bytes(result):
    """Bytes held by the arrays of a result map (top level and inside lists of maps)."""
    total = 0
    for value in result.values():
        if isinstance(value, np.ndarray):
            total += value.nbytes
        elif isinstance(value, list):
            total += sum(v.nbytes for v in value if isinstance(v, np.ndarray))
    return total
