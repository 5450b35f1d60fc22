"""Load time of the review page (``rigless review``) with a 58-frame, 7k-vertex job, in headless Chromium.

An engine gets a grid of 84 x 84 = 7 056 vertices with two handles and a 58-frame ``animate``
job (one edge lifted and turned); ``rigless review`` serves it and Chromium (Debian's, driven
by playwright-core through ``tests/clients/review_drive.mjs``, a new browser each run) opens
the page. A load is the time from navigation to the clip drawn in viewer A (the version list
fetched, the job's glTF fetched, parsed by three.js's GLTFLoader and its first frame
rendered), read off the page's own clock (``performance.now()`` counts from navigation). The
first load has the review server ask the engine's ``export`` for the glTF; the next ``--runs``
find the file in the review folder, each in a new browser (empty caches) and then once more
reloaded in it (three.js from the HTTP cache, its compiled code cached by V8). Target (issue
31): a load at most 1 s, median of the runs. The machine's load average is printed too: the
browser's main thread (three.js's 2 MB of modules, WebGL on the CPU) is what takes the time.

Usage: .venv/bin/python bench/review.py [--runs 7] [--frames 58] [--side 84]
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from tests.helpers import EngineProcess, grid  # noqa: E402

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
NPM = ROOT / "out" / "review"  # scripts/setup.sh installs three and playwright-core there


def job(client, side, frames):
    """A ``frames``-frame animate job on a ``side`` x ``side`` grid; its id."""
    V, F = grid(side)
    client.upload("sheet", V, F)
    client.set_handle("sheet", "left", np.flatnonzero(V[:, 0] < 1e-9))
    client.set_handle("sheet", "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
    maps = []
    for t in np.linspace(0, 1, frames):
        a = np.radians(60 * t)
        M = np.eye(4)
        M[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
        M[:3, 3] = (0, 0, 0.4 * t)
        maps.append({"right": M})
    j = client.call("animate", mesh="sheet", frames=maps, refine=0)["job"]
    assert client.wait(j)["state"] == "done"
    return j


def load(url, folder):
    """Milliseconds from navigation to viewer A's first frame of the clip."""
    ready = [{"wait": "article[data-slot=A][data-state=ready]"}, {"eval": "window.rigless.timings"}]
    steps = [{"goto": url}, *ready, {"reload": True}, *ready]
    file = folder / "steps.json"
    file.write_text(json.dumps(steps))
    done = subprocess.run(["node", ROOT / "tests/clients/review_drive.mjs", NPM, CHROMIUM, file],
                          capture_output=True, text=True, timeout=300)
    (line,) = [x for x in done.stdout.splitlines() if x.startswith("DRIVEN ")]
    out = json.loads(line[len("DRIVEN "):])
    assert "error" not in out["results"][-1] and not out["offMachine"], out
    first, reload = out["results"][2]["value"], out["results"][-1]["value"]
    for stages in (first, reload):
        print("  stages (ms since navigation):", {k: round(v) for k, v in stages.items()}, file=sys.stderr)
    return first["A drawn"], reload["A drawn"]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=7)
    p.add_argument("--frames", type=int, default=58)
    p.add_argument("--side", type=int, default=84)
    opts = p.parse_args()
    if not (Path(CHROMIUM).exists() and (NPM / "node_modules/playwright-core").is_dir()):
        sys.exit("bench/review.py needs Debian's chromium and out/review's npm packages: run scripts/setup.sh")
    folder = Path(tempfile.mkdtemp())
    engine = EngineProcess(folder).start()
    server = None
    try:
        with engine.client() as c:
            j = job(c, opts.side, opts.frames)
        server = subprocess.Popen([sys.executable, "-m", "clients.cli", "review", "--endpoint", engine.endpoint,
                                   "--events", engine.events, "--workspace", str(folder)],
                                  cwd=ROOT, stdout=subprocess.PIPE, text=True)
        url = server.stdout.readline().split()[-1]
        cold = load(url, folder)[0]
        runs = [load(url, folder) for _ in range(opts.runs)]
        size = (folder / "review" / f"{j}.glb").stat().st_size
    finally:
        if server is not None:
            server.terminate()
        engine.stop()
        time.sleep(0.1)
        shutil.rmtree(folder, ignore_errors=True)
    fresh, reload = ([r[k] for r in runs] for k in (0, 1))
    print(f"| job | glTF | first load (export) | new browser, median of {opts.runs} (min / max) "
          f"| reload, median (min / max) | load average |")
    print("|---|---|---|---|---|---|")
    print(f"| {opts.frames} frames x {opts.side ** 2} vertices | {size / 2**20:.1f} MiB | {cold:.0f} ms "
          f"| {statistics.median(fresh):.0f} ms ({min(fresh):.0f} / {max(fresh):.0f}) "
          f"| {statistics.median(reload):.0f} ms ({min(reload):.0f} / {max(reload):.0f}) "
          f"| {os.getloadavg()[0]:.1f} |")

if __name__ == "__main__":
    main()
