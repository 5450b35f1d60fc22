"""Review-render frame rate at 640x480 through the real pipeline (worker process, ground and
shadows, burn-in, H.264 encode), against the 3 frames/s target.

Usage: ``.venv/bin/python bench/render.py [--frames 60] [--runs 3]``. Prints a table: frames
per second after start-up (``render_job``'s ``render_fps``), start-up seconds and overall
frames per second, medians over the runs.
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

from engine.core.mesh import Mesh  # noqa: E402
from engine.render.review import render_job  # noqa: E402

MESH = ROOT.parent / "shared" / "meshes" / "elephant.obj"
TARGET_FPS = 3.0


def animation(mesh, frames):
    """``(frames, n, 3)``: the mesh swaying sideways, growing with height (a cheap bend)."""
    V = mesh.vertices
    height = (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])
    sway = np.sin(np.linspace(0, 2 * np.pi, frames))[:, None] * height[None] * 0.2 * np.ptp(V[:, 0])
    out = np.repeat(V[None], frames, axis=0)
    out[:, :, 0] += sway
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    mesh = Mesh.load(MESH)
    frames = animation(mesh, args.frames)
    rates, starts, overall = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.runs):
            start = time.perf_counter()
            stats = render_job({"faces": mesh.faces, "vertices": frames, "size": [640, 480],
                                "scene_name": "bench", "outputs": {"mp4": os.path.join(tmp, "bench.mp4")}})
            overall.append(args.frames / (time.perf_counter() - start))
            rates.append(stats["render_fps"])
            starts.append(stats["startup_seconds"])
    print(f"# render benchmark: {MESH.name} ({mesh.n_vertices} vertices), {args.frames} frames at 640x480, "
          f"median of {args.runs} runs, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}\n")
    print("| frames/s after start-up | start-up s | overall frames/s | target | x target |")
    print("|---:|---:|---:|---:|---:|")
    rate = float(np.median(rates))
    print(f"| {rate:.2f} | {np.median(starts):.2f} | {np.median(overall):.2f} | {TARGET_FPS:g} | {rate / TARGET_FPS:.1f}x |")


if __name__ == "__main__":
    main()
