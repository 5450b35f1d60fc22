"""How reliably a fresh render worker gets going: many short jobs, each on its own worker.

Filament on llvmpipe used to make some new renderers slow on every frame and a few never finish
their first one (the worker is then restarted, after a stall of at least 5 s). Usage:
``.venv/bin/python bench/render_starts.py [--jobs 90]``. Each job renders 3 frames of a
generated tube with its ground and a rigidity-coloured handle, sizes cycling
160x120, 320x240 and 640x480. Prints jobs, failed jobs (a stall past the job's restarts, or a
worker that died), restarted workers, slow renderers (``render_job``'s ``render_fps``, over the
2 frames after the first, under 2: a frame taking over half a second where it takes 0.03-0.15 s
with burn-in and PNG), the median ``render_fps`` and the median and worst start-up (seconds to
the first frame).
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

from engine.core.geometry.shapes import tube  # noqa: E402
from engine.errors import RenderError  # noqa: E402
from engine.render.review import render_job  # noqa: E402

SIZES = ((160, 120), (320, 240), (640, 480))
SLOW_FPS = 2.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=90)
    args = parser.parse_args()
    mesh = tube(resolution=16, split=16)
    frames = np.stack([mesh.vertices * (1 + 0.05 * k) for k in range(3)])
    failed, restarts, slow, starts, rates = 0, 0, 0, [], []
    handle = {"vertices": np.arange(50), "weights": np.linspace(1.0, 0.0, 50)}
    began = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for j in range(args.jobs):
            try:
                result = render_job({"faces": mesh.faces, "vertices": frames, "size": SIZES[j % len(SIZES)],
                                     "up": "z", "handles": [handle],
                                     "outputs": {"png_sequence": os.path.join(tmp, str(j))}})
            except RenderError as exc:
                failed += 1
                print(f"job {j} failed: {exc.code}: {exc}", file=sys.stderr)
                continue
            restarts += result["restarts"]
            slow += result["render_fps"] < SLOW_FPS
            rates.append(result["render_fps"])
            starts.append(result["startup_seconds"])
    print(f"# render worker starts: tube ({mesh.n_vertices} vertices), 3 frames a job, sizes cycling "
          f"{', '.join(f'{w}x{h}' for w, h in SIZES)}, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}, "
          f"{time.perf_counter() - began:.0f} s\n")
    print("| jobs | failed | restarted workers | slow renderers | frames/s, median | start-up s, median | "
          "start-up s, worst |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {args.jobs} | {failed} | {restarts} | {slow} | {np.median(rates):.1f} | {np.median(starts):.2f} | "
          f"{max(starts):.2f} |")


if __name__ == "__main__":
    main()
