"""Posing benchmark (issue 28): drags of a rigged humanoid's hand, foot and head through its
posing chains, on the generated biped and on SMPL (when ../shared is beside the repo), each
row against the issue's targets (:data:`TARGETS`).

``hand up`` is the README's flow: the left hand's rigid vertex nearest the wrist dragged up by
5 to 30 cm (scaled by the height over 1.8 m) in six ``step`` drags, each warm-started from the
last; ``foot`` and ``head`` are ``converge`` drags to a target 5 % of the height forward and up
(foot) or forward and down (head); ``hand far`` drags the hand to a point 1.5 heights from the
shoulder, out of reach: it must stop with ``reached`` false no farther than a straight arm
pointed at the target (``bound``). Errors and moves are percent of the height: ``error`` the
dragged point's distance from its target on the deformed mesh (the largest over the steps),
``still`` the largest and the 99th-percentile move of the vertices of the parts that should
stay (the legs for hand and head drags; the other leg, both arms, the chest and the head for a
foot drag), after the last drag, off the body's midline; ``midline`` the largest move of
those on it (within half a mean edge of the midplane, :func:`midline`): the crotch's, which
belong to both legs (the nearest-bone parts give each to one side by a hair) and stretch
as either hip turns (a foot drag's 6 degrees: 0.7 % of the height on SMPL). ``strain`` is
the unrefined deformed mesh's largest and 99.9th-percentile edge strain (the interactive
table below holds the refined frames').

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
ARMS = [f"{s}_{p}" for s in ("left", "right") for p in ("upper_arm", "forearm", "hand")]
#: The issue's targets: a reachable drag's error and the still parts' largest move, % of the
#: height; the interactive frames' largest strain, folded faces, ARAP energy after the drag
#: stops over a cold ``refine=30`` solve's, and cost per update over one bare solve.
TARGETS = {"error": 1.0, "still": 0.1, "strain": STRAIN_LIMIT, "folded": 0, "E/E30": 1.2, "x bare": 3.0}


def missed(figures):
    """``"yes"`` when every figure ``{target name: value}`` is within :data:`TARGETS`, else the
    names of those that are not."""
    out = [name for name, value in figures.items() if value > TARGETS[name]]
    return "yes" if not out else "no: " + ", ".join(out)


def drag(mesh, rig, d, handle, targets, mode, still):
    """``(result, error %, ms per drag, still max %, still p99 %, midline max %, strain max, strain
    p99.9)`` of
    drags of ``handle``'s rigid vertex nearest its joint to ``targets (k,3)`` in turn, each
    warm-started from the last."""
    lib = rig.library(d.centers)
    search = DragSearch(lib, mesh.vertices, rig.handles, bounds=rig.posing.bounds)
    v = rigid_vertex(rig, handle)
    weights, errors, seconds = {}, [], []
    for target in targets:
        r = search.solve([Constraint(handle, target, vertex=v)], mode=mode, start=weights,
                         poses=chain_poses(rig.posing.chains, [handle]))
        weights = r.weights
        P = d.deform(lib.blend(weights, r.order))
        errors.append(np.linalg.norm(P[v] - target))
        seconds.append(r.seconds)
    ids = np.concatenate([rig.parts[p] for p in still])
    on = midline(mesh, rig)[ids]
    moved = 100 * np.linalg.norm(P[ids] - mesh.vertices[ids], axis=1) / rig.frame.height
    return (r, 100 * max(errors) / rig.frame.height, 1e3 * np.median(seconds), moved[~on].max(),
            np.percentile(moved[~on], 99), moved[on].max(initial=0.0), float(edge_strain(mesh, P[None])[0]),
            float(edge_strain(mesh, P[None], 99.9)[0]))


def midline(mesh, rig):
    """``(n,)`` bool: the vertices within half a mean edge length of the midplane (through the
    hips' midpoint, normal ``left``)."""
    V, (a, b) = mesh.vertices, mesh.edges.T
    middle = 0.5 * (rig.joints["left_hip"] + rig.joints["right_hip"])
    return np.abs((V - middle) @ rig.frame.left) <= 0.5 * np.linalg.norm(V[a] - V[b], axis=1).mean()


def rigid_vertex(rig, handle):
    """The README's pick: the vertex of ``handle`` with the largest weight (the first rigid one)."""
    h = next(h for h in rig.handles if h.name == handle)
    return int(h.vertices[h.weights.argmax()])


def cases(mesh, rig):
    """``[(label, handle, targets (k,3), mode, still parts, bound or None)]``: the drags of :func:`main`;
    ``bound`` (mesh units) is how near an unreachable target a straight arm pointed at it gets."""
    f, u, L, H = rig.frame.front, rig.frame.up, rig.frame.left, rig.frame.height
    start = {h: mesh.vertices[rigid_vertex(rig, h)] for h in ("left_hand", "left_foot", "head")}
    shoulder = rig.joints["left_shoulder"]
    far = shoulder + 1.5 * H * (L + u) / np.sqrt(2)
    bound = np.linalg.norm(far - shoulder) - np.linalg.norm(start["left_hand"] - shoulder)
    return [("hand up", "left_hand", start["left_hand"] + np.linspace(0.05, 0.30, 6)[:, None] * H / 1.8 * u,
             "step", LEGS, None),
            ("hand far", "left_hand", [far], "converge", LEGS, bound),
            ("foot", "left_foot", [start["left_foot"] + 0.05 * H * (f + u)], "converge",
             [p for p in LEGS if p.startswith("right")] + ARMS + ["chest", "head"], None),
            ("head", "head", [start["head"] + 0.05 * H * (f - u)], "converge", LEGS, None)]


def main():
    meshes = {"biped": biped().mesh}
    if SMPL.exists():
        meshes["SMPL"] = Mesh.load(SMPL)
    print(f"Targets: error <= {TARGETS['error']:g} % H when reachable (else reached false, no farther than a "
          f"straight limb's bound), still <= {TARGETS['still']:g} % H.\n")
    print("| mesh | drag | mode | reached | error % H | still max % H | still p99 % H | midline max % H | ms per drag "
          "| strain max | p99.9 | targets held |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, mesh in meshes.items():
        rig = rig_humanoid(mesh)
        d = Deformer(mesh, rig.handles)
        H = rig.frame.height
        for label, handle, targets, mode, still, bound in cases(mesh, rig):
            r, error, ms, moved, p99, on, strain, strain_p = drag(mesh, rig, d, handle, targets, mode, still)
            if bound is None:
                held = missed({"error": error, "still": moved})
            else:   # unreachable: must say so and come no farther than the bound
                held = missed({"still": moved}) if not r.reached and error <= 100 * bound / H + TARGETS["error"] \
                    else "no: reach"
            error_cell = f"{error:.2f}" + (f" (bound {100 * bound / H:.2f})" if bound is not None else "")
            print(f"| {name} | {label} | {mode} | {r.reached} | {error_cell} | {moved:.4f} | {p99:.4f} | {on:.4f} | {ms:.1f} "
                  f"| {strain:.2f} | {strain_p:.2f} | {held} |")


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
        v = rigid_vertex(rig, handle)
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
          "E/E30: ARAP energy over a cold refine=30 solve's, after the 1st / last re-send. Targets: strain "
          f"<= {TARGETS['strain']:g} and {TARGETS['folded']} folded in every frame, E/E30 last <= "
          f"{TARGETS['E/E30']:g}, x bare <= {TARGETS['x bare']:g}.\n")
    print("| drag | vertices | refine | strain max | frames <= 0.3 | folded | ms per update | x bare | search ms "
          "| E/E30 1st | E/E30 last | held iterations | converged | targets held |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, (d, moving, held, search_ms) in drags.items():
        runs = [("cold 30 (reference)", cold_drag(d, moving))]
        runs += [(refine if refine == 0 or budget == REFINE_BUDGET_MS else f"auto, {budget:g} ms",
                  live_drag(d, moving, held, refine, budget))
                 for refine, budget in ((0, REFINE_BUDGET_MS), ("auto", REFINE_BUDGET_MS),
                                        ("auto", 3 * REFINE_BUDGET_MS))]
        for name, r in runs:
            within = sum(s <= STRAIN_LIMIT for s in r["strain"])
            ratio = np.median(r["ms"] / r["bare"])
            held_cells = (f"{r['ratio'][0]:.3f} | {r['ratio'][-1]:.3f} | {' '.join(map(str, r['iterations']))} "
                          f"| {r['converged']}" if "ratio" in r else "| | |")
            verdict = missed({"strain": max(r["strain"]), "folded": max(r["folded"]), "E/E30": r["ratio"][-1],
                              "x bare": ratio}) if "ratio" in r else "(reference)"
            print(f"| {label} | {d.mesh.n_vertices} | {name} | {max(r['strain']):.2f} | {within}/{len(moving)} "
                  f"| {max(r['folded'])} | {np.median(r['ms']):.1f} ({r['ms'].max():.1f}) "
                  f"| {ratio:.1f} | {search_ms:.1f} | {held_cells} | {verdict} |")


if __name__ == "__main__":
    if "--live" not in sys.argv:
        main()
    live_main()
