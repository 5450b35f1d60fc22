"""Deformer benchmark: precompute and per-frame cost against a bare solve, a naive two-solve
version and Open3D's ARAP, on the shared meshes. Prints a markdown table.

Usage: .venv/bin/python bench/deform.py [--frames 20] [--arap-runs 3] [--meshes a.obj,b.ply]
"""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.core.deformation.deformer import Deformer  # noqa: E402
from engine.core.deformation.frames import to_global  # noqa: E402
from engine.core.rigging.handles import Handle  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402
from engine.core.poses.transforms import Transform  # noqa: E402

MESHES = ["decimated-knight.off", "spot.obj", "armadillo-odedstein-14k.obj", "armadillo.obj",
          "igea-triangles.ply"]
SHARED = ROOT.parent / "shared" / "meshes"


def edit_handles(mesh):
    """Four handles: spheres of radius 8% of the diagonal around the extremes of y and x."""
    V = mesh.vertices
    r = 0.08 * mesh.bbox_diagonal
    seeds = {"bottom": np.argmin(V[:, 1]), "top": np.argmax(V[:, 1]),
             "left": np.argmin(V[:, 0]), "right": np.argmax(V[:, 0])}
    handles, used = [], np.zeros(len(V), bool)
    for name, seed in seeds.items():
        ids = np.flatnonzero((np.linalg.norm(V - V[seed], axis=1) < r) & ~used)
        used[ids] = True
        handles.append(Handle(name, ids))
    return handles


def edit(deformer, frame):
    """A real edit: top and left handles rotate and move over the frames; the rest stay."""
    s = np.sin(frame / 5.0)
    d = deformer.mesh.bbox_diagonal
    return {"top": Transform((1, 0, 0), 40 * s, deformer.centers["top"], (0, 0.05 * d * s, 0)).matrix(),
            "left": Transform((0, 0, 1), -30 * s, deformer.centers["left"], (0.03 * d * s, 0, 0)).matrix()}


def naive_two_solve(deformer, transforms):
    """The textbook version: assemble the constraint RHS, solve for the smooth mesh, solve again."""
    V, n = deformer.mesh.vertices, deformer.mesh.n_vertices
    rhs = np.zeros((n, 3))
    for h in deformer.handles:
        M = transforms.get(h.name, np.eye(4))
        rhs[h.vertices] += (h.weights ** 2)[:, None] * (V[h.vertices] @ M[:3, :3].T + M[:3, 3])
    smooth = deformer._factor.solve(rhs)
    delta = to_global(deformer._local, deformer._frames.frames(smooth))
    return deformer._factor.solve(deformer._system.detail(delta) + rhs)


def median_ms(fn, runs):
    return interleaved_ms([fn], runs)[0]


def interleaved_ms(fns, runs):
    """Median ms of each of ``fns`` (called with the run index), timed in turn within each run
    so a noisy machine slows all of them alike and their ratios stay meaningful."""
    times = np.empty((runs, len(fns)))
    for k in range(runs):
        for j, fn in enumerate(fns):
            start = time.perf_counter()
            fn(k)
            times[k, j] = time.perf_counter() - start
    return 1e3 * np.median(times, axis=0)


def arap_ms(mesh, deformer, frames, runs):
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                   o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))
    ids = np.concatenate([h.vertices for h in deformer.handles])
    V = mesh.vertices

    def one(k):
        transforms = edit(deformer, k + 1)
        targets = np.concatenate([V[h.vertices] @ transforms.get(h.name, np.eye(4))[:3, :3].T
                                  + transforms.get(h.name, np.eye(4))[:3, 3] for h in deformer.handles])
        o3.deform_as_rigid_as_possible(o3d.utility.IntVector(ids.astype(np.int32)),
                                       o3d.utility.Vector3dVector(targets), max_iter=10)

    return median_ms(one, runs)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--arap-runs", type=int, default=3)
    parser.add_argument("--meshes", default=",".join(MESHES))
    args = parser.parse_args()
    print(f"# deform benchmark, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}, "
          f"median of {args.frames} frames, per-frame, bare and naive timed in turn (ARAP: {args.arap_runs} runs)\n")
    print("| mesh | vertices | backend | precompute s | per frame ms | bare 3-col solve ms | frame / bare "
          "| naive two-solve ms | Open3D ARAP (10 it) ms | ARAP / ours |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for name in args.meshes.split(","):
        mesh = Mesh.load(SHARED / name)
        handles = edit_handles(mesh)
        precompute = min(Deformer(mesh, handles).precompute_seconds for _ in range(3))
        d = Deformer(mesh, handles)
        d.deform(edit(d, 0))  # warm up
        B = np.random.default_rng(0).standard_normal((mesh.n_vertices, 3))
        edits = [edit(d, k) for k in range(args.frames)]
        frame, bare, naive = interleaved_ms([lambda k: d.deform(edits[k]), lambda k: d._factor.solve(B),
                                             lambda k: naive_two_solve(d, edits[k])], args.frames)
        arap = arap_ms(mesh, d, args.frames, args.arap_runs)
        print(f"| {name} | {mesh.n_vertices} | {d.backend} | {precompute:.3f} | {frame:.1f} | {bare:.1f} "
              f"| {frame / bare:.2f} | {naive:.1f} | {arap:.0f} | {arap / frame:.0f}x |", flush=True)


if __name__ == "__main__":
    main()
