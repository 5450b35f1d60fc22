"""Humanoid rig benchmark (issues 17 and 27): ``rig.humanoid`` on the generated biped and on SMPL
(when ../shared is beside the repo), the plane sections it is made of, and its geometric path on
the real characters of ../shared/characters.

``one at a time`` cuts 100 parallel planes with one ``Slicer.section`` call each; ``one pass``
cuts them with one ``Slicer.sections`` call (the crotch scan, the arm and leg runs). Times are
the median of ``--runs`` runs, the three timed in turn within each run, milliseconds;
``ratio`` is one at a time over one pass.

The characters' table rigs each file from its geometry alone (``use_skin=False``): ``shells``
counts its connected components, ``sliced`` says whether its own surface was sliced (one closed
shell whose sections show a humanoid) or its voxel proxy (:mod:`engine.core.geometry.proxy`); ``load``
and ``rig`` are medians of ``--runs`` runs, timed in turn, ms; ``total`` their sum (target
<= 1500 ms for a 25k-vertex character) and ``total CPU`` the median process time of load and
rig together; ``result`` is ``ok`` or the error's code.

Usage: .venv/bin/python bench/rig.py [--runs 7] [--only NAME[,NAME]]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.deform import interleaved_ms  # noqa: E402
from engine import rig_humanoid  # noqa: E402
from engine.core.rigging.bodyframe import detect_frame  # noqa: E402
from engine.core.rigging.characters import biped  # noqa: E402
from engine.core.rigging.humanoid import _closed_body  # noqa: E402
from engine.core.rigging.joints import detect_joints  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402
from engine.core.geometry.sections import Slicer  # noqa: E402
from engine.errors import RigError  # noqa: E402

SMPL = ROOT.parent / "shared" / "meshes" / "human-smpl-man.obj"
CHARACTERS = ROOT.parent / "shared" / "characters"


def sections_table(runs):
    meshes = {"biped": biped().mesh}
    if SMPL.exists():
        meshes["SMPL"] = Mesh.load(SMPL)
    up = np.array([0.0, 1.0, 0.0])
    print("| mesh | vertices | rig.humanoid ms | 100 sections, one at a time ms | one pass ms | ratio |")
    print("|---|---|---|---|---|---|")
    for name, mesh in meshes.items():
        rig_humanoid(mesh)   # loads the numba caches the rig's handle proposal uses
        slicer = Slicer(mesh.vertices, mesh.faces)
        h = mesh.vertices @ up
        offsets = np.linspace(h.min(), h.max(), 100)
        rig, single, batch = interleaved_ms([lambda k: rig_humanoid(mesh),
                                             lambda k: [slicer.section(up, o) for o in offsets],
                                             lambda k: slicer.sections(up, offsets)], runs)
        print(f"| {name} | {len(mesh.vertices)} | {rig:.0f} | {single:.1f} | {batch:.1f} | {single / batch:.1f} |")


def own_sections_hold(mesh):
    """Whether the rig slices the mesh's own surface (see ``humanoid.place_joints``)."""
    body = _closed_body(mesh)
    if body is None:
        return False
    slicer = Slicer(*body)
    try:
        detect_joints(slicer, detect_frame(slicer))
    except RigError:
        return False
    return True


def characters_table(runs, only):
    paths = sorted(p for p in CHARACTERS.glob("*") if p.suffix in (".obj", ".ply", ".glb")
                   and (not only or p.stem in only or p.name in only))
    print("\n| character | vertices | shells | sliced | load ms | rig ms | total ms | total CPU ms | result |")
    print("|---|---:|---:|---|---:|---:|---:|---:|---|")
    for path in paths:
        mesh = Mesh.load(path)
        try:
            rig_humanoid(mesh, use_skin=False)
            result = "ok"
        except RigError as err:
            result = err.code
        load, rig = interleaved_ms([lambda k: Mesh.load(path), lambda k: _rig_or_error(mesh)], runs)
        cpu = np.median([_cpu_ms(lambda: _rig_or_error(Mesh.load(path))) for _ in range(runs)])
        sliced = "own" if own_sections_hold(mesh) else "proxy"
        print(f"| {path.name} | {mesh.n_vertices} | {mesh.n_components} | {sliced} | {load:.0f} | {rig:.0f} "
              f"| {load + rig:.0f} | {cpu:.0f} | {result} |")


def _cpu_ms(fn):
    """Process CPU time of ``fn()``, ms: on a machine shared with other jobs, wall time is theirs too."""
    start = time.process_time()
    fn()
    return 1e3 * (time.process_time() - start)


def _rig_or_error(mesh):
    try:
        rig_humanoid(mesh, use_skin=False)
    except RigError:
        pass


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--only", default="", help="comma-separated characters (file names or stems)")
    args = parser.parse_args()
    only = {n for n in args.only.split(",") if n}
    if not only:
        sections_table(args.runs)
    if CHARACTERS.exists():
        characters_table(args.runs, only)


if __name__ == "__main__":
    main()
