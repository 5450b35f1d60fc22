"""Export benchmark (issue 17): file size and write time of every format for 30/60/120/240 frames of
spot.obj (2,930 vertices, with its UVs; or another shared mesh), and how the size grows with the
frame count.

``ratio`` is ``(bytes / bytes at the fewest frames) / (frames / fewest frames)``: 1.00 means
the size grows linearly. ``glb, one node`` is the glTF layout before issue 17 (every frame a
morph target of one mesh, an N x N weights animation), written with ``targets_per_node=N``.

Usage: .venv/bin/python bench/export.py [--frames 30 60 120 240] [--mesh spot.obj]
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.core.export import export  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"
FORMATS = {"obj sequence": (".obj", {}), "ply sequence": (".ply", {}), "pc2": (".pc2", {}),
           "usda": (".usda", {}), "usdc": (".usdc", {}), "glb": (".glb", {}), "gltf": (".gltf", {}),
           "glb, loop": (".glb", {"loop": True}), "glb, one node": (".glb", {"one_node": True})}


def frames_of(V, count):
    """``(count,n,3)`` frames: ``V`` swaying and breathing, one cycle over the clip."""
    phase = 2 * np.pi * np.arange(count)[:, None, None] / count
    return V * (1 + 0.05 * np.sin(phase + 4 * V[:, 1:2])) + 0.1 * np.sin(phase) * np.array([1.0, 0.0, 0.0])


def measure(mesh, frames, ext, options, folder):
    """``(bytes, write ms)`` of one export into the empty ``folder``."""
    if options.pop("one_node", False):
        options["targets_per_node"] = len(frames)
    start = time.perf_counter()
    written = export(folder / f"walk{ext}", mesh.faces, frames, 24.0, uv=mesh.uv, name=mesh.name, **options)
    seconds = time.perf_counter() - start
    return sum(p.stat().st_size for p in written), 1e3 * seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[30, 60, 120, 240])
    parser.add_argument("--mesh", default="spot.obj", help="a file in the shared meshes")
    args = parser.parse_args()
    mesh = Mesh.load(SHARED / args.mesh)
    print(f"# export benchmark: {args.mesh} ({mesh.n_vertices} vertices, {len(mesh.faces)} faces"
          f"{', UVs' if mesh.uv is not None else ''}), "
          f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}\n")
    print("| format | " + " | ".join(f"{n} frames: bytes | ms" for n in args.frames)
          + " | " + " | ".join(f"ratio {n}" for n in args.frames[1:]) + " |")
    print("|---|" + "---:|---:|" * len(args.frames) + "---:|" * (len(args.frames) - 1))
    clips = {n: frames_of(mesh.vertices, n) for n in args.frames}
    for label, (ext, options) in FORMATS.items():
        results = []
        for n in args.frames:
            with tempfile.TemporaryDirectory() as folder:
                results.append(measure(mesh, clips[n], ext, dict(options), Path(folder)))
        first = results[0][0] / args.frames[0]
        cells = " | ".join(f"{size:,} | {ms:.0f}" for size, ms in results)
        ratios = " | ".join(f"{size / n / first:.2f}" for (size, _), n in zip(results[1:], args.frames[1:]))
        print(f"| {label} | {cells} | {ratios} |", flush=True)


if __name__ == "__main__":
    main()
