"""Job work in a forked child process, so that work stuck inside compiled code can be killed.

The child is a fork of the engine taken when the job gets its slot: the work's closure (the
deformer, its factors, the frames to solve) is shared copy-on-write as it was then, and the
child runs it alone. It reports over one pipe: ``("progress", fraction, frame, message)``,
``("log", record fields)`` for its log records, and last ``("done", result)``,
``("failed", error map)`` or ``("cancelled",)``. The parent sends ``"cancel"`` on
``job.cancel``, which the child's ``cancelled()`` reads; a child still running
:data:`KILL_AFTER` seconds after that is killed (SIGKILL), as is one whose engine dies
(``PR_SET_PDEATHSIG``). Lazy state the work builds in the child (a first refinement's factor)
is the child's own: the engine's deformer is not changed by a forked job.

A fork of a threaded process keeps only the forking thread, so the child must not need a lock
or a thread another engine thread held at the fork:

- numba's compiler lock is held across the fork, and released on both sides (a kernel may load
  from its cache in the child);
- no module may be half imported (:func:`_imports_settled`);
- the child's log records go to the pipe, and its ``sys.stdout``/``sys.stderr`` are new
  objects on the same descriptors, not the engine's (whose locks another thread may hold);
- no thread pool is busy: GNU OpenMP's does not survive a fork, so CHOLMOD's OpenMP regions
  run on one thread (``OMP_THREAD_LIMIT=1``, set here before CHOLMOD is first loaded) and the
  ray caster is serial; OpenBLAS joins its threads before a fork, which never returns while
  another thread's product keeps them busy, so :func:`single_threaded` puts BLAS on one
  thread for the whole engine (the per-frame products are single-threaded anyway);
- the worker thread that takes a retarget's second half (:mod:`engine.core.deformation.cores`)
  is the process's own: a child starts its own, with locks of its own.

The child is forked with :func:`os.fork` and reaped with :func:`os.waitpid` here, not through
:mod:`multiprocessing`'s process registry, whose every ``start()`` reaps other threads'
children and can take one's exit status from under its own thread.
"""

import ctypes
import io
import logging
import os
import signal
import sys
import time
from multiprocessing.connection import Pipe

from engine.errors import Cancelled, Interrupted, RiglessError

os.environ["OMP_THREAD_LIMIT"] = "1"
log = logging.getLogger(__name__)

#: Seconds after the cancel at which a child that has not stopped by itself is killed: its work
#: is its own (nothing in the engine changes), so killing it loses nothing.
KILL_AFTER = 0.25
#: Seconds between the parent's looks at the cancel flag while the child is silent.
POLL_SECONDS = 0.02
#: Seconds a fork waits for another thread's import to finish.
IMPORT_WAIT = 5.0
_CANCEL = "cancel"
_PR_SET_PDEATHSIG = 1


def single_threaded():
    """Put the process's BLAS libraries on one thread from now on (see the module docstring)."""
    from threadpoolctl import threadpool_limits
    threadpool_limits(1, user_api="blas")


def run_forked(work, progress, cancel_event, label="job", kill_after=KILL_AFTER):
    """Run ``work(progress, cancelled)`` in a forked child; ``(state, result, error, message)``.

    ``state`` is ``"done"`` (with ``result``), ``"failed"`` (with the coded ``error`` map:
    the work's own, ``internal_error`` for a bug, ``job_worker_died`` when the child died
    without a word, such as killed by the kernel for memory) or ``"cancelled"``; ``message`` is
    set when the child had to be killed. ``progress`` is called here, in the caller's thread,
    with what the child reported; ``cancel_event`` (a :class:`threading.Event`) is watched
    every :data:`POLL_SECONDS`; ``label`` names the work in its log records. None when no
    child could be forked: the caller runs the work itself.
    """
    ours, theirs = Pipe()
    _imports_settled()
    try:
        with _compiler_lock():
            pid = os.fork()
    except OSError as exc:   # no memory or processes left for a fork (a strict overcommit policy)
        log.warning("could not fork a worker process for %s (%s): it runs on its thread", label, exc)
        ours.close()
        theirs.close()
        return None
    if pid == 0:   # the child: never returns
        status = 1
        try:
            ours.close()
            _child(work, theirs, label)
            status = 0
        except BaseException:   # the child's own machinery failed: said on its stderr
            import traceback
            traceback.print_exc()
        finally:
            os._exit(status)
    theirs.close()
    child = _Child(pid)
    cancelled_at = None
    try:
        while True:
            if cancel_event.is_set() and cancelled_at is None:
                cancelled_at = time.monotonic()
                _send(ours, _CANCEL)
            if cancelled_at is not None and time.monotonic() - cancelled_at > kill_after:
                child.kill()
                return "cancelled", None, None, f"killed: its work did not stop within {kill_after:g} s of job.cancel"
            if not ours.poll(POLL_SECONDS) and child.status() is None:
                continue
            try:   # a dead child's last words are read first; a child forked meanwhile may hold its pipe open
                message = ours.recv() if ours.poll() else None
            except (EOFError, OSError):
                message = None
            if message is None:
                if cancelled_at is not None:
                    return "cancelled", None, None, None
                return "failed", None, _died(child.wait()), None
            if message[0] == "progress":
                progress(*message[1:])
            elif message[0] == "log":
                _relog(*message[1:])
            elif message[0] == "done":
                return ("cancelled", None, None, None) if cancel_event.is_set() else ("done", message[1], None, None)
            elif message[0] == "failed":
                return "failed", None, message[1], None
            else:
                return "cancelled", None, None, None
    finally:
        ours.close()
        child.end(kill_after)


class _Child:
    """A forked child's pid and exit status (``os.waitpid``'s, reaped here only)."""

    def __init__(self, pid):
        self.pid, self._status = pid, None

    def status(self):
        """The exit status if the child has ended (negative: killed by that signal), else None."""
        if self._status is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self._status = os.waitstatus_to_exitcode(status)
        return self._status

    def wait(self):
        if self._status is None:
            self._status = os.waitstatus_to_exitcode(os.waitpid(self.pid, 0)[1])
        return self._status

    def kill(self):
        if self.status() is None:
            os.kill(self.pid, signal.SIGKILL)
        self.wait()

    def end(self, grace):
        """Reap the child, killing it if it has not exited within ``grace`` seconds."""
        deadline = time.monotonic() + grace
        while self.status() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        self.kill()


def _child(work, conn, label):
    """The child's side: run the work, report on ``conn``."""
    _die_with_parent()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)   # not the engine's stop handler
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # a terminal's Ctrl-C is the engine's to handle
    sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), write_through=True)
    sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), write_through=True)
    handler = _PipeLog(conn)
    for name in ("", "engine"):
        logger = logging.getLogger(name)
        logger.handlers = [handler]
    logging.getLogger("engine").propagate = False
    asked = [False]

    def cancelled():
        while not asked[0] and conn.poll():
            asked[0] = conn.recv() == _CANCEL
        return asked[0]

    def progress(fraction, frame=None, message=None):
        conn.send(("progress", fraction, frame, message))

    try:
        result = work(progress, cancelled)
        report = ("done", result)
    except (Cancelled, Interrupted):
        report = ("cancelled",)
    except RiglessError as exc:
        report = ("cancelled",) if cancelled() else ("failed", exc.to_dict())
    except Exception as exc:  # a job's bug must not take the engine down
        log.exception("%s failed", label)
        report = ("failed", {"code": "internal_error", "message": f"{type(exc).__name__}: {exc}"})
    try:
        conn.send(report)
    except Exception as exc:  # a result that cannot be pickled
        conn.send(("failed", {"code": "internal_error", "message": f"the job's result could not be sent: {exc}"}))


class _PipeLog(logging.Handler):
    """Sends the child's log records to the parent, which logs them again (:func:`_relog`)."""

    def __init__(self, conn):
        super().__init__(logging.DEBUG)
        self.conn = conn

    def emit(self, record):
        try:
            text = logging.Formatter().formatException(record.exc_info) if record.exc_info else None
            self.conn.send(("log", record.name, record.levelno, record.getMessage(), getattr(record, "event", None),
                            getattr(record, "sticky", False), text))
        except Exception:  # an event that cannot be pickled: said on the child's stderr, the work goes on
            self.handleError(record)


def _relog(name, level, message, event, sticky, traceback_text):
    """Log a child's record in the engine: the same message, event and stickiness, and its
    traceback as text (shown by formatters, left out of the ``log`` topic's message)."""
    logger = logging.getLogger(name)
    if not logger.isEnabledFor(level):
        return
    extra = {"sticky": sticky, **({"event": event} if event else {})}
    record = logger.makeRecord(name, level, "(forked job)", 0, "%s", (message,), None, extra=extra)
    record.exc_text = traceback_text
    logger.handle(record)


def _died(exitcode):
    if exitcode is not None and exitcode < 0:
        cause = f"was killed by {signal.Signals(-exitcode).name}"
        if -exitcode == signal.SIGKILL:
            cause += " (the kernel does this when memory runs out)"
    else:
        cause = f"exited with status {exitcode}"
    return {"code": "job_worker_died", "message": f"the job's worker process {cause} before it finished"}


def _send(conn, message):
    try:
        conn.send(message)
    except OSError:  # the child has gone already: its end is read next
        pass


def _imports_settled(timeout=IMPORT_WAIT):
    """Wait (at most ``timeout`` seconds) until no module is being imported by another
    thread: a child forked meanwhile would find that module's lock held for ever."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(getattr(getattr(m, "__spec__", None), "_initializing", False)
                                              for m in list(sys.modules.values())):
        time.sleep(0.01)


def _compiler_lock():
    from numba.core.compiler_lock import global_compiler_lock
    return global_compiler_lock


def _die_with_parent():
    """Ask Linux to kill this child when the engine thread that forked it dies."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the child ends with its work
        pass
