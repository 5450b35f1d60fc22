"""Two halves of one piece of work on two of the machine's cores.

The halves run compiled kernels that release the GIL (``@njit(nogil=True)``), so a second
Python thread runs beside the caller's. Work is always cut in the same two halves, whatever
the machine, so results do not depend on its cores.

One worker thread takes one half at a time. A caller that finds it busy (another job's half,
or a half that itself splits its work: an eased frame's local steps) runs both halves
itself, so nobody ever waits for the worker but for its own half, and a half running on the
worker never waits at all. With one core every half runs in its caller's thread.

The worker is the process's own: a forked job (:mod:`engine.server.forked`) keeps no thread
of its parent, so its first split starts a new one.
"""

import os
import threading
from concurrent.futures import ThreadPoolExecutor, wait
from contextlib import contextmanager

#: Vertices under which a mesh's work stays in one thread: the handing over, and two threads
#: taking turns at the Python between kernels, cost more than the second core gives (a retarget
#: of a 480-vertex knight 188 -> 158 frames a second split, of a 1816-vertex robot 326 either way,
#: of Ely's 4437 vertices 13 -> 15).
LEAST_VERTICES = 2000

_state = {"pool": None, "pid": None, "free": None, "one core": 0}
_lock = threading.Lock()


def worth_splitting(vertices):
    """Whether the work on a mesh of ``vertices`` goes on two cores (:data:`LEAST_VERTICES`)."""
    return vertices >= LEAST_VERTICES


def both(first, second):
    """``(first(), second())``: ``second`` on the worker thread when the process has two
    cores or more and the worker is free, ``first`` meanwhile in the caller's. A ``second``
    the worker has not started by the time ``first`` is done runs in the caller's thread (the
    worker was not given a core meanwhile). An error in ``first`` is raised once ``second``
    is done."""
    pool, free = _worker()
    if pool is None or _state["one core"] or not free.acquire(blocking=False):
        return first(), second()

    def held():
        try:
            return second()
        finally:
            free.release()

    later = pool.submit(held)
    try:
        result = first()
    except BaseException:
        if later.cancel():
            free.release()
        else:
            wait([later])
        raise
    if later.cancel():
        free.release()
        return result, second()
    return result, later.result()


def each(items, work, done=None, split=True):
    """``work(item)`` for every one of ``items``, the caller's thread and the worker's each
    taking the next as it is free (the items must not depend on one another); ``done(count)``
    in the caller's thread after each item it finished, ``count`` the items finished by
    both. The first error (or an interrupt) stops both threads taking more, and is raised.
    ``split=False`` works them all in the caller's thread."""
    items = list(items)
    lock = threading.Lock()
    state = {"next": 0, "finished": 0}

    def take(finished):
        with lock:
            state["finished"] += finished
            k = state["next"]
            state["next"] = min(k + 1, len(items))
            return k, state["finished"]

    def run(report):
        k, _ = take(0)
        try:
            while k < len(items):
                work(items[k])
                k, count = take(1)
                if report is not None:
                    report(count)
        except BaseException:   # an error, or Ctrl-C in the caller's work
            with lock:
                state["next"] = len(items)
            raise

    if split:
        both(lambda: run(done), lambda: run(None))
    else:
        run(done)


@contextmanager
def one_core():
    """Within it, every split in the process runs both halves in its caller's thread: a
    benchmark's baseline, or a core kept free for something else."""
    with _lock:
        _state["one core"] += 1
    try:
        yield
    finally:
        with _lock:
            _state["one core"] -= 1


def _worker():
    """The process's worker pool (one thread) and the lock a half holds while on it, or
    ``(None, None)`` on one core."""
    pid = os.getpid()
    if _state["pid"] != pid:
        with _lock:
            if _state["pid"] != pid:
                many = len(os.sched_getaffinity(0)) > 1
                _state["pool"] = ThreadPoolExecutor(1, thread_name_prefix="rigless-half") if many else None
                _state["free"] = threading.Lock()
                _state["pid"] = pid
    return _state["pool"], _state["free"]


def _after_fork():
    """A forked child's lock is new: another of the parent's threads may have held it (its
    worker and the worker's lock are new too, :func:`_worker` seeing another pid)."""
    global _lock
    _lock = threading.Lock()


os.register_at_fork(after_in_child=_after_fork)
