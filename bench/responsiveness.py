"""Ping latency while slow requests run: uploads (mesh validation), first deforms (deformer
builds), large selections and scene loads, each from a second client process.

One process pings the engine every 2 ms (DEALER, one request in flight) while another runs the
slow request; the table gives the slow request's time and the ping latencies seen meanwhile
(p50 / p99 / max over all pings of all runs; median duration over ``--runs``). Targets
(issue #15): ping p99 <= 10 ms and no ping over 100 ms, the 2M-vertex upload included.

Usage: .venv/bin/python bench/responsiveness.py [--runs 3] [--sizes 43k,300k,2M] [--build 43k,300k]
"""

import argparse
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from clients.python.client import Client  # noqa: E402
from tests.helpers import GRID_SIDES as SIDES, EngineProcess, grid  # noqa: E402

#: Grid side for each size label (side * side vertices).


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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--sizes", default="43k,300k,2M", help="mesh sizes for uploads and selections")
    parser.add_argument("--build", default="43k,300k", help="mesh sizes for deformer builds (2M takes minutes)")
    opts = parser.parse_args()
    workspace = Path(tempfile.mkdtemp(prefix="rigless-bench-"))
    engine = EngineProcess(workspace).start()
    rows = []
    try:
        for name, label, setup, work in cases(opts.sizes.split(","), [b for b in opts.build.split(",") if b]):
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
    print(f"\nPing latency while a slow request runs (median of {opts.runs} runs; pings pooled)\n")
    print("| request | mesh | seconds | pings | ping p50 ms | ping p99 ms | ping max ms |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
