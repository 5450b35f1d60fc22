"""Pose edits against a durable engine: journal record size, edits per second and restart time as
the pose library grows (a pose edit journals only the change).

An engine with ``--state`` gets a 400-vertex grid with one handle, then ``--poses`` poses of one
step each (pose.create + pose.step, each fsynced); the table gives, at each library size, the
journal bytes one edit adds, pose.step requests per second (median of ``--runs`` batches of 50),
and the time from starting the engine after ``kill -9`` until it answers ``ping`` with the whole
library replayed. Issue #15 measured 24 KB -> 123 KB records, 240 -> 30 edits/s and 0.7 -> 8 s
restarts at 685 poses before this change.

Usage: .venv/bin/python bench/journal.py [--poses 685] [--runs 3]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from tests.helpers import EngineProcess, grid  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=685)
    parser.add_argument("--runs", type=int, default=3)
    opts = parser.parse_args()
    workspace = Path(tempfile.mkdtemp(prefix="rigless-bench-"))
    engine = EngineProcess(workspace, state=workspace / "state").start()
    journal = workspace / "state" / "journal"
    rows, made = [], 0
    checkpoints = sorted({10, 100, opts.poses} | ({300} if opts.poses > 300 else set()))
    with engine.client() as c:
        V, F = grid(20)
        c.upload("m", V, F)
        c.set_handle("m", "h", np.flatnonzero(V[:, 0] < 0.2))
        for target in checkpoints:
            while made < target:
                c.pose_create("m", f"p{made}")
                c.pose_step("m", f"p{made}", ["h"], translate=[0, 0, 0.001 * made])
                made += 1
            rates, sizes = [], []
            for _ in range(opts.runs):
                start = time.perf_counter()
                for k in range(50):
                    size = journal.stat().st_size
                    c.pose_step("m", "p0", ["h"], rotate={"axis": [0, 0, 1], "angle": 1})
                    grown = journal.stat().st_size - size
                    if grown > 0:  # a snapshot empties the journal now and then
                        sizes.append(grown)
                rates.append(50 / (time.perf_counter() - start))
                for _ in range(50):
                    c.pose_undo("m", "p0")
            rows.append([target, int(np.median(sizes)), float(np.median(rates))])
    for row in rows[-1:]:
        engine.kill()
        start = time.perf_counter()
        engine.start(timeout=300)
        row.append(time.perf_counter() - start)
        with engine.client() as c:
            assert len(c.poses("m")) == opts.poses
    engine.stop()
    print(f"\nPose edits on a durable engine (median of {opts.runs} x 50 edits)\n")
    print("| poses | bytes journaled per pose.step | pose.step per s | restart after kill -9, s |")
    print("|---|---|---|---|")
    for row in rows:
        print(f"| {row[0]} | {row[1]} | {row[2]:.0f} | {row[3]:.2f} |" if len(row) > 3 else
              f"| {row[0]} | {row[1]} | {row[2]:.0f} | |")


if __name__ == "__main__":
    main()
