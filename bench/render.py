"""Review-render frame rate at 640x480 through the real pipeline (worker process, ground and
shadows, burn-in, H.264 encode): plain, and with handles coloured by rigidity.

Usage: ``.venv/bin/python bench/render.py [--frames 60] [--runs 3]``. Prints a table per
variant: frames per second after start-up (``render_job``'s ``render_fps``), start-up seconds
and overall frames per second, medians over the runs, and the coloured/plain ratio of the
same run. Targets: plain >= 3 frames/s; rigidity-coloured >= 5 frames/s and within 1.5x of plain.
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

from engine.core.geometry.mesh import Mesh  # noqa: E402
from engine.render.review import render_job  # noqa: E402

MESH = ROOT.parent / "shared" / "meshes" / "elephant.obj"
TARGET_FPS = {"plain": 3.0, "rigidity-coloured": 5.0}
#: Handles for the coloured variant: bands of the elephant by height, rigidity falling off
#: from 1 at each band's centre to 0 at its edges.
BANDS = 4


def animation(mesh, frames):
    """``(frames, n, 3)``: the mesh swaying sideways, growing with height (a cheap bend)."""
    V = mesh.vertices
    height = (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])
    sway = np.sin(np.linspace(0, 2 * np.pi, frames))[:, None] * height[None] * 0.2 * np.ptp(V[:, 0])
    out = np.repeat(V[None], frames, axis=0)
    out[:, :, 0] += sway
    return out


def rigidity_handles(mesh):
    """``BANDS`` handles across the mesh's height, each with graded rigidity (many colour levels)."""
    V = mesh.vertices
    h = (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])
    out = []
    for k in range(BANDS):
        centre = (k + 0.5) / BANDS
        ids = np.flatnonzero(np.abs(h - centre) < 0.5 / BANDS)
        out.append({"vertices": ids, "weights": 1.0 - np.abs(h[ids] - centre) * 2 * BANDS})
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    mesh = Mesh.load(MESH)
    frames = animation(mesh, args.frames)
    variants = {"plain": {}, "rigidity-coloured": {"handles": rigidity_handles(mesh)}}
    stats = {name: {"rate": [], "start": [], "overall": []} for name in variants}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.runs):
            for name, extra in variants.items():  # interleaved, so load changes hit both alike
                start = time.perf_counter()
                r = render_job({"faces": mesh.faces, "vertices": frames, "size": [640, 480], "scene_name": "bench",
                                "outputs": {"mp4": os.path.join(tmp, "bench.mp4")}, **extra})
                stats[name]["overall"].append(args.frames / (time.perf_counter() - start))
                stats[name]["rate"].append(r["render_fps"])
                stats[name]["start"].append(r["startup_seconds"])
    print(f"# render benchmark: {MESH.name} ({mesh.n_vertices} vertices), {args.frames} frames at 640x480, "
          f"median of {args.runs} runs, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}\n")
    print("| variant | frames/s after start-up | start-up s | overall frames/s | target | x target | plain / variant |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    plain = float(np.median(stats["plain"]["rate"]))
    for name, s in stats.items():
        rate = float(np.median(s["rate"]))
        print(f"| {name} | {rate:.2f} | {np.median(s['start']):.2f} | {np.median(s['overall']):.2f} | "
              f"{TARGET_FPS[name]:g} | {rate / TARGET_FPS[name]:.1f}x | {plain / rate:.2f} |")


if __name__ == "__main__":
    main()
