"""A user's first character in a new engine (issue 27's set-up target, <= 2 s for 25k vertices):
``mesh.load``, ``rig.humanoid`` and a first refined ``deform`` over the protocol, each timed, in
an engine started with ``--no-warm-up`` (the first requests load the readers and kernels) and
in one that warmed up (``engine.server.warmup``, waited for). A fresh engine per run; prints a
markdown table of medians over ``--runs`` with the ratio of the totals.

Usage: .venv/bin/python bench/first_character.py [--character FinalBaseMesh.obj] [--runs 3]
"""

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench"), str(ROOT / "tests")]

from server import start_engine, stop_engine  # noqa: E402
from tests.helpers import SHARED_CHARACTERS  # noqa: E402

STAGES = ("load", "rig", "first deform")


def first_character(workspace, name, warm_up):
    """Seconds of each of :data:`STAGES` in a new engine on ``workspace``."""
    proc, client = start_engine(workspace, () if warm_up else ("--no-warm-up",))
    try:
        while warm_up and client.ping()["engine"]["warm_up"] == "running":
            time.sleep(0.05)
        stamps = [time.perf_counter()]
        client.load("c", name)
        stamps.append(time.perf_counter())
        client.call("rig.humanoid", mesh="c")
        stamps.append(time.perf_counter())
        client.call("deform", mesh="c", transforms={}, refine=2)
        stamps.append(time.perf_counter())
        vertices = client.call("mesh.list")["meshes"][0]["vertices"]
    finally:
        stop_engine(proc, client)
    return np.diff(stamps), vertices


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--character", default="FinalBaseMesh.obj", help="a file of ../shared/characters")
    parser.add_argument("--runs", type=int, default=3)
    opts = parser.parse_args()
    source = SHARED_CHARACTERS / opts.character
    if not source.exists():
        sys.exit(f"{source} not found: the shared characters live beside the repository")
    with tempfile.TemporaryDirectory() as workspace:
        shutil.copy(source, workspace)
        rows = {}
        for warm_up in (False, True):
            runs = [first_character(workspace, opts.character, warm_up) for _ in range(opts.runs)]
            rows["warmed up" if warm_up else "cold (--no-warm-up)"] = np.median([s for s, _ in runs], axis=0)
        vertices = runs[0][1]
    cold = next(iter(rows.values())).sum()
    print(f"\n### First character in a new engine ({opts.character}: {vertices} vertices, refine 2, "
          f"medians of {opts.runs} engines)\n")
    print("| engine | " + " | ".join(f"{s} s" for s in STAGES) + " | total s | vs cold |")
    print("|---|" + "---:|" * (len(STAGES) + 2))
    for label, seconds in rows.items():
        print(f"| {label} | " + " | ".join(f"{x:.2f}" for x in seconds) + f" | {seconds.sum():.2f} | "
              f"{seconds.sum() / cold:.2f}x |")


if __name__ == "__main__":
    main()
