"""Compile the engine's numba kernels once, at set-up: a small workload that reaches them
fills their on-disk caches (``cache=True``), so the first walk, demo or test run does not
spend half a minute compiling. Safe to re-run; it only reads the generated biped."""

import time

from engine import Constraint, Deformer, DragSearch, biped, rig_humanoid, walk
from engine.core import quality


def main():
    start = time.perf_counter()
    character = biped()
    mesh = character.mesh
    rig = rig_humanoid(mesh)
    deformer = Deformer(mesh, rig.handles)
    library = rig.library(deformer.centers)
    clip = walk(deformer, steps=2, refine=2, volume=True, library=library, **rig.walk_options())
    quality.report(mesh.vertices, mesh.faces, clip.vertices[-1])
    deformer.deform(library.blend({"left_knee_flexion": 0.5}))   # the paper's frames, refine 0
    foot = next(h for h in rig.handles if h.name == "left_foot")
    v = int(foot.vertices[0])
    DragSearch(library, mesh.vertices, rig.handles).solve(      # the greedy order's costs
        [Constraint("left_foot", mesh.vertices[v] + (0.0, 0.05, 0.05), vertex=v)], mode="converge")
    print(f"warm: numba kernels compiled and cached in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
