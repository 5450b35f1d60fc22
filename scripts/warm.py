"""Compile the engine's numba kernels once, at set-up: a small workload that reaches them
fills their on-disk caches (``cache=True``), so the first walk, demo or test run does not
spend half a minute compiling. Safe to re-run; it only reads generated meshes.

Two processes share the work, one per core: a child compiles the pose-space search's kernels
on a small tube while this process compiles the deformer's on the biped; then a walk in pose
mode runs on the caches and compiles whatever neither reached."""

import subprocess
import sys
import time

import numpy as np

from engine import Constraint, DragSearch, Handle, PoseLibrary, walk
from engine.core.deformation import quality
from engine.core.geometry.shapes import tube
from engine.server.warmup import workload


def search_kernels():
    """The drag search on a tube bent at its middle by one example pose."""
    mesh = tube(resolution=8, split=8)
    z = mesh.vertices[:, 2]
    handles = [Handle("base", np.flatnonzero(z < -0.4)), Handle("tip", np.flatnonzero(z > 0.4))]
    library = PoseLibrary({h.name: mesh.vertices[h.vertices].mean(axis=0) for h in handles})
    library.create("bend")
    library.step("bend", ["tip"], rotate={"axis": (1, 0, 0), "angle": 60, "center": (0, 0, 0)})
    v = int(handles[1].vertices[0])
    DragSearch(library, mesh.vertices, handles).solve(
        [Constraint("tip", mesh.vertices[v] + (0.0, 0.1, 0.0), vertex=v)], mode="converge")


def main():
    start = time.perf_counter()
    if sys.argv[1:] == ["--search"]:
        search_kernels()
        return
    child = subprocess.Popen([sys.executable, __file__, "--search"])
    try:
        deformer, rig, library = workload()   # what an engine loads as it starts (engine.server.warmup)
        quality.report(deformer.mesh.vertices, deformer.mesh.faces,
                       deformer.deform(library.blend({"left_knee_flexion": 0.5}), refine=2))
    except BaseException:
        child.kill()
        raise
    if child.wait() != 0:
        raise SystemExit("warm: compiling the search's kernels failed")
    walk(deformer, steps=2, refine=2, volume=True, library=library, **rig.walk_options())
    print(f"warm: numba kernels compiled and cached in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
