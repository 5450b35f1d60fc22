"""Job work in a forked child process, so that work stuck inside compiled code can be killed.

The child is a fork of the engine taken when the job gets its slot: the work's closure (the
deformer, its factors, the frames to solve) is shared copy-on-write as it was then, and the
child runs it alone. It reports over one pipe: ``("progress", fraction, frame, message)``,
``("log", logger, level, message, event)`` for the engine's log records, and last
``("done", result)``, ``("failed", error map)`` or ``("cancelled",)``. The parent sends
``"cancel"`` on ``job.cancel``, which the child's ``cancelled()`` reads; a child still running
:data:`KILL_AFTER` seconds after that is killed (SIGKILL), as is one whose engine dies
(``PR_SET_PDEATHSIG``). Lazy state the work builds in the child (a first refinement's factor)
is the child's own: the engine's deformer is not changed by a forked job.

A fork of a threaded process keeps only the forking thread, so the child must not need a lock
another thread held at the fork: numba's compiler lock is held across the fork (a kernel may
load from its cache in the child), the child's log records go to the pipe rather than the
engine's event queue, and no OpenMP thread pool is ever started in the engine (GNU OpenMP's
pool does not survive a fork): the ray caster is serial, and CHOLMOD's OpenMP regions run on
one thread (``OMP_THREAD_LIMIT=1``, set here before CHOLMOD is first loaded).
"""

import ctypes
import logging
import multiprocessing
import os
import signal
import time

from engine.errors import Cancelled, Interrupted, RiglessError

os.environ["OMP_THREAD_LIMIT"] = "1"
log = logging.getLogger(__name__)

#: Seconds after the cancel at which a child that has not stopped by itself is killed: its work
#: is its own (nothing in the engine changes), so killing it loses nothing.
KILL_AFTER = 0.25
#: Seconds between the parent's looks at the cancel flag while the child is silent.
POLL_SECONDS = 0.02
_CANCEL = "cancel"
_PR_SET_PDEATHSIG = 1


def run_forked(work, progress, cancel_event, kill_after=KILL_AFTER):
    """Run ``work(progress, cancelled)`` in a forked child; ``(state, result, error, message)``.

    ``state`` is ``"done"`` (with ``result``), ``"failed"`` (with the coded ``error`` map:
    the work's own, ``internal_error`` for a bug, ``job_worker_died`` when the child died
    without a word, such as killed by the kernel for memory) or ``"cancelled"``; ``message`` is
    set when the child had to be killed. ``progress`` is called here, in the caller's thread,
    with what the child reported; ``cancel_event`` (a :class:`threading.Event`) is watched
    every :data:`POLL_SECONDS`. None when no child could be forked: the caller runs the work
    itself.
    """
    context = multiprocessing.get_context("fork")
    ours, theirs = context.Pipe()
    child = context.Process(target=_child, args=(work, theirs), daemon=True, name="rigless-job")
    try:
        with _compiler_lock():
            child.start()
    except OSError as exc:   # no memory or processes left for a fork (a strict overcommit policy)
        log.warning("could not fork a job's worker process (%s): the job runs on its thread", exc)
        ours.close()
        return None
    finally:
        theirs.close()
    cancelled_at = None
    try:
        while True:
            if cancel_event.is_set() and cancelled_at is None:
                cancelled_at = time.monotonic()
                _send(ours, _CANCEL)
            if cancelled_at is not None and time.monotonic() - cancelled_at > kill_after:
                child.kill()
                return "cancelled", None, None, f"killed: its work did not stop within {kill_after:g} s of job.cancel"
            if not ours.poll(POLL_SECONDS) and child.exitcode is None:
                continue
            try:   # a dead child's last words are read first; a child forked meanwhile may hold its pipe open
                message = ours.recv() if ours.poll() else None
            except (EOFError, OSError):
                message = None
            if message is None:
                child.join()
                if cancelled_at is not None:
                    return "cancelled", None, None, None
                return "failed", None, _died(child.exitcode), None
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
        child.join(kill_after)
        if child.is_alive():
            child.kill()
            child.join()
        child.close()


def _child(work, conn):
    """The child's side: run the work, report on ``conn``, exit."""
    _compiler_lock().release()   # held by this thread across the fork
    _die_with_parent()
    for number in (signal.SIGTERM, signal.SIGINT):   # not the engine's stop handlers
        signal.signal(number, signal.SIG_DFL)
    engine = logging.getLogger("engine")
    engine.handlers = [_PipeLog(conn)]
    engine.propagate = False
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
        log.exception("job work failed")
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
        message = record.getMessage()
        if record.exc_info:
            message += "\n" + logging.Formatter().formatException(record.exc_info)
        self.conn.send(("log", record.name, record.levelno, message, getattr(record, "event", None)))


def _relog(name, level, message, event):
    logging.getLogger(name).log(level, "%s", message, extra={"event": event} if event else None)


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


def _compiler_lock():
    from numba.core.compiler_lock import global_compiler_lock
    return global_compiler_lock


def _die_with_parent():
    """Ask Linux to kill this child when the engine thread that forked it dies."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the child ends with its work
        pass
