"""Posing benchmark (issue 28): drags of a rigged humanoid's hand, foot and head through its
posing chains, on the generated biped and on SMPL (when ../shared is beside the repo).

``hand up`` is the README's flow: the left hand's rigid vertex nearest the wrist dragged up by
5 to 30 cm (scaled by the height over 1.8 m) in six ``step`` drags, each warm-started from the
last; ``foot`` and ``head`` are ``converge`` drags to a target 5 % of the height forward and up
(foot) or forward and down (head). Errors and moves are percent of the height: ``error`` the
dragged point's distance from its target on the deformed mesh (the largest over the steps),
``still`` the largest and the 99th-percentile move of the vertices of the parts that should
stay (the legs for hand and head drags; the other limbs and the trunk for a foot drag), after
the last drag. ``strain`` is the deformed mesh's largest and 99.9th-percentile edge strain:
on SMPL the largest is one short edge at the crotch midline, which the walk's hip flexion
strains as much (2.7 at 27 degrees, the posing ``thigh_flexion`` likewise), and the parts
beside it move with it.

Usage: .venv/bin/python bench/posing.py
"""

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import rig_humanoid  # noqa: E402
from engine.core.characters import biped  # noqa: E402
from engine.core.deformer import Deformer  # noqa: E402
from engine.core.mesh import Mesh  # noqa: E402
from engine.core.posespace import Constraint, DragSearch, chain_poses  # noqa: E402
from engine.core.walkmetrics import edge_strain  # noqa: E402

SMPL = ROOT.parent / "shared" / "meshes" / "human-smpl-man.obj"
LEGS = [f"{s}_{p}" for s in ("left", "right") for p in ("thigh", "shin", "foot")]


def drag(mesh, rig, d, handle, offsets, mode, still):
    """``(error %, ms per drag, still max %, still p99 %, strain max, strain p99.9)`` of drags of
    ``handle``'s rigid vertex by ``offsets (k,3)``."""
    lib = rig.library(d.centers)
    search = DragSearch(lib, mesh.vertices, rig.handles, bounds=rig.posing.bounds)
    h = next(h for h in rig.handles if h.name == handle)
    v = int(h.vertices[h.weights.argmax()])
    weights, errors, seconds = {}, [], []
    for offset in offsets:
        target = mesh.vertices[v] + offset
        r = search.solve([Constraint(handle, target, vertex=v)], mode=mode, start=weights,
                         poses=chain_poses(rig.posing.chains, [handle]))
        weights = r.weights
        P = d.deform(lib.blend(weights, r.order))
        errors.append(np.linalg.norm(P[v] - target))
        seconds.append(r.seconds)
    ids = np.concatenate([rig.parts[p] for p in still])
    moved = np.linalg.norm(P[ids] - mesh.vertices[ids], axis=1)
    H = rig.frame.height
    return (100 * max(errors) / H, 1e3 * np.median(seconds), 100 * moved.max() / H,
            100 * np.percentile(moved, 99) / H, float(edge_strain(mesh, P[None])[0]),
            float(edge_strain(mesh, P[None], 99.9)[0]))


def main():
    meshes = {"biped": biped().mesh}
    if SMPL.exists():
        meshes["SMPL"] = Mesh.load(SMPL)
    print("| mesh | drag | mode | error % H | ms per drag | still max % H | still p99 % H | strain max | p99.9 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, mesh in meshes.items():
        rig = rig_humanoid(mesh)
        d = Deformer(mesh, rig.handles)
        f, u, H = rig.frame.front, rig.frame.up, rig.frame.height
        arms = [f"right_{p}" for p in ("upper_arm", "forearm", "hand")]
        cases = [("hand up", "left_hand", np.linspace(0.05, 0.30, 6)[:, None] * H / 1.8 * u, "step", LEGS),
                 ("foot", "left_foot", [0.05 * H * (f + u)], "converge",
                  [p for p in LEGS if p.startswith("right")] + arms + ["chest", "head"]),
                 ("head", "head", [0.05 * H * (f - u)], "converge", LEGS)]
        for label, handle, offsets, mode, still in cases:
            error, ms, moved, p99, strain, strain_p = drag(mesh, rig, d, handle, offsets, mode, still)
            print(f"| {name} | {label} | {mode} | {error:.2f} | {ms:.1f} | {moved:.4f} | {p99:.4f} | {strain:.2f} "
                  f"| {strain_p:.2f} |")


if __name__ == "__main__":
    main()
