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

``--live`` prints only the interactive-refinement table (:func:`live_main`): every frame of a
hand and a foot drag on SMPL and a hand drag on the armadillo (43k vertices) through the
server's ``refine: "auto"``, against ``refine: 0`` and cold ``refine: 30`` solves of each frame.

Usage: .venv/bin/python bench/posing.py [--live]
"""

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import rig_humanoid  # noqa: E402
from engine.core.rigging.characters import biped  # noqa: E402
from engine.core.deformation.deformer import Deformer  # noqa: E402
from engine.core.geometry.mesh import Mesh  # noqa: E402
from engine.core.poses.posespace import Constraint, DragSearch, chain_poses  # noqa: E402
from engine.core.motion.walkmetrics import STRAIN_LIMIT, edge_strain  # noqa: E402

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




# -- interactive refinement (issue 28 item 3) ---------------------------------------------------

ARMADILLO = ROOT.parent / "shared" / "meshes" / "armadillo.obj"
#: Re-sends of the last target after a drag stops.
HELD = 8


def smpl_drags(mesh, frames=15):
    """``{label: (deformer, moving, held, search ms)}`` of SMPL's left hand dragged up 0 to 30 cm
    and its left foot forward and up by 5 % of the height each way, each in ``frames``
    ``step`` drags (a mouse's moves) through its posing chain, then :data:`HELD` ``settle``
    drags of the last target: transform maps ``{handle: (4,4)}`` as the server's ``drag``
    deforms them, all on one deformer."""
    rig = rig_humanoid(mesh)
    d = Deformer(mesh, rig.handles)
    lib = rig.library(d.centers)
    search = DragSearch(lib, mesh.vertices, rig.handles, bounds=rig.posing.bounds)
    f, u, H = rig.frame.front, rig.frame.up, rig.frame.height
    out = {}
    for label, handle, offset in (("SMPL hand up (drag)", "left_hand", 0.30 * H / 1.8 * u),
                                  ("SMPL foot forward (drag)", "left_foot", 0.05 * H * (f + u))):
        h = next(h for h in rig.handles if h.name == handle)
        v = int(h.vertices[h.weights.argmax()])
        chain = chain_poses(rig.posing.chains, [handle])
        weights, moving, held, seconds = {}, [], [], []
        steps = np.linspace(1 / frames, 1, frames)
        for mode, s in [("step", s) for s in steps] + [("settle", 1.0)] * HELD:
            r = search.solve([Constraint(handle, mesh.vertices[v] + s * offset, vertex=v)], mode=mode,
                             start=weights, poses=chain)
            weights = r.weights
            (moving if mode == "step" else held).append(lib.blend(weights, r.order))
            seconds.append(r.seconds)
        out[label] = (d, moving, held, 1e3 * np.median(seconds))
    return out


def armadillo_hand_drag(frames=15):
    """``(deformer, moving, held, 0)`` of the armadillo's hand (bench/quality_scenes.py's
    handles: feet, head top, a hand ball turning about the shoulder) lowered 0 to 70 degrees
    in ``frames`` ``deform`` requests, then the last one sent :data:`HELD` times."""
    from bench.quality_scenes import armadillo_scene, fraction

    scene = armadillo_scene()
    d = Deformer(scene.mesh, scene.handles)
    M = scene.transforms["hand"]
    moving = [{"hand": fraction(M, s)} for s in np.linspace(1 / frames, 1, frames)]
    return d, moving, [moving[-1]] * HELD, 0.0


def live_drag(d, moving, held, refine, budget_ms):
    """One replay of a drag through the server's :class:`LiveRefinement`: per moving frame the
    largest edge strain, folded faces, deform ms and the bare solve's ms (interleaved); after
    the held frames the ARAP energy (per area) over a cold ``refine=30`` solve's, the
    iterations the held frames took and whether the last said converged."""
    from engine.core.deformation.quality import report
    from engine.core.motion.walkmetrics import folded_faces
    from engine.server.commands.quality import LiveRefinement

    mesh, live = d.mesh, LiveRefinement()
    d.prepare_refinement()
    strain, folded, ms, bare = [], [], [], []
    for T in moving:
        d.deform(T)
        bare.append(1e3 * d.last_stats["seconds"])
        P, done = live.deform(d, T, refine=refine, budget_ms=budget_ms)
        ms.append(1e3 * done["seconds"])
        strain.append(float(edge_strain(mesh, P[None])[0]))
        folded.append(int(folded_faces(mesh, P[None])[0]))
    iterations, arap = [], []
    for T in held:
        P, done = live.deform(d, T, refine=refine, budget_ms=budget_ms, settle=True)
        iterations.append(done["iterations"])
        arap.append(report(mesh.vertices, mesh.faces, P)["arap_per_area"])
    cold = report(mesh.vertices, mesh.faces, d.deform(held[-1], refine=30))["arap_per_area"]
    return {"strain": strain, "folded": folded, "ms": np.array(ms), "bare": np.array(bare),
            "ratio": np.array(arap) / cold, "iterations": iterations, "converged": done["converged"]}


def cold_drag(d, moving):
    """The reference: every moving frame solved cold with ``refine=30``, as :func:`live_drag`
    reports it (no held frames)."""
    from engine.core.motion.walkmetrics import folded_faces

    strain, folded, ms, bare = [], [], [], []
    for T in moving:
        d.deform(T)
        bare.append(1e3 * d.last_stats["seconds"])
        P = d.deform(T, refine=30)
        ms.append(1e3 * d.last_stats["seconds"])
        strain.append(float(edge_strain(d.mesh, P[None])[0]))
        folded.append(int(folded_faces(d.mesh, P[None])[0]))
    return {"strain": strain, "folded": folded, "ms": np.array(ms), "bare": np.array(bare)}


def live_main():
    """The interactive-refinement table: every frame of a drag, then the held target."""
    from engine.server.commands.quality import REFINE_BUDGET_MS

    drags = smpl_drags(Mesh.load(SMPL)) if SMPL.exists() else {}
    if ARMADILLO.exists():
        drags["armadillo hand down (deform)"] = armadillo_hand_drag()
    print(f"\nInteractive refinement: {HELD} re-sends of the last target after the drag; budget "
          f"{REFINE_BUDGET_MS:g} ms unless stated. Strain and folds: the worst moving frame; ms: median (max) "
          "of the moving frames' deforms; x bare: their median ratio to the same frame's bare solve; "
          "E/E30: ARAP energy over a cold refine=30 solve's, after the 1st / last re-send.\n")
    print("| drag | vertices | refine | strain max | frames <= 0.3 | folded | ms per update | x bare | search ms "
          "| E/E30 1st | E/E30 last | held iterations | converged |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, (d, moving, held, search_ms) in drags.items():
        runs = [("cold 30 (reference)", cold_drag(d, moving))]
        runs += [(refine if refine == 0 or budget == REFINE_BUDGET_MS else f"auto, {budget:g} ms",
                  live_drag(d, moving, held, refine, budget))
                 for refine, budget in ((0, REFINE_BUDGET_MS), ("auto", REFINE_BUDGET_MS),
                                        ("auto", 3 * REFINE_BUDGET_MS))]
        for name, r in runs:
            within = sum(s <= STRAIN_LIMIT for s in r["strain"])
            held_cells = (f"{r['ratio'][0]:.3f} | {r['ratio'][-1]:.3f} | {' '.join(map(str, r['iterations']))} "
                          f"| {r['converged']}" if "ratio" in r else "| | |")
            print(f"| {label} | {d.mesh.n_vertices} | {name} | {max(r['strain']):.2f} | {within}/{len(moving)} "
                  f"| {max(r['folded'])} | {np.median(r['ms']):.1f} ({r['ms'].max():.1f}) "
                  f"| {np.median(r['ms'] / r['bare']):.1f} | {search_ms:.1f} | {held_cells} |")


if __name__ == "__main__":
    if "--live" not in sys.argv:
        main()
    live_main()
