"""Where a deformer build's memory peak comes from: resident memory by phase of ``Deformer.__init__``.

Each size runs in a fresh process: a grid mesh (validated, with its adjacency), two handles,
then ``Deformer(mesh, handles)`` while a thread samples the resident set size every 5 ms. The
phases are told apart by wrapping the functions the deformer calls (the Laplacian, the
factorisation, the frame builder); ``deformer.py`` itself is unchanged. The table gives, per
phase, the resident size when it starts and its peak (MiB), the CHOLMOD factor's non-zeros,
and the build's overall peak. Target (issue #15): <= 4 GiB at 2M vertices.

Usage: .venv/bin/python bench/deformer_memory.py [--sizes 43k,300k,1M,2M]
"""

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIDES = {"43k": 208, "300k": 548, "1M": 1000, "2M": 1414}
PHASES = ("mesh", "laplacian", "assemble A", "factorise", "solve basis", "frames", "local coordinates")


def measure(side):
    """One build on a ``side`` x ``side`` grid; a JSON-able dict of phase peaks (bytes)."""
    import numpy as np
    import psutil

    sys.path.insert(0, str(ROOT))
    from engine.core import deformer as module
    from engine.core.handles import Handle
    from engine.core.mesh import Mesh
    from tests.helpers import grid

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
    wrapped("build_laplacian", "laplacian", "assemble A")
    factors = []
    original_factorize = module.factorize

    def factorize(A, solver=None):
        mark("factorise")
        factor = original_factorize(A, solver)
        factors.append(factor)
        mark("solve basis")
        return factor

    module.factorize = factorize
    wrapped("FrameBuilder", "frames", "local coordinates")
    x = mesh.vertices[:, 0]
    start = time.perf_counter()
    module.Deformer(mesh, [Handle("left", np.flatnonzero(x < 1e-9)), Handle("right", np.flatnonzero(x > 1 - 1e-9))])
    seconds = time.perf_counter() - start
    mark("end")
    time.sleep(0.05)
    done.set()
    out = {"vertices": side * side, "seconds": seconds, "peak": max(r for _, r in samples), "phases": []}
    for (label, t0), (_, t1) in zip(marks, marks[1:]):
        inside = [r for t, r in samples if t0 <= t <= t1] or [process.memory_info().rss]
        out["phases"].append({"phase": label, "start": inside[0], "peak": max(inside), "seconds": t1 - t0})
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="43k,300k,1M,2M")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    opts = parser.parse_args()
    if opts.one:
        print(json.dumps(measure(opts.one)))
        return
    mib = 2 ** 20
    print("| mesh | phase | seconds | RSS at start MiB | peak MiB |")
    print("|---|---|---|---|---|")
    for label in opts.sizes.split(","):
        run = subprocess.run([sys.executable, __file__, "--one", str(SIDES[label])], capture_output=True, text=True,
                             check=True, cwd=ROOT)
        result = json.loads(run.stdout.splitlines()[-1])
        for phase in result["phases"]:
            print(f"| {label} ({result['vertices']:,} v) | {phase['phase']} | {phase['seconds']:.1f} | "
                  f"{phase['start'] / mib:.0f} | {phase['peak'] / mib:.0f} |", flush=True)
        print(f"| {label} ({result['vertices']:,} v) | **whole build** | {result['seconds']:.1f} | | "
              f"**{result['peak'] / mib:.0f}** |", flush=True)


if __name__ == "__main__":
    main()
