"""Concurrency and jobs: many clients at once, job progress events, cancel, limits."""

import threading
import time

import numpy as np
import pytest
import zmq

from clients.python.client import RemoteError
from engine.wire.codec import pack, unpack
from tests.helpers import grid


def lift(z):
    M = np.eye(4)
    M[2, 3] = z
    return M


def test_eight_clients_of_two_hundred_requests_get_their_own_replies(engine):
    failures = []

    def run(k):
        ctx = zmq.Context.instance()
        s = ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.connect(engine.endpoint)
        try:
            ids = [f"c{k}-{i}" for i in range(200)]
            for i, rid in enumerate(ids):  # pipelined: all sent before any reply is read
                s.send(pack({"id": rid, "cmd": "ping" if i % 2 else "mesh.list"}))
            seen = []
            for _ in ids:
                if not s.poll(20000):
                    failures.append(f"client {k}: timeout after {len(seen)} replies")
                    return
                reply = unpack(s.recv())
                assert reply["ok"], reply
                seen.append(reply["id"])
            if seen != ids:
                failures.append(f"client {k}: replies out of order or mismatched")
        finally:
            s.close()

    threads = [threading.Thread(target=run, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not failures


def test_a_req_socket_works_too(engine):
    s = zmq.Context.instance().socket(zmq.REQ)
    s.connect(engine.endpoint)
    s.send(pack({"id": 1, "cmd": "ping"}))
    assert s.poll(5000) and unpack(s.recv())["result"]["pong"]
    s.close(0)


@pytest.fixture
def animated(client):
    V, F = grid(20)
    client.upload("anim", V, F)
    client.set_handle("anim", "left", np.flatnonzero(V[:, 0] < 1e-9))
    client.set_handle("anim", "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
    return V


def test_animate_job_reports_progress_events_and_its_result(client, animated):
    frames = [{"right": lift(z)} for z in np.linspace(0, 0.5, 40)]
    client.subscribe(["job."])
    time.sleep(0.2)  # let the subscription reach the engine before the job starts
    job = client.animate("anim", frames, fps=30, refine=0)  # the paper's frames, as deform gives them
    seen = []
    status = client.wait(job, on_progress=seen.append, timeout=30)
    assert status["state"] == "done"
    assert seen and seen[-1]["state"] == "done"
    assert all(0 <= e["progress"] <= 1 for e in seen)
    result = client.job_result(job)
    assert (result["frames"], result["fps"], result["vertices"].shape) == (40, 30.0, (40, len(animated), 3))
    paper = client.call("deform", mesh="anim", transforms=frames[-1], refine=0)["vertices"]
    np.testing.assert_allclose(result["vertices"][-1], paper, atol=1e-5)
    assert "vertices" not in client.job_result(job, vertices=False)
    assert client.job_status(job)["progress"] == 1.0


def test_waiting_on_a_job_that_already_finished_still_shows_its_progress(client, animated):
    """A fast job can end before ``wait`` looks (a loaded CI machine): the events the client's
    subscription already holds still reach ``on_progress``, the last its end."""
    client.subscribe(["job."])
    time.sleep(0.2)  # let the subscription reach the engine before the job starts
    job = client.animate("anim", [{"right": lift(z)} for z in np.linspace(0, 0.2, 5)], refine=0)
    while client.job_status(job)["state"] != "done":
        time.sleep(0.01)
    seen = []
    assert client.wait(job, on_progress=seen.append, timeout=30)["state"] == "done"
    assert seen and seen[-1]["state"] == "done" and all(e["job"] == job for e in seen)


def test_ping_answers_while_a_job_runs_and_cancel_stops_it(client, animated):
    job = client.animate("anim", [{"right": lift(z)} for z in np.linspace(0, 1, 20000)])
    latencies = []
    for _ in range(50):
        start = time.perf_counter()
        client.ping()
        latencies.append(time.perf_counter() - start)
    assert client.job_status(job)["state"] in ("queued", "running")
    with pytest.raises(RemoteError) as info:
        client.job_result(job)
    assert info.value.code == "job_not_done"
    client.job_cancel(job)
    assert client.wait(job, timeout=10)["state"] == "cancelled"
    with pytest.raises(RemoteError) as info:
        client.job_result(job)
    assert info.value.code == "job_cancelled"
    assert np.percentile(latencies, 50) < 0.05


def test_job_errors_are_coded(client, animated):
    for args, code in [({"frames": [{"nope": np.eye(4)}]}, "unknown_handle"), ({}, "missing_argument"),
                       ({"frames": []}, "bad_argument")]:
        with pytest.raises(RemoteError) as info:
            client.call("animate", mesh="anim", **args)
        assert info.value.code == code
    with pytest.raises(RemoteError) as info:
        client.job_status("nope")
    assert info.value.code == "unknown_job"


def test_too_many_jobs_is_a_coded_error(client, animated):
    long = [{"right": lift(z)} for z in np.linspace(0, 1, 5000)]
    jobs = []
    with pytest.raises(RemoteError) as info:
        for _ in range(10):
            jobs.append(client.animate("anim", long))
    assert info.value.code == "too_many_jobs" and len(jobs) == 4
    for job in jobs:
        client.job_cancel(job)
    for job in jobs:
        client.wait(job, timeout=20)


def test_a_finished_job_exports_through_the_protocol_and_the_cli(client, animated, engine):
    import subprocess
    import sys

    from tests.helpers import REPO

    frames = [{"right": lift(z)} for z in np.linspace(0, 0.3, 6)]
    job = client.animate("anim", frames, fps=12)
    assert client.wait(job, timeout=30)["state"] == "done"
    r = client.call("export", job=job, path="exports/anim", format="pc2", start_frame=5)
    assert r["paths"] == ["exports/anim.pc2"] and (r["frames"], r["fps"]) == (6, 12.0)
    data = (engine.workspace / "exports" / "anim.pc2").read_bytes()
    assert data[:12] == b"POINTCACHE2\0" and np.frombuffer(data[20:24], "<f4")[0] == 5.0
    cli = subprocess.run([sys.executable, "-m", "clients.cli", "export", job, "exports/anim.usda",
                          "--endpoint", engine.endpoint, "--events", engine.events],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0 and "exports/anim.usda" in cli.stdout, cli.stderr
    for args, code in [({"job": job, "path": "a.fbx"}, "export_format_unsupported"),
                       ({"job": job, "path": "../out.pc2"}, "path_outside_workspace"),
                       ({"job": "nope", "path": "a.pc2"}, "unknown_job")]:
        with pytest.raises(RemoteError) as info:
            client.call("export", **args)
        assert info.value.code == code


def test_cancel_stops_a_long_walk_within_a_second_and_frees_its_slot(client, animated):
    V = animated
    client.set_handle("anim", "left", np.flatnonzero((V[:, 0] < 0.1) & (V[:, 1] < 0.1)))
    client.set_handle("anim", "right", np.flatnonzero((V[:, 0] > 0.9) & (V[:, 1] < 0.1)))
    job = client.call("walk", mesh="anim", left_foot="left", right_foot="right", steps=5000, up=[0, 1, 0],
                      direction=[0, 0, 1])["job"]
    while client.job_status(job)["state"] == "queued":
        time.sleep(0.01)
    time.sleep(0.3)  # well into its planning loops, which never look at the cancel flag
    start = time.monotonic()
    client.job_cancel(job)
    while client.job_status(job)["state"] != "cancelled":
        assert time.monotonic() - start < 1.0, "the walk was still running a second after job.cancel"
        time.sleep(0.01)
    others = [client.animate("anim", [{"right": lift(0.1)}]) for _ in range(4)]  # every slot is free again
    for other in others:
        assert client.wait(other, timeout=30)["state"] == "done"


def test_finished_results_are_evicted_by_the_engines_policy(tmp_path):
    from tests.helpers import EngineProcess

    engine = EngineProcess(tmp_path, extra=["--max-job-results", "1"]).start()
    try:
        with engine.client() as c:
            V, F = grid(6)
            c.upload("m", V, F)
            c.set_handle("m", "h", [0, 1])
            first = c.animate("m", [{"h": lift(0.1)}])
            assert c.wait(first, timeout=30)["state"] == "done"
            second = c.animate("m", [{"h": lift(0.2)}])  # finishes later, so the first result is the oldest
            assert c.wait(second, timeout=30)["state"] == "done"
            deadline = time.monotonic() + 5  # the eviction is announced just after the second job's end
            while not c.job_status(first).get("evicted"):
                assert time.monotonic() < deadline
                time.sleep(0.01)
            with pytest.raises(RemoteError) as info:
                c.job_result(first)
            assert info.value.code == "job_evicted"
            with pytest.raises(RemoteError) as info:
                c.call("export", job=first, path="a.pc2")
            assert info.value.code == "job_evicted"
            assert c.job_result(second)["frames"] == 1
    finally:
        engine.stop()
