"""The Poisson fallback against least squares (issue 15): what the lower-fill system costs in quality.

For each quality scene (:mod:`bench.quality_scenes`) and both ``refine=0`` carriers, the
deformer is built with ``system="least_squares"`` and ``system="poisson"``; the table gives
each one's strain and ARAP energy (:func:`engine.core.deformation.quality.report`), the worst handle
vertex's distance from its target, and the RMS and largest distance between the two results,
all lengths relative to the bounding-box diagonal, plus the RMS displacement from rest of
the least-squares result for scale.

Usage: .venv/bin/python bench/systems.py [--scenes smpl_arm,armadillo,tube90] [--tube-vertices 40000]
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.quality_scenes import scene  # noqa: E402
from engine.core.deformation import quality  # noqa: E402
from engine.core.deformation.deformer import Deformer  # noqa: E402


def handle_error(sc, P):
    """Largest distance of a handle vertex from its target, mesh units."""
    ids, targets = sc.targets()
    return float(np.linalg.norm(P[ids] - targets, axis=1).max())


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="smpl_arm,armadillo,tube90")
    parser.add_argument("--tube-vertices", type=int, default=40_000)
    opts = parser.parse_args()
    print("| scene | vertices | carrier | system | factor MB | strain mean | strain max | ARAP / area "
          "| handle error | RMS from rest | RMS to least squares | max to least squares |")
    print("|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in opts.scenes.split(","):
        sc = scene(name, opts.tube_vertices)
        V, F, diagonal = sc.mesh.vertices, sc.mesh.faces, sc.mesh.bbox_diagonal
        for carrier in ("smooth", "blend"):
            results = {}
            for system in ("least_squares", "poisson"):
                d = Deformer(sc.mesh, sc.handles, carrier=carrier, system=system)
                P = results[system] = d.deform(sc.transforms)
                m = quality.report(V, F, P)
                gap = np.linalg.norm(P - results["least_squares"], axis=1) / diagonal
                rest = np.sqrt(np.mean(np.sum((results["least_squares"] - V) ** 2, axis=1))) / diagonal
                print(f"| {name} | {sc.mesh.n_vertices:,} | {carrier} | {system} | {d.factor_bytes / 1e6:.0f} "
                      f"| {m['strain_mean']:.4f} | {m['strain_max']:.3f} | {m['arap_per_area']:.2e} "
                      f"| {handle_error(sc, P) / diagonal:.1e} | {rest:.4f} | {np.sqrt(np.mean(gap ** 2)):.4f} "
                      f"| {gap.max():.4f} |", flush=True)


if __name__ == "__main__":
    main()
