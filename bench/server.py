"""Engine server benchmark: ``deform`` over the protocol vs in-process, request throughput, and
ping latency while an animate job runs. Prints a markdown table (medians over ``--runs``).

Usage: .venv/bin/python bench/server.py [--mesh armadillo.obj] [--runs 5] [--frames 20]
"""

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import zmq

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench"), str(ROOT / "tests")]

from clients.python.client import Client, RemoteError  # noqa: E402
from engine.wire.codec import pack, unpack  # noqa: E402
from tests.helpers import free_ports  # noqa: E402
from deform import SHARED, edit, edit_handles  # noqa: E402
from engine.core.deformation.deformer import Deformer  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402


def start_engine(workspace, extra=()):
    """``(process, client)`` of a ``rigless serve`` on free ports, with ``extra`` options."""
    endpoint, events = (f"tcp://127.0.0.1:{port}" for port in free_ports(2))
    proc = subprocess.Popen([sys.executable, "-m", "clients.cli", "serve", "--endpoint", endpoint,
                             "--events", events, "--workspace", str(workspace), *extra],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client = Client(endpoint, events, timeout=120)
    for _ in range(200):
        try:
            client.ping(timeout=0.5)
            return proc, client
        except RemoteError:
            continue
    raise RuntimeError("engine did not start")


def stop_engine(proc, client):
    """Shut the engine of :func:`start_engine` down and wait for its process."""
    try:
        client.shutdown()
    except RemoteError:
        pass
    proc.wait(30)


def timed(call, repeat):
    """Median seconds of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def throughput(endpoint, seconds=1.0, window=64):
    """Pipelined ``ping`` requests per second from one DEALER with ``window`` in flight."""
    s = zmq.Context.instance().socket(zmq.DEALER)
    s.connect(endpoint)
    sent = done = 0
    frame = pack({"id": 0, "cmd": "ping"})
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        while sent - done < window:
            s.send(frame)
            sent += 1
        unpack(s.recv())
        done += 1
    while done < sent:
        s.recv()
        done += 1
    rate = done / (time.perf_counter() - start)
    s.close(0)
    return rate


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", default="armadillo.obj")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--frames", type=int, default=20)
    opts = parser.parse_args()

    mesh = Mesh.load(SHARED / opts.mesh)
    handles = edit_handles(mesh)
    deformer = Deformer(mesh, handles)
    frames = [edit(deformer, k) for k in range(opts.frames)]

    proc, client = start_engine(SHARED)
    try:
        client.load("m", opts.mesh)
        for h in handles:
            client.set_handle("m", h.name, h.vertices)
        client.deform("m", frames[0])  # builds the engine's deformer
        rows = []
        for _ in range(opts.runs):
            local = timed(lambda: [deformer.deform(f) for f in frames], 1) / len(frames)
            remote = timed(lambda: [client.deform("m", f) for f in frames], 1) / len(frames)
            remote8 = timed(lambda: [client.deform("m", f, precision="f8") for f in frames], 1) / len(frames)
            ping = timed(client.ping, 200)
            rate = throughput(client.endpoint)
            rows.append((local, remote, remote8, ping, rate))
        local, remote, remote8, ping, rate = np.median(np.array(rows), axis=0)

        job = client.animate("m", [edit(deformer, k) for k in range(400)])
        time.sleep(0.2)
        busy = []
        while client.job_status(job)["state"] in ("queued", "running") and len(busy) < 2000:
            start = time.perf_counter()
            client.ping()
            busy.append(time.perf_counter() - start)
            time.sleep(0.002)
        client.job_cancel(job)
        busy_ms = np.array(busy) * 1e3
    finally:
        stop_engine(proc, client)

    n = mesh.n_vertices
    print(f"\n### Engine server ({opts.mesh}: {n} vertices, {len(mesh.faces)} faces, "
          f"{len(handles)} handles, {opts.frames} frames x {opts.runs} runs, medians)\n")
    print("| measure | value |")
    print("|---|---|")
    print(f"| deform in-process | {local * 1e3:.2f} ms |")
    print(f"| deform over protocol (f4 reply, {n * 12 / 1e6:.2f} MB) | {remote * 1e3:.2f} ms |")
    print(f"| ratio protocol / in-process (target <= 1.1) | {remote / local:.3f} |")
    print(f"| deform over protocol (f8 reply, {n * 24 / 1e6:.2f} MB) | {remote8 * 1e3:.2f} ms "
          f"(ratio {remote8 / local:.3f}) |")
    print(f"| ping round trip, idle | {ping * 1e3:.3f} ms |")
    print(f"| small requests, pipelined (1 client, 64 in flight) | {rate:,.0f} req/s |")
    print(f"| ping while an animate job runs: p50 / p99 (target p99 <= 10 ms), {len(busy_ms)} pings "
          f"| {np.percentile(busy_ms, 50):.2f} / {np.percentile(busy_ms, 99):.2f} ms |")


if __name__ == "__main__":
    main()
