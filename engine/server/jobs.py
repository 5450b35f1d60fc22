"""Long work as jobs on worker threads, so the request loop keeps answering while they run.

A job is a function ``work(progress, cancelled) -> dict``: it reports with
``progress(fraction, frame=None, message=None)`` and polls ``cancelled()`` (a
:class:`threading.Event`'s ``is_set``) to stop early. Its state goes
``queued -> running -> done | failed | cancelled``; every change and (throttled) progress is
published on the ``job.<id>`` topic.
"""

import logging
import threading
import time
import uuid

from engine.errors import Cancelled, RiglessError

log = logging.getLogger(__name__)

STATES = ("queued", "running", "done", "failed", "cancelled")
_ACTIVE = ("queued", "running")
#: Seconds between two progress events of one job (state changes are always sent).
PROGRESS_INTERVAL = 0.05


class Job:
    """One unit of long work; read its fields through :meth:`status`."""

    def __init__(self, kind, work, mesh=None):
        self.id = uuid.uuid4().hex[:12]
        self.kind = kind
        self.mesh = mesh  # the Mesh an animation job deforms (faces, UVs, name), for export
        self.state = "queued"
        self.progress = 0.0
        self.frame = None
        self.message = None
        self.result = None
        self.error = None
        self.created = time.time()
        self.cancel_event = threading.Event()
        self._work = work

    def status(self):
        """The ``job.status`` map."""
        out = {"job": self.id, "kind": self.kind, "state": self.state, "progress": self.progress}
        if self.frame is not None:
            out["frame"] = self.frame
        if self.message is not None:
            out["message"] = self.message
        if self.error is not None:
            out["error"] = self.error
        return out


class Jobs:
    """Runs and tracks jobs.

    Parameters
    ----------
    publish : callable(topic: str, payload: dict)
        Thread-safe event sink (the engine's PUB socket).
    max_jobs : int
        Queued plus running jobs allowed at once; beyond that ``submit`` raises ``too_many_jobs``.
    workers : int
        Jobs running at the same time; the others wait as ``queued``.
    keep : int
        Finished jobs remembered for ``job.result`` (oldest forgotten first).
    on_finish : callable(Job), optional
        Called once a job is done, failed or cancelled (the engine's ``after_job`` plugin hooks).
    """

    def __init__(self, publish, max_jobs=4, workers=2, keep=100, on_finish=None):
        self.publish = publish
        self.on_finish = on_finish
        self.max_jobs = max_jobs
        self.keep = keep
        self._jobs = {}
        self._lock = threading.Lock()
        self._slots = threading.Semaphore(workers)

    def submit(self, kind, work, mesh=None):
        """Queue ``work`` as a job of ``kind`` and return the :class:`Job` at once.

        The :class:`~engine.core.mesh.Mesh` of an animation job is kept with it, so its frames
        can be exported later with the mesh's faces, UVs and name.
        """
        with self._lock:
            active = sum(j.state in _ACTIVE for j in self._jobs.values())
            if active >= self.max_jobs:
                raise RiglessError(f"{active} jobs are already queued or running (limit {self.max_jobs}); "
                                   "wait for one to finish or cancel one", code="too_many_jobs")
            job = Job(kind, work, mesh)
            self._jobs[job.id] = job
            self._forget_old()
        threading.Thread(target=self._run, args=(job,), name=f"job-{job.id}", daemon=True).start()
        self._announce(job)
        return job

    def get(self, job_id):
        job = self._jobs.get(job_id) if isinstance(job_id, str) else None
        if job is None:
            raise RiglessError(f"no job '{job_id}' (finished jobs are kept for the last {self.keep})",
                               code="unknown_job")
        return job

    def cancel(self, job_id):
        """Ask a job to stop; a queued job is cancelled at once, a running one at its next check."""
        job = self.get(job_id)
        job.cancel_event.set()
        return job

    def list(self):
        return [j.status() for j in list(self._jobs.values())]

    def shutdown(self, timeout=5.0):
        """Cancel every active job and wait up to ``timeout`` seconds for them."""
        for job in list(self._jobs.values()):
            job.cancel_event.set()
        deadline = time.monotonic() + timeout
        for thread in threading.enumerate():
            if thread.name.startswith("job-"):
                thread.join(max(0.0, deadline - time.monotonic()))

    def _run(self, job):
        with self._slots:
            if job.cancel_event.is_set():
                return self._finish(job, "cancelled")
            job.state = "running"
            self._announce(job)
            last = [0.0]

            def progress(fraction, frame=None, message=None):
                job.progress = min(1.0, max(0.0, float(fraction)))
                job.frame, job.message = frame, message
                now = time.monotonic()
                if now - last[0] >= PROGRESS_INTERVAL:
                    last[0] = now
                    self._announce(job)

            try:
                job.result = job._work(progress, job.cancel_event.is_set)
            except Cancelled:
                return self._finish(job, "cancelled")
            except RiglessError as exc:
                if job.cancel_event.is_set():  # the work's own cancellation error
                    return self._finish(job, "cancelled")
                job.error = exc.to_dict()
                return self._finish(job, "failed")
            except Exception as exc:  # a job's bug must not take the engine down
                log.exception("job %s (%s) failed", job.id, job.kind)
                job.error = {"code": "internal_error", "message": f"{type(exc).__name__}: {exc}"}
                return self._finish(job, "failed")
            if job.cancel_event.is_set():
                return self._finish(job, "cancelled")
            job.progress = 1.0
            self._finish(job, "done")

    def _finish(self, job, state):
        job.state = state
        if state != "done":
            job.result = None
        self._announce(job)
        if self.on_finish is not None:
            self.on_finish(job)

    def _announce(self, job):
        self.publish(f"job.{job.id}", job.status())

    def _forget_old(self):
        finished = [j for j in self._jobs.values() if j.state not in _ACTIVE]
        for job in sorted(finished, key=lambda j: j.created)[:max(0, len(finished) - self.keep)]:
            del self._jobs[job.id]
