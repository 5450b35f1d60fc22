"""Ping latency while slow requests run: uploads (mesh validation), first deforms (deformer
builds), large selections and scene loads, each from a second client process; and how long
another client's request waits behind requests that are cheap to send and were dear to read.

One process pings the engine every 2 ms (DEALER, one request in flight) while another runs the
slow request; the table gives the slow request's time and the ping latencies seen meanwhile
(p50 / p99 / max over all pings of all runs; median duration over ``--runs``). Targets
(issue #15): ping p99 <= 10 ms and no ping over 100 ms, the 2M-vertex upload included.

The second table sends each of issue 33's attacks (an args map of 1M keys, 5M empty lists,
10M vertex ids, a 50 MB id, an OBJ of 3M copies of one face, ...) from one socket and, 5 ms
later, ``mesh.list`` (a request the engine itself answers) from another; it gives the
attack's reply code and time and the other request's wait, median and max over ``--runs``.
Target (issue 33): the attack refused or answered within 100 ms of its arrival, the other
request waiting at most 250 ms.

The third table (``--cancel``) starts walk jobs (refined, pose-less, on a grid of
``--cancel-size``) and cancels each at a spread of moments after it starts, first frame and
refinement build included; it gives the time from ``job.cancel`` to the ``cancelled`` state
seen by ``job.status`` polls every 2 ms, median and max. Target (issue 33): a job stops within
0.25 s of its work where it checks, and is killed by 1 s whatever it does.

Usage: .venv/bin/python bench/responsiveness.py [--runs 3] [--sizes 43k,300k,2M] [--build 43k,300k]
       [--attacks] [--cancel] [--cancel-size 43k] (``--sizes "" --build "" --attacks``: the attacks alone)
"""

import argparse
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import msgpack
import numpy as np
import zmq

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from clients.python.client import Client  # noqa: E402
from engine.wire.codec import unpack  # noqa: E402
from tests.helpers import GRID_SIDES as SIDES, EngineProcess, grid  # noqa: E402

#: Seconds between an attack's send and the other client's request.
LAG = 0.005


def pinger(endpoint, events, stop, out):
    """Ping until ``stop`` is set; put the latencies (seconds) on ``out``."""
    latencies = []
    with Client(endpoint, events, timeout=600) as c:
        while not stop.is_set():
            start = time.perf_counter()
            c.ping()
            latencies.append(time.perf_counter() - start)
            time.sleep(0.002)
    out.put(latencies)


def measured(engine, work):
    """``(seconds of work(client), ping latencies meanwhile)``; the pings run in another process."""
    stop, out = mp.Event(), mp.Queue()
    ping = mp.Process(target=pinger, args=(engine.endpoint, engine.events, stop, out))
    ping.start()
    time.sleep(0.5)
    with engine.client(timeout=1800) as c:
        start = time.perf_counter()
        work(c)
        seconds = time.perf_counter() - start
    stop.set()
    latencies = out.get()
    ping.join()
    return seconds, latencies


def cases(sizes, builds):
    """``(name, size label, setup(client), work(client))`` for every measured operation."""
    out = []
    for label in sizes:
        V, F = grid(SIDES[label])
        name = f"m{label}"
        out.append(("mesh.upload", label, lambda c: None, lambda c, V=V, F=F, name=name: c.upload(name, V, F)))
        sphere = {"center": [0.5, 0.5, 0.0], "radius": 0.01}
        out.append(("handle.select grow 10^6", label, lambda c, V=V, F=F, name=name: c.upload(name, V, F),
                    lambda c, name=name, s=sphere: c.select(name, grow=10 ** 6, of={"sphere": s})))
    for label in builds:
        V, F = grid(SIDES[label])
        name = f"b{label}"

        def setup(c, V=V, F=F, name=name):
            c.upload(name, V, F)
            c.set_handle(name, "left", np.flatnonzero(V[:, 0] < 1e-9))
            c.set_handle(name, "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))

        def first_deform(c, name=name, V=V):
            c.set_handle(name, "left", np.flatnonzero(V[:, 0] < 1e-9))  # a new layout: the next deform builds
            M = np.eye(4)
            M[2, 3] = 0.1
            c.deform(name, {"right": M})

        out.append(("first deform (build)", label, setup, first_deform))
    return out


def attacks(workspace):
    """``(name, request frame)`` of issue 33's cheap-to-send requests; writes the OBJ they load."""
    (workspace / "one_face.obj").write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n" + b"f 1 2 3\n" * 3_000_000)
    frames = [
        ("args map of 1M keys", {"cmd": "mesh.list", "args": {str(k): 0 for k in range(1_000_000)}}),
        ("args map of 60k keys (within the limit)", {"cmd": "mesh.list", "args": {str(k): 0 for k in range(60_000)}}),
        ("5M empty lists", {"cmd": "mesh.list", "args": {"x": [[]] * 5_000_000}}),
        ("10 lists of 500k empty lists", {"cmd": "mesh.list", "args": {"x": [[[]] * 500_000] * 10}}),
        ("10M vertex ids", {"cmd": "handle.set", "args": {"mesh": "g", "handle": "h",
                                                          "vertices": list(range(10_000_000))}}),
        ("500k vertex ids (within the limit)", {"cmd": "handle.set", "args": {"mesh": "g", "handle": "h",
                                                                             "vertices": [0] * 500_000}}),
        ("50 MB id", {"id": "x" * (50 << 20), "cmd": "ping"}),
        ("OBJ of 3M copies of one face", {"cmd": "mesh.load", "args": {"mesh": "f", "path": "one_face.obj"}}),
    ]
    return [(name, msgpack.packb({"id": 1, **message}, use_bin_type=True)) for name, message in frames]


def attacked(engine, frame):
    """``(attack reply code, attack seconds, other request's seconds)`` for one attack frame."""
    context = zmq.Context.instance()
    attacker, other = (context.socket(zmq.DEALER) for _ in range(2))
    for socket in (attacker, other):
        socket.setsockopt(zmq.LINGER, 0)
        socket.connect(engine.endpoint)
    try:
        for socket in (attacker, other):  # both connected before the clock starts
            socket.send(msgpack.packb({"id": 0, "cmd": "ping"}))
            socket.poll(10_000)
            socket.recv()
        start = time.perf_counter()
        attacker.send(frame, copy=False)
        time.sleep(LAG)
        asked = time.perf_counter()
        other.send(msgpack.packb({"id": 2, "cmd": "mesh.list"}))
        other.poll(600_000)
        other.recv()
        waited = time.perf_counter() - asked
        attacker.poll(600_000)
        reply = unpack(attacker.recv())
        took = time.perf_counter() - start
        return ("ok" if reply["ok"] else reply["error"]["code"]), took, waited
    finally:
        attacker.close()
        other.close()


def attack_rows(engine, workspace, runs):
    with engine.client() as c:
        V, F = grid(8)
        c.upload("g", V, F)
    rows = []
    for name, frame in attacks(workspace):
        results = [attacked(engine, frame) for _ in range(runs)]
        took, waited = np.array([r[1] for r in results]) * 1e3, np.array([r[2] for r in results]) * 1e3
        rows.append((name, f"{len(frame) / 2**20:.1f}", results[-1][0], f"{np.median(took):.0f}",
                     f"{np.median(waited):.0f}", f"{waited.max():.0f}"))
        print(" | ".join(rows[-1]), file=sys.stderr, flush=True)
    return rows


#: Seconds after a job starts at which ``--cancel`` cancels it.
CANCEL_AFTER = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0)


def cancel_rows(engine, label, runs):
    """``(moment, state, median ms, max ms)`` of walk jobs cancelled at each of :data:`CANCEL_AFTER`."""
    V, F = grid(SIDES[label])
    rows = []
    with engine.client(timeout=600) as c:
        c.upload("c", V, F)
        for delay in CANCEL_AFTER:
            waits, states = [], set()
            for _ in range(runs):
                c.set_handle("c", "left", np.flatnonzero(V[:, 0] < 1e-9))  # a new layout: the job builds
                c.set_handle("c", "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
                job = c.call("walk", mesh="c", left_foot="left", right_foot="right", steps=8,
                             direction=[0, 0, 1], up=[0, 1, 0])["job"]
                while c.call("job.status", job=job)["state"] == "queued":
                    time.sleep(0.002)
                time.sleep(delay)
                start = time.perf_counter()
                c.call("job.cancel", job=job)
                while (state := c.call("job.status", job=job)["state"]) == "running":
                    time.sleep(0.002)
                waits.append(time.perf_counter() - start)
                states.add(state)
            w = np.array(waits) * 1e3
            rows.append((f"{delay:g} s", "/".join(sorted(states)), f"{np.median(w):.0f}", f"{w.max():.0f}"))
            print(" | ".join(rows[-1]), file=sys.stderr, flush=True)
    return rows


def table(title, header, rows):
    """Print a markdown table of string ``rows`` under ``title``."""
    print(f"\n{title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(row) + " |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--sizes", default="43k,300k,2M", help="mesh sizes for uploads and selections")
    parser.add_argument("--build", default="43k,300k", help="mesh sizes for deformer builds (2M takes minutes)")
    parser.add_argument("--attacks", action="store_true", help="also time issue 33's cheap-to-send requests")
    parser.add_argument("--cancel", action="store_true", help="also time job.cancel of walks")
    parser.add_argument("--cancel-size", default="43k", help="mesh size of the cancelled walks")
    opts = parser.parse_args()
    workspace = Path(tempfile.mkdtemp(prefix="rigless-bench-"))
    engine = EngineProcess(workspace).start()
    rows, attack_table, cancel_table = [], [], []
    try:
        if opts.attacks:
            attack_table = attack_rows(engine, workspace, opts.runs)
        if opts.cancel:
            cancel_table = cancel_rows(engine, opts.cancel_size, opts.runs)
        for name, label, setup, work in cases([s for s in opts.sizes.split(",") if s],
                                              [b for b in opts.build.split(",") if b]):
            seconds, pings = [], []
            for _ in range(opts.runs):
                with engine.client(timeout=1800) as c:
                    setup(c)
                took, latencies = measured(engine, work)
                seconds.append(took)
                pings += latencies
            p = np.array(pings) * 1e3
            rows.append((name, f"{label} ({SIDES[label] ** 2:,} v)", f"{np.median(seconds):.2f}", str(len(p)),
                         f"{np.percentile(p, 50):.1f}", f"{np.percentile(p, 99):.1f}", f"{p.max():.1f}"))
            print(" | ".join(rows[-1]), file=sys.stderr, flush=True)
    finally:
        engine.stop()
    if rows:
        table(f"Ping latency while a slow request runs (median of {opts.runs} runs; pings pooled)",
              ("request", "mesh", "seconds", "pings", "ping p50 ms", "ping p99 ms", "ping max ms"), rows)
    if attack_table:
        table(f"Another client's mesh.list behind a cheap-to-send request (median of {opts.runs} runs)",
              ("request", "MiB", "reply", "its ms", "other's wait ms", "other's max ms"), attack_table)
    if cancel_table:
        table(f"job.cancel of a refined walk on {opts.cancel_size} vertices, by when it is cancelled "
              f"(median and max of {opts.runs} runs)",
              ("cancelled after", "final state", "to cancelled, median ms", "max ms"), cancel_table)


if __name__ == "__main__":
    main()
