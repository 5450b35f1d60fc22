"""Jobs in-process: arguments bounded before a job is accepted, cancel within a second, slots and
memory freed, finished results evicted by count, bytes and age."""

import gc
import threading
import time
import weakref

import numpy as np
import pytest

from engine.errors import RiglessError
from engine.server.context import Limits
from engine.server.jobs import Jobs
from tests.helpers import grid, local_context


def wait_until(condition, timeout):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def spin(progress, cancelled):
    """Work that never looks at ``cancelled``: a pure-Python loop."""
    x = 0
    while True:
        x += 1


def code_of(call, *args):
    with pytest.raises(RiglessError) as info:
        call(*args)
    return info.value.code


@pytest.fixture
def ctx(tmp_path):
    ctx = local_context(tmp_path)
    V, F = grid(8)
    ctx.call("mesh.upload", {"mesh": "g", "vertices": V, "faces": F})
    ctx.call("handle.set", {"mesh": "g", "handle": "left", "vertices": np.flatnonzero(V[:, 0] < 1e-9)})
    ctx.call("handle.set", {"mesh": "g", "handle": "right", "vertices": np.flatnonzero(V[:, 0] > 1 - 1e-9)})
    yield ctx
    ctx.jobs.shutdown(timeout=2)


@pytest.mark.parametrize("extra, code", [
    ({"steps": 1e20}, "walk_bad_steps"),
    ({"steps": 10 ** 7}, "walk_bad_steps"),
    ({"fps": 1e9}, "animation_bad_timing"),
    ({"cadence": "x"}, "walk_bad_cadence"),
    ({"cadence": 1e-6}, "job_too_large"),
    ({"steps": 10_000, "fps": 1000}, "job_too_large"),
    ({"direction": [1, 0]}, "walk_bad_direction"),
    ({"path": [[0, 0, 0], [1, 0]]}, "path_bad_points"),
])
def test_walk_arguments_are_bounded_before_the_job_is_accepted(ctx, extra, code):
    args = {"mesh": "g", "left_foot": "left", "right_foot": "right", "up": [0, 0, 1], "direction": [1, 0, 0], **extra}
    assert code_of(ctx.call, "walk", args) == code
    assert ctx.jobs.list() == []


@pytest.mark.parametrize("args, code", [
    ({"tracks": [{"handle": "right", "vertex": 7, "path": {"points": [[1, 0, 0], [1, 1, 0]]}}], "duration": 1e9},
     "job_too_large"),
    ({"tracks": [], "duration": 1}, "animation_no_tracks"),
    ({"frames": [{}], "fps": 1e9}, "animation_bad_timing"),
])
def test_animate_arguments_are_bounded_before_the_job_is_accepted(ctx, args, code):
    assert code_of(ctx.call, "animate", {"mesh": "g", **args}) == code


def test_a_motion_plugin_gets_the_same_bounds(tmp_path):
    from engine.pluginhost.registry import Registry

    ctx = local_context(tmp_path)
    ctx.plugins = Registry(ctx.commands, shipped=True, entry_points=False)
    ctx.plugins.reload()
    V, F = grid(8)
    ctx.call("mesh.upload", {"mesh": "g", "vertices": V, "faces": F})
    for side, ids in (("left", [0, 8]), ("right", [7, 15])):
        ctx.call("handle.set", {"mesh": "g", "handle": side, "vertices": ids})
    base = {"mesh": "g", "generator": "hop", "left_foot": "left", "right_foot": "right"}
    assert code_of(ctx.call, "motion", {**base, "hops": 10 ** 9}) == "walk_bad_steps"
    assert code_of(ctx.call, "motion", {**base, "up": [float("nan"), 0, 1]}) == "walk_bad_direction"
    assert code_of(ctx.call, "motion", {**base, "rate": 1e-9}) == "job_too_large"


def test_cancel_stops_a_job_that_never_checks_within_a_second_and_frees_its_slot():
    jobs = Jobs(lambda topic, payload: None, Limits(max_jobs=1))
    job = jobs.submit("spin", spin)
    assert wait_until(lambda: job.state == "running", 5)
    with pytest.raises(RiglessError) as info:
        jobs.submit("spin", spin)
    assert info.value.code == "too_many_jobs"
    start = time.monotonic()
    jobs.cancel(job.id)
    assert wait_until(lambda: job.state == "cancelled" and not job.thread.is_alive(), 1.0)
    assert time.monotonic() - start < 1.0
    again = jobs.submit("spin", spin)  # the slot is free again
    jobs.cancel(again.id)
    assert wait_until(lambda: again.state == "cancelled", 1.0)


def test_a_queued_job_is_cancelled_at_once():
    jobs = Jobs(lambda topic, payload: None, Limits(max_jobs=3), workers=1)
    running, queued = jobs.submit("spin", spin), jobs.submit("spin", spin)
    assert wait_until(lambda: running.state == "running", 5)
    assert jobs.cancel(queued.id).state == "cancelled"
    jobs.cancel(running.id)
    assert wait_until(lambda: running.state == "cancelled" and not queued.thread.is_alive(), 2.0)


def holding_work(ending, started, refs):
    """Work whose closure is the only holder of an 8 MB array (``refs`` gets a weak reference to it)."""
    held = np.ones(1 << 20)
    refs.append(weakref.ref(held))

    def work(progress, cancelled):
        started.set()
        while not cancelled():
            if ending == "failed":
                raise RiglessError("it broke", code="bad_argument")
            time.sleep(0.01)
        return {"vertices": held}

    return work


@pytest.mark.parametrize("ending", ["cancelled", "failed"])
def test_a_cancelled_or_failed_job_frees_what_its_work_held(ending):
    jobs = Jobs(lambda topic, payload: None)
    started, refs = threading.Event(), []
    job = jobs.submit("hold", holding_work(ending, started, refs))
    assert started.wait(5)
    if ending == "cancelled":
        jobs.cancel(job.id)
    assert wait_until(lambda: job.state == ending and not job.thread.is_alive(), 2.0)
    gc.collect()
    assert refs[0]() is None and job.result is None


def finished(jobs, nbytes):
    job = jobs.submit("data", lambda progress, cancelled: {"vertices": np.zeros(nbytes, dtype=np.uint8)})
    assert wait_until(lambda: job.state == "done", 5)
    return job.id


def test_results_are_evicted_by_count_then_answer_job_evicted():
    jobs = Jobs(lambda topic, payload: None, Limits(max_job_results=2))
    ids = [finished(jobs, 10) for _ in range(3)]
    assert code_of(jobs.result, ids[0]) == "job_evicted"
    assert jobs.get(ids[0]).status()["evicted"] is True and jobs.get(ids[0]).status()["state"] == "done"
    assert [len(jobs.result(i)["vertices"]) for i in ids[1:]] == [10, 10]


def test_results_are_evicted_by_total_bytes_but_the_newest_is_kept():
    jobs = Jobs(lambda topic, payload: None, Limits(max_result_bytes=15 << 20))
    first, second = finished(jobs, 10 << 20), finished(jobs, 10 << 20)
    assert code_of(jobs.result, first) == "job_evicted"
    assert len(jobs.result(second)["vertices"]) == 10 << 20
    huge = finished(jobs, 20 << 20)
    assert code_of(jobs.result, second) == "job_evicted" and jobs.result(huge) is not None


def test_results_are_evicted_by_age():
    jobs = Jobs(lambda topic, payload: None, Limits(result_seconds=0.2))
    job = finished(jobs, 10)
    time.sleep(0.3)
    assert code_of(jobs.result, job) == "job_evicted"
    assert jobs.list()[0]["evicted"] is True


def test_a_motion_whose_defaults_are_none_is_checked_like_one_that_leaves_them_out():
    from engine.server.commands.job import checked_gait

    def shuffle(deformer, left_foot, right_foot, steps=None, direction=None, up=None, slope_deg=None,
                in_place=False):
        """A plugin motion that lets its own code pick these."""

    options = {"left_foot": "l", "right_foot": "r", "in_place": True}
    checked_gait(Limits(), options, shuffle, 100, handles=["l", "r"])          # no conflict, no bad axis
    with pytest.raises(RiglessError) as error:
        checked_gait(Limits(), {**options, "slope_deg": 5.0}, shuffle, 100, handles=["l", "r"])
    assert error.value.code == "walk_in_place_conflict"


def test_a_walk_request_over_stored_settings_drops_what_it_overrules():
    """A cycle in place drops the stored route and slope; a lift asked for drops the stored
    knee aim (which would lower or raise it), unless the request aims too."""
    from engine.server.commands.job import over_stored

    stored = {"lift": 0.1, "swing_knee": 35.0, "path": [[0, 0, 0], [0, 0, 1]], "slope_deg": 5.0, "steps": 4}
    assert over_stored(stored, {}) == stored
    assert over_stored(stored, {"in_place": True}) == {"lift": 0.1, "swing_knee": 35.0, "steps": 4, "in_place": True}
    assert over_stored(stored, {"lift": 0.2}) == {"lift": 0.2, "path": stored["path"], "slope_deg": 5.0, "steps": 4}
    assert over_stored(stored, {"lift": 0.2, "swing_knee": 30.0})["swing_knee"] == 30.0
