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

from engine import Constraint, Deformer, DragSearch, Handle, Mesh, PoseLibrary, biped, rig_humanoid, walk
from engine.core.deformation import quality
from engine.core.geometry.shapes import tube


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


def _with_a_touching_shell(mesh):
    """``mesh`` with a copy of its first face lifted off it by a thousandth of its size: a
    second shell that touches the first, so the deformer glues them."""
    lifted = mesh.vertices[mesh.faces[0]] + 1e-3 * np.ptp(mesh.vertices, axis=0).max() * np.array([0.0, 0.0, 1.0])
    faces = np.vstack([mesh.faces, mesh.n_vertices + np.arange(3)[None]])
    return Mesh(np.vstack([mesh.vertices, lifted]), faces)


def main():
    start = time.perf_counter()
    if sys.argv[1:] == ["--search"]:
        search_kernels()
        return
    child = subprocess.Popen([sys.executable, __file__, "--search"])
    try:
        mesh = biped().mesh
        rig = rig_humanoid(mesh)
        deformer = Deformer(mesh, rig.handles)
        library = rig.library(deformer.centers)
        P = deformer.deform(library.blend({"left_knee_flexion": 0.5}), refine=2, volume=True)
        quality.report(mesh.vertices, mesh.faces, P)
        deformer.deform(library.blend({"left_knee_flexion": 0.5}))   # the paper's frames, refine 0
        Deformer(_with_a_touching_shell(mesh), rig.handles)            # the glue between shells
    except BaseException:
        child.kill()
        raise
    if child.wait() != 0:
        raise SystemExit("warm: compiling the search's kernels failed")
    walk(deformer, steps=2, refine=2, volume=True, library=library, **rig.walk_options())
    print(f"warm: numba kernels compiled and cached in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
