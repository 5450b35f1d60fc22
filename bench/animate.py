"""Animation benchmark after the paper's Table 1 (right): frames per second of the full
per-frame pipeline (drag search, one warm-started pass -> eq. 4 blend -> deform) on spot.obj
(2,930 vertices; the paper used 2,138) for 8/12/20 handles x 18/24 example poses, with a
moving target on each of two feet. Also times one search update alone for 20 poses x 8 handles.

Usage: .venv/bin/python bench/animate.py [--frames 200]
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
from engine.core.rigging.handles import Handle  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402
from engine.core.poses.library import PoseLibrary  # noqa: E402
from engine.core.poses.posespace import Constraint, DragSearch  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"
PAPER_FPS = {(8, 18): 17.4, (12, 18): 15.4, (20, 18): 12.4, (8, 24): 17.2, (12, 24): 14.9, (20, 24): 11.7}


def spread_handles(mesh, count, rng):
    """``count`` disjoint sphere handles at farthest-point seeds; the two lowest are feet."""
    V = mesh.vertices
    seeds = [int(np.argmin(V[:, 1]))]
    dist = np.linalg.norm(V - V[seeds[0]], axis=1)
    for _ in range(count - 1):
        seeds.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(V - V[seeds[-1]], axis=1))
    seeds.sort(key=lambda s: V[s, 1])
    radius = 0.05 * mesh.bbox_diagonal
    owner = np.argmin(np.linalg.norm(V[:, None, :] - V[seeds][None], axis=2), axis=1)
    near = np.linalg.norm(V - V[np.array(seeds)][owner], axis=1) < radius
    names = ["foot_a", "foot_b"] + [f"h{k}" for k in range(2, count)]
    return [Handle(names[k], np.flatnonzero(near & (owner == k))) for k in range(count)]


def example_poses(centers, count, rng):
    """``count`` poses of 1-3 steps rotating/translating random handle selections."""
    lib = PoseLibrary(centers)
    names = list(centers)
    for p in range(count):
        lib.create(f"pose{p}")
        for _ in range(rng.integers(1, 4)):
            selection = list(rng.choice(names, size=rng.integers(1, 4), replace=False))
            lib.step(f"pose{p}", selection, rotate={"axis": rng.standard_normal(3), "angle": rng.uniform(-35, 35)},
                     translate=rng.uniform(-0.05, 0.05, 3))
    return lib


def run(mesh, n_handles, n_poses, frames):
    rng = np.random.default_rng(n_handles * 100 + n_poses)
    handles = spread_handles(mesh, n_handles, rng)
    d = Deformer(mesh, handles)
    lib = example_poses(d.centers, n_poses, rng)
    search = DragSearch(lib, mesh.vertices, handles)
    feet = [int(h.vertices[0]) for h in handles[:2]]
    phase = rng.uniform(0, 1, n_poses)

    def targets(f):
        weights = {p: 0.5 + 0.5 * np.sin(2 * np.pi * (f / 60 + phase[i])) for i, p in enumerate(lib.names)}
        M = lib.blend(weights)
        return [Constraint(h.name, M.get(h.name, np.eye(4))[:3] @ np.r_[mesh.vertices[v], 1], vertex=v)
                for h, v in zip(handles[:2], feet)]

    goals = [targets(f) for f in range(frames)]
    weights, order = {}, None
    search_t, blend_t, deform_t = [], [], []
    start = time.perf_counter()
    for f in range(frames):
        t0 = time.perf_counter()
        r = search.solve(goals[f], energy={"one_minus_sum": 1e-4, "last": 1e-4}, mode="step",
                         start=weights, last=weights, order=order)
        t1 = time.perf_counter()
        M = lib.blend(r.weights, r.order)
        t2 = time.perf_counter()
        d.deform(M)
        t3 = time.perf_counter()
        weights, order = r.weights, r.order
        search_t.append(t1 - t0), blend_t.append(t2 - t1), deform_t.append(t3 - t2)
    fps = frames / (time.perf_counter() - start)
    ms = lambda x: 1e3 * float(np.median(x))  # noqa: E731
    return fps, ms(search_t), ms(blend_t), ms(deform_t), r.error / mesh.bbox_diagonal


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    mesh = Mesh.load(SHARED / "spot.obj")
    print(f"# animate benchmark: spot.obj ({mesh.n_vertices} vertices), {args.frames} frames, "
          f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}\n")
    print("| handles | poses | fps | search ms | blend ms | deform ms | last error / diag | paper fps | x paper |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n_poses in (18, 24):
        for n_handles in (8, 12, 20):
            fps, s, b, dm, err = run(mesh, n_handles, n_poses, args.frames)
            paper = PAPER_FPS[(n_handles, n_poses)]
            print(f"| {n_handles} | {n_poses} | {fps:.0f} | {s:.2f} | {b:.2f} | {dm:.2f} | {err:.1e} "
                  f"| {paper} | {fps / paper:.0f}x |", flush=True)
    fps, s, *_ = run(mesh, 8, 20, args.frames)
    print(f"\none drag-search update (one pass), 20 poses x 8 handles: median {s:.2f} ms (target <= 1 ms)")


if __name__ == "__main__":
    main()
