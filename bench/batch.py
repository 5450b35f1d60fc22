"""Batch throughput on Dask: the same grid of walks on a LocalCluster of 1 and of 2 workers.

Each task walks the generated biped (5,472 vertices; feet + pelvis handles, direct mode) and
writes USD and PC2. Workers are warmed by one untimed run first (imports, character
generation); every timed run writes to a fresh directory so nothing is resumed. Prints a
markdown table of tasks/minute (median over ``--runs``), the scaling ratio, the median task
time and how busy the workers were (task seconds over workers x wall seconds).

Usage: .venv/bin/python bench/batch.py [--runs 3] [--steps 4] [--fps 24] [--max-workers 2]
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import batch  # noqa: E402

GRID = {"step_length": [0.3, 0.35, 0.4, 0.45], "slope_deg": [0, 10], "cadence": [1.6, 2.0]}


def job_file(directory, steps, fps):
    spec = {"rigless_batch": 1, "out": "out", "outputs": ["usda", "pc2"], "walk": {"steps": steps, "fps": fps},
            "variations": GRID, "scenes": [{"scene": "builtin:biped"}]}
    path = Path(directory) / "bench.json"
    path.write_text(json.dumps(spec))
    return path


def timed_runs(path, counts, runs):
    """Per worker count: wall seconds and summed task seconds of each timed run.

    The clusters run side by side and the runs alternate between them, so a change in the
    machine's load (it may be shared) hits every worker count alike.
    """
    job = batch.load_job(path)
    walls, busy = {n: [] for n in counts}, {n: [] for n in counts}
    with ExitStack() as stack:
        clients = {n: stack.enter_context(batch.cluster(workers=n)) for n in counts}
        for n, client in clients.items():
            client.wait_for_workers(n)
            batch.run_batch(job, out=path.parent / f"warm-{n}", client=client)
        for k in range(runs):
            for n, client in clients.items():
                start = time.perf_counter()
                report = batch.run_batch(job, out=path.parent / f"run-{n}-{k}", client=client)
                walls[n].append(time.perf_counter() - start)
                if report.counts["done"] != len(report.records):
                    raise SystemExit(f"bench batch failed: {report.counts}")
                busy[n].append(sum(r["seconds"]["total"] for r in report.records))
    return walls, busy, report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--fps", type=float, default=24.0)
    parser.add_argument("--max-workers", type=int, default=2)
    opts = parser.parse_args()
    counts = list(range(1, opts.max_workers + 1))
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        walls, busy, report = timed_runs(job_file(tmp, opts.steps, opts.fps), counts, opts.runs)
    tasks = len(report.records)
    frames = sorted({r["frames"] for r in report.records})
    print(f"batch throughput: {tasks} tasks (biped 5,472 vertices; {opts.steps} steps at {opts.fps:g} fps = "
          f"{frames[0]}-{frames[-1]} frames; USD + PC2 each); median of {opts.runs} alternating runs; "
          f"{os.cpu_count()} cores, load average {load:.2f} at start\n")
    print("| workers | median wall (s) | tasks/minute | scaling vs 1 worker | median task (s) | worker busy |")
    print("|---:|---:|---:|---:|---:|---:|")
    base = tasks / statistics.median(walls[1])
    for n in counts:
        wall, task = statistics.median(walls[n]), statistics.median(busy[n]) / tasks
        print(f"| {n} | {wall:.2f} | {60 * tasks / wall:.0f} | {tasks / wall / base:.2f}x | {task:.3f} | "
              f"{task * tasks / (n * wall):.0%} |")


if __name__ == "__main__":
    main()
