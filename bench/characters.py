"""Real-character benchmark (issue 27): every character of ``../shared/characters`` loaded, rigged
with no hint and walked 4 steps at the jobs' refinement, as a new user would.

Columns, per character:

- ``height`` loaded along the rig's up axis, and ``viewer``: the height a glTF viewer shows
  (the folder's README, for the glTF files), with their ratio; other files are read in their
  own coordinates (``as the file``);
- ``shells`` (connected components after welding) and the rig's ``source`` (skin, geometry);
- ``load``, ``rig``, ``deformer`` (build) and ``first`` (a first refined frame, which builds
  the refinement) seconds, and their sum, medians of ``--repeat`` set-ups in one process (the
  first pays the imports' and caches' warm-up); target <= 2 s for a 25k-vertex character;
- the walk: ``strain`` (largest edge strain, target <= 0.3), ``knee`` (largest knee flexion at
  mid-swing, degrees, from the thigh's and shin's turns, target >= 30), ``slide`` (stance-foot slide, % of the height, target <=
  0.5);
- ``behind``: shells whose centroid travels less than 0.7x the median vertex travel (target 0);
  ``gap``: largest growth of the distance between shells that touched at rest (within 0.5 % of
  the height), % of the height (target <= 1.5), and ``plates``: the same over the pairs of
  vertices that two handles both hold rigid (a robot's plates on two bones, which part as their
  skinning parts them; ``-`` for none), ``gap`` then over the pairs the deformer moves;
- ``export``: largest relative difference between the extents of the walk's first frame and
  of the exported glb read back, % (target <= 1).

A character that fails prints its error code and message in place of the figures.

Usage: .venv/bin/python bench/characters.py [--only NAME[,NAME]] [--refine 2] [--steps 4] [--repeat 5]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import Deformer, Mesh, export, rig_humanoid, walk  # noqa: E402
from engine.core.motion import walkmetrics  # noqa: E402
from engine.errors import RiglessError  # noqa: E402

FOLDER = ROOT.parent / "shared" / "characters"
#: Heights a glTF viewer shows, in the files' units (the folder's README).
VIEWER_HEIGHT = {"Mannequin.glb": 1.77, "Michelle.glb": 0.166, "Ely.glb": 1.60, "RobotExpressive.glb": 4.46,
                 "Kenney_female_a.glb": 0.78, "Adventurer.glb": 1.77, "Saxon.glb": 1.82, "Knight.glb": 559.0}
#: Shells this close at rest (fraction of the height) count as touching.
TOUCHING = 0.005
#: A shell whose centroid travels less than this fraction of the median vertex travel is left behind.
FOLLOWS = 0.7
COLUMNS = ("character", "vertices", "shells", "source", "height", "viewer", "load s", "rig s", "deformer s",
           "first s", "total s", "strain", "knee", "slide %", "behind", "gap %", "plates %", "export %")


def set_up(path, refine):
    """Load, rig, build the deformer and solve a first refined frame of ``path``.

    Returns ``(mesh, rig, deformer, seconds)``, ``seconds`` the four stages' wall times.
    """
    t0 = time.perf_counter()
    mesh = Mesh.load(path)
    t1 = time.perf_counter()
    rig = rig_humanoid(mesh)
    t2 = time.perf_counter()
    deformer = Deformer(mesh, rig.handles)
    t3 = time.perf_counter()
    deformer.deform({}, refine=refine)   # the first frame builds the refinement
    t4 = time.perf_counter()
    return mesh, rig, deformer, np.diff([t0, t1, t2, t3, t4])


def measure(path, steps, refine, repeat):
    """One row of the table for the character file ``path``; its times are medians of ``repeat`` set-ups."""
    row = {"character": path.name}
    times = []
    for _ in range(repeat):
        mesh, rig, deformer, seconds = set_up(path, refine)
        times.append(seconds)
    load, rigging, building, first_frame = np.median(times, axis=0)
    options = {**rig.walk_options(), "library": rig.library(deformer.centers)}
    clip = walk(deformer, steps=steps, refine=refine, **options)
    height = rig.frame.height
    viewer = VIEWER_HEIGHT.get(path.name)
    pairs = walkmetrics.contact_pairs(mesh, TOUCHING * height)
    rigid = np.full(mesh.n_vertices, -1)
    for k, handle in enumerate(rig.handles):
        rigid[handle.vertices[handle.weights >= 1.0]] = k
    plates = (rigid[pairs] >= 0).all(axis=1) & (rigid[pairs[:, 0]] != rigid[pairs[:, 1]])
    behind = int((walkmetrics.shell_travel(mesh, clip.vertices) < FOLLOWS).sum())
    row.update({"vertices": mesh.n_vertices, "shells": mesh.n_components, "source": getattr(rig, "source", "-"),
                "height": f"{height:.3g}",
                "viewer": "as the file" if viewer is None else f"{viewer:.3g} ({height / viewer:.2f}x)",
                "load s": f"{load:.2f}", "rig s": f"{rigging:.2f}", "deformer s": f"{building:.2f}",
                "first s": f"{first_frame:.2f}", "total s": f"{load + rigging + building + first_frame:.2f}",
                "strain": f"{clip.max_strain:.2f}",
                "knee": "-" if clip.knee_flexion is None else f"{clip.knee_flexion:.0f}",
                "slide %": f"{100 * clip.max_foot_slide / height:.2f}", "behind": str(behind),
                "gap %": f"{100 * walkmetrics.contact_gap(mesh, clip.vertices, pairs[~plates]) / height:.2f}",
                "plates %": f"{100 * walkmetrics.contact_gap(mesh, clip.vertices, pairs[plates]) / height:.2f}"
                if plates.any() else "-",
                "export %": f"{100 * _export_error(mesh, clip):.2f}"})
    return row


def _export_error(mesh, clip):
    """Largest relative difference between the first frame's extents and the exported glb's."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "walk.glb"
        export(path, mesh.faces, clip.vertices, clip.fps, uv=mesh.uv, name=mesh.name)
        back = Mesh.load(path)
    ours, theirs = np.ptp(clip.vertices[0], axis=0), np.ptp(back.vertices, axis=0)
    return float(np.max(np.abs(theirs - ours)) / np.max(ours))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated file names (default: every character)")
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--refine", type=int, default=2, help="refinement iterations a frame (jobs use 2)")
    parser.add_argument("--repeat", type=int, default=5, help="set-ups timed per character (the median is printed)")
    args = parser.parse_args()
    if not FOLDER.is_dir():
        sys.exit(f"no characters at {FOLDER}: put ../shared beside the repo")
    files = sorted(p for p in FOLDER.iterdir() if p.suffix.lower() in (".glb", ".gltf", ".vrm", ".obj", ".ply", ".fbx"))
    if args.only:
        files = [p for p in files if p.name in args.only.split(",")]
    print("| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS), flush=True)
    for path in files:
        try:
            row = measure(path, args.steps, args.refine, max(1, args.repeat))
        except RiglessError as exc:
            row = {"character": path.name, "vertices": f"{exc.code}: {exc}"}
        print("| " + " | ".join(str(row.get(c, "")) for c in COLUMNS) + " |", flush=True)


if __name__ == "__main__":
    main()
