"""Humanoid rig benchmark (issue 17, suite time): ``rig.humanoid`` on the generated biped and on
SMPL (when ../shared is beside the repo), and the plane sections it is made of.

``one at a time`` cuts 100 parallel planes with one ``Slicer.section`` call each; ``one pass``
cuts them with one ``Slicer.sections`` call (the crotch scan, the arm and leg runs). Times are
the median of ``--runs`` runs, the three timed in turn within each run, milliseconds;
``ratio`` is one at a time over one pass.

Usage: .venv/bin/python bench/rig.py [--runs 7]
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.deform import interleaved_ms  # noqa: E402
from engine import rig_humanoid  # noqa: E402
from engine.core.characters import biped  # noqa: E402
from engine.core.mesh import Mesh  # noqa: E402
from engine.core.sections import Slicer  # noqa: E402

SMPL = ROOT.parent / "shared" / "meshes" / "human-smpl-man.obj"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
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
                                             lambda k: slicer.sections(up, offsets)], args.runs)
        print(f"| {name} | {len(mesh.vertices)} | {rig:.0f} | {single:.1f} | {batch:.1f} | {single / batch:.1f} |")


if __name__ == "__main__":
    main()
