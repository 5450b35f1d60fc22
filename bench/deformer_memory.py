"""Where a deformer build's memory peak comes from: resident memory by phase of ``Deformer.__init__``.

Each size runs in a fresh process: a grid mesh (validated, with its adjacency), two handles,
then ``Deformer(mesh, handles, system=...)`` while a thread samples the resident set size every
5 ms. The phases are told apart by wrapping what the deformer calls (the Laplacian, the
system, the symbolic analysis, the factorisation, the frame builder); ``deformer.py`` itself
is unchanged. With ``--phases`` a table gives, per phase, the resident size when it starts
and its peak (MiB); the summary gives per size the system used, the factor's non-zeros and
estimated size, the resident growth while factorising, the build time and its overall peak.
Target (issue #15): a peak <= 4 GB at 2M vertices.

Usage: .venv/bin/python bench/deformer_memory.py [--sizes 43k,300k,1M,2M] [--system auto] [--phases]
"""

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.helpers import GRID_SIDES as SIDES, grid  # noqa: E402


def measure(side, system):
    """One build on a ``side`` x ``side`` grid; a JSON-able dict of phase peaks (bytes)."""
    import numpy as np
    import psutil

    from engine.core.deformation import deformer as module
    from engine.core.rigging.handles import Handle
    from engine.core.geometry.mesh import Mesh

    process, samples, marks = psutil.Process(), [], []
    done = threading.Event()

    def sample():
        while not done.is_set():
            samples.append((time.perf_counter(), process.memory_info().rss))
            time.sleep(0.005)

    def mark(label):
        marks.append((label, time.perf_counter()))

    def wrapped(name, before, after):
        original = getattr(module, name)

        def call(*args, **kwargs):
            mark(before)
            value = original(*args, **kwargs)
            if after:
                mark(after)
            return value

        setattr(module, name, call)

    threading.Thread(target=sample, daemon=True).start()
    mark("mesh")
    V, F = grid(side)
    mesh = Mesh(V, F)
    mesh.component_labels
    del V, F
    wrapped("build_laplacian", "laplacian", None)
    original_build = module.systems.build

    def build(kind, *args):
        mark(f"{kind}: system")
        value = original_build(kind, *args)
        mark(f"{kind}: assemble A")
        return value

    module.systems.build = build
    analyses = []

    class Analysis(module.Analysis):
        def __init__(self, A, *args, **kwargs):
            mark("analyse")
            super().__init__(A, *args, **kwargs)
            analyses.append(self)
            mark("weights")

        def factorize(self, A):
            mark("factorise")
            value = super().factorize(A)
            mark("solve basis")
            return value

    module.Analysis = Analysis
    wrapped("FrameBuilder", "frames", "local coordinates")
    x = mesh.vertices[:, 0]
    start = time.perf_counter()
    d = module.Deformer(mesh, [Handle("left", np.flatnonzero(x < 1e-9)), Handle("right", np.flatnonzero(x > 1 - 1e-9))],
                        system=system)
    seconds = time.perf_counter() - start
    mark("end")
    time.sleep(0.05)
    done.set()
    out = {"vertices": side * side, "seconds": seconds, "peak": max(r for _, r in samples), "phases": [],
           "system": d.system, "nonzeros": analyses[-1].nonzeros, "factor_bytes": d.factor_bytes}
    for (label, t0), (_, t1) in zip(marks, marks[1:]):
        inside = [r for t, r in samples if t0 <= t <= t1] or [r for t, r in samples if t <= t1][-1:]
        out["phases"].append({"phase": label, "start": inside[0], "peak": max(inside), "seconds": t1 - t0})
    factorise = [p for p in out["phases"] if p["phase"] == "factorise"][-1]
    after = [p for p in out["phases"] if p["phase"] == "solve basis"][-1]
    out["factor_growth"] = after["start"] - factorise["start"]
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="43k,300k,1M,2M")
    parser.add_argument("--system", default="auto", choices=("auto", "least_squares", "poisson"))
    parser.add_argument("--phases", action="store_true", help="also print the resident size by phase")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    opts = parser.parse_args()
    if opts.one:
        print(json.dumps(measure(opts.one, opts.system)))
        return
    mib = 2 ** 20
    results = []
    if opts.phases:
        print("| mesh | phase | seconds | RSS at start MiB | peak MiB |\n|---|---|---|---|---|")
    for label in opts.sizes.split(","):
        run = subprocess.run([sys.executable, __file__, "--one", str(SIDES[label]), "--system", opts.system],
                             capture_output=True, text=True, check=True, cwd=ROOT)
        results.append((label, json.loads(run.stdout.splitlines()[-1])))
        if opts.phases:
            label, result = results[-1]
            for phase in result["phases"]:
                print(f"| {label} | {phase['phase']} | {phase['seconds']:.1f} | {phase['start'] / mib:.0f} "
                      f"| {phase['peak'] / mib:.0f} |", flush=True)
    print("\n| mesh | vertices | system | factor non-zeros | estimated factor GB | RSS growth factorising GB "
          "| build s | peak GB (GiB) |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for label, r in results:
        print(f"| {label} | {r['vertices']:,} | {r['system']} | {r['nonzeros'] / 1e6:.0f} M "
              f"| {r['factor_bytes'] / 1e9:.2f} | {r['factor_growth'] / 1e9:.2f} | {r['seconds']:.1f} "
              f"| **{r['peak'] / 1e9:.2f}** ({r['peak'] / 2 ** 30:.2f}) |", flush=True)


if __name__ == "__main__":
    main()
