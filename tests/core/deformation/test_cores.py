"""Issue 29: a retarget's work on two cores (engine.core.deformation.cores), the same frames
whether the second core takes its half or not."""

import os
import signal
import threading
import time

import numpy as np
import pytest

from bench.quality_scenes import bend, fraction, tube_mesh, tube_scene
from engine.core.deformation import cores
from engine.core.deformation.deformer import Deformer


@pytest.fixture(scope="module")
def bent():
    sc = tube_scene("tube90", tube_mesh(2500), bend(90.0))
    return sc, Deformer(sc.mesh, sc.handles)


def slow_ident():
    time.sleep(0.05)     # long enough for the worker to start the other half
    return threading.get_ident()


TWO_CORES = len(os.sched_getaffinity(0)) > 1


def test_both_halves_run_and_the_second_on_another_thread():
    threads = cores.both(slow_ident, threading.get_ident)
    assert threads[0] == threading.get_ident()
    assert (threads[1] != threads[0]) == TWO_CORES


def test_a_split_while_the_worker_is_busy_runs_both_halves_in_the_callers_thread():
    def busy():
        time.sleep(0.2)

    occupied = threading.Thread(target=lambda: cores.both(slow_ident, busy))   # the worker sleeps 0.2 s
    occupied.start()
    time.sleep(0.1)
    pool, free = cores._worker()
    if pool is not None:    # the worker is busy: a split now runs both halves here
        assert cores.both(threading.get_ident, threading.get_ident) == (threading.get_ident(),) * 2
    occupied.join()


def test_a_half_that_splits_again_runs_both_of_its_halves_itself():
    """The worker runs one half at a time: a split inside a half (an eased frame's local step)
    finds it busy and must not wait for it."""
    done = []

    def outer():
        return cores.both(lambda: "a", lambda: "b")

    runner = threading.Thread(target=lambda: done.append(cores.both(outer, outer)))
    runner.start()
    runner.join(timeout=20)
    assert not runner.is_alive(), "a nested split waited for the busy worker"
    assert done == [(("a", "b"), ("a", "b"))]


def test_an_error_in_the_second_half_reaches_the_caller_and_frees_the_worker():
    def fails():
        raise ValueError("half")

    with pytest.raises(ValueError, match="half"):
        cores.both(slow_ident, fails)
    with pytest.raises(ValueError, match="half"):
        cores.both(lambda: None, fails)          # not started yet: run in the caller's thread
    assert (cores.both(slow_ident, threading.get_ident)[1] != threading.get_ident()) == TWO_CORES


def test_each_item_is_worked_once_by_one_of_the_two_threads():
    worked, lock = [], threading.Lock()

    def work(item):
        time.sleep(0.002)
        with lock:
            worked.append((item, threading.get_ident()))

    counts = []
    cores.each(range(40), work, counts.append)
    assert sorted(item for item, _ in worked) == list(range(40))
    assert counts == sorted(set(counts)) and counts[-1] <= 40
    assert len({thread for _, thread in worked}) == (2 if TWO_CORES else 1)


def test_each_stops_taking_items_at_the_first_error():
    worked = []

    def work(item):
        if item == 3:
            raise ValueError("item 3")
        time.sleep(0.002)
        worked.append(item)

    with pytest.raises(ValueError, match="item 3"):
        cores.each(range(200), work)
    assert len(worked) < 20


def test_the_local_step_is_the_same_on_one_core_and_on_two(bent):
    sc, d = bent
    refiner = d.prepare_refinement()
    assert min(len(h) for h in refiner._halves) > 0.3 * sum(len(h) for h in refiner._halves)
    P = d.deform(sc.transforms)
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (len(P), 1))
    rhs2, q2 = np.empty_like(P), quats.copy()
    e2 = refiner.local(P, q2, rhs2)
    rhs1, q1 = np.empty_like(P), quats.copy()
    with cores.one_core():
        assert cores.both(threading.get_ident, threading.get_ident) == (threading.get_ident(),) * 2
        e1 = refiner.local(P, q1, rhs1)
    assert e1 == e2 and np.array_equal(rhs1, rhs2) and np.array_equal(q1, q2)
    assert not np.array_equal(q1, quats)      # the rotations were fitted


def test_keep_volumes_keeps_every_frame_as_keep_volume_does(bent):
    sc, d = bent
    frames = np.stack([d.deform({"top": fraction(sc.transforms["top"], t)}, refine=2) for t in (0.3, 0.6, 0.8, 1.0, 0.5)])
    one_by_one = np.stack([d.keep_volume(P)[0] for P in frames])
    seen = []
    d.keep_volumes(frames, done=seen.append)
    assert np.array_equal(frames, one_by_one)
    assert seen and seen == sorted(set(seen)) and 1 <= seen[0] and seen[-1] <= len(frames)


def test_keep_volumes_stops_when_its_check_raises(bent):
    sc, d = bent
    frames = np.stack([d.deform(sc.transforms, refine=1)] * 4)
    calls = []

    def check():
        calls.append(1)
        if len(calls) > 2:
            raise InterruptedError("cancelled")

    with pytest.raises(InterruptedError):
        d.keep_volumes(frames, check=check)
    assert len(calls) <= 4


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_child_splits_work_with_a_worker_of_its_own():
    cores.both(lambda: None, lambda: None)    # the parent's worker exists
    pid = os.fork()
    if pid == 0:   # the child: the parent's worker thread is gone
        code = 1
        try:
            result = cores.both(lambda: 1, lambda: 2)
            code = 0 if result == (1, 2) else 3
        finally:
            os._exit(code)
    for _ in range(400):      # 20 s at most: a child waiting for its parent's worker never ends
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.05)
    else:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        pytest.fail("the forked child's split never ended")
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0


def test_a_small_mesh_keeps_its_local_step_in_one_thread():
    sc = tube_scene("tube90", tube_mesh(600), bend(90.0))
    assert sc.mesh.n_vertices < cores.LEAST_VERTICES
    refiner = Deformer(sc.mesh, sc.handles).prepare_refinement()
    assert len(refiner._halves[0]) and not len(refiner._halves[1])


def test_an_interrupt_in_the_callers_work_stops_the_worker_taking_more():
    """Ctrl-C comes to the caller's thread, in its own item: the worker must not go on through
    every item left (the process would wait for it at exit)."""
    worked, lock = [], threading.Lock()

    def work(item):
        with lock:
            worked.append(item)
        if threading.current_thread() is threading.main_thread() and len(worked) > 3:
            raise KeyboardInterrupt
        time.sleep(0.005)

    with pytest.raises(KeyboardInterrupt):
        cores.each(range(400), work)
    time.sleep(0.1)
    assert len(worked) < 50
