"""The drag search in pose space: weights recovered, targets reached, the four energy terms, warm starts."""

import numpy as np
import pytest

from engine.core.poses.library import PoseLibrary
from engine.core.poses.posespace import Constraint, DragSearch
from engine.errors import PoseError
from tests.core.limb import Y, library
from tests.helpers import apply


def end_drag(limb, weights, order=None):
    """``(library, search, vertex, target)``: the limb's pose library, a drag search on it, the
    end handle's first vertex and where the blend of ``weights`` (in ``order``) puts it."""
    mesh, handles, d = limb
    lib = library(d)
    v = int(handles[2].vertices[0])
    target = apply(lib.blend(weights, order)["end"], mesh.vertices[v][None])[0]
    return lib, DragSearch(lib, mesh.vertices, handles), v, target


def test_known_weights_are_recovered_and_the_target_reached(limb):
    mesh = limb[0]
    truth = {"bend": 0.35, "lift": 0.8}
    order = ["bend", "lift"]
    lib, search, v, target = end_drag(limb, truth, order)
    result = search.solve([Constraint("end", target, vertex=v)], energy={}, mode="converge", order=order)
    assert result.reached and result.error <= 1e-3 * mesh.bbox_diagonal
    assert result.weights == pytest.approx(truth, abs=1e-3)


def test_a_point_snaps_to_the_handle_and_several_constraints_solve_together(limb):
    mesh, handles, d = limb
    lib = library(d)
    truth = {"bend": 0.6, "lift": 0.25}
    M = lib.blend(truth)
    a, b = int(handles[2].vertices[3]), int(handles[1].vertices[5])
    constraints = [Constraint("end", apply(M["end"], mesh.vertices[a][None])[0], point=mesh.vertices[a] + 1e-4),
                   Constraint("tip", apply(M["tip"], mesh.vertices[b][None])[0], vertex=b)]
    result = DragSearch(lib, mesh.vertices, handles).solve(constraints, energy={}, mode="converge",
                                                            order=lib.names)
    assert result.reached and result.weights == pytest.approx(truth, abs=1e-3)


def test_an_unreachable_target_gives_the_nearest_reachable_point_and_says_so(limb):
    mesh, handles, d = limb
    lib = PoseLibrary(d.centers)
    lib.create("bend")
    lib.step("bend", ["tip", "end"], rotate={"axis": Y, "angle": 60})
    v = int(handles[2].vertices[0])
    target = np.array([5.0, 0.0, 0.0])
    search = DragSearch(lib, mesh.vertices, handles)
    result = search.solve([Constraint("end", target, vertex=v)], energy={}, mode="converge")
    assert not result.reached and "not reachable" in result.message
    grid = np.linspace(*search.bounds, 3001)
    dist = [np.linalg.norm(apply(lib.blend({"bend": t})["end"], mesh.vertices[v][None])[0] - target) for t in grid]
    assert result.error <= min(dist) + 1e-6


def test_per_pose_bounds_hold_each_named_pose_and_leave_the_others_at_the_default(limb):
    mesh, handles, _ = limb
    truth = {"bend": 0.35, "lift": 0.8}
    lib, search, v, point = end_drag(limb, truth, ["bend", "lift"])
    target = [Constraint("end", point, vertex=v)]
    capped = search.solve(target, energy={}, mode="converge", order=["bend", "lift"],
                          bounds={"lift": (0.0, 0.5), "no_such_pose": (0.0, 0.1)})
    assert capped.weights["lift"] <= 0.5 + 1e-12 and 0.0 <= capped.weights["bend"] <= 1.0
    assert not capped.reached                                 # the cap, not the search, stops it
    free = DragSearch(lib, mesh.vertices, handles, bounds={"lift": None}).solve(
        target, energy={}, mode="converge", order=["bend", "lift"])
    assert free.reached and free.weights == pytest.approx(truth, abs=1e-3)
    for bad in ({"lift": (1.0, 0.0)}, {"lift": "wide"}, {3: (0.0, 1.0)}):
        with pytest.raises(PoseError) as err:
            search.solve(target, bounds=bad)
        assert err.value.code == "bad_argument"


def test_continuity_term_keeps_consecutive_solutions_close_on_a_moving_target(limb):
    mesh, handles, d = limb
    lib = library(d)
    lib.create("lift_too")  # a redundant pose makes the solution ambiguous
    lib.step("lift_too", ["tip", "end"], translate=(0.2, 0.1, 0.0))
    v = int(handles[2].vertices[0])
    search = DragSearch(lib, mesh.vertices, handles)

    def jumps(energy):
        weights, out = {}, []
        for s in np.linspace(0, 1, 15):
            target = apply(lib.blend({"bend": 0.5 * s, "lift": s}, lib.names)["end"], mesh.vertices[v][None])[0]
            r = search.solve([Constraint("end", target, vertex=v)], energy=energy, start=weights,
                             order=lib.names, mode="converge")
            if weights:
                out.append(max(abs(r.weights[p] - weights[p]) for p in lib.names))
            weights = r.weights
        return max(out)

    assert jumps({"last": 1e-3}) < jumps({})


def test_a_pose_that_moves_no_constrained_handle_keeps_its_weight_whatever_the_energy(limb):
    mesh, handles, d = limb
    lib = library(d)
    lib.create("wave")  # moves only the base, which is not constrained
    lib.step("wave", ["base"], translate=(0.0, 0.0, -0.1))
    v = int(handles[2].vertices[0])
    search = DragSearch(lib, mesh.vertices, handles)
    at_rest = [Constraint("end", mesh.vertices[v], vertex=v)]
    for energy in ({}, {"one_minus_sum": 1e-2}, {"sum": 1e-2}, {"example": 1e-2}):
        r = search.solve(at_rest, energy=energy, mode="converge", start={"wave": 0.3})
        assert r.weights["wave"] == 0.3 and sorted(r.moved) == ["bend", "lift"]
    free = search.solve(at_rest, energy={}, mode="converge")
    kept = search.solve(at_rest, energy={"one_minus_sum": 1e-2}, mode="converge")
    assert abs(sum(free.weights.values())) < 1e-6
    assert sum(kept.weights.values()) > 0.1 and kept.weights["wave"] == 0.0  # term (2) acts on the free poses


def test_one_pass_mode_improves_and_warm_starts_continue(limb):
    lib, search, v, target = end_drag(limb, {"bend": 0.77, "lift": 0.4})
    c = [Constraint("end", target, vertex=v)]
    first = search.solve(c, energy={}, mode="step")
    second = search.solve(c, energy={}, mode="step", start=first.weights, order=first.order)
    assert first.passes == 1 and second.error <= first.error


def test_pose_space_energy_matches_the_deformed_mesh_handle_points(limb):
    mesh, handles, d = limb
    lib = library(d)
    v = int(handles[2].vertices[0])
    target = np.array([0.3, 0.1, 0.4])
    r = DragSearch(lib, mesh.vertices, handles).solve([Constraint("end", target, vertex=v)], mode="converge")
    P = d.deform(lib.blend(r.weights, r.order))
    assert np.linalg.norm(P[v] - r.points[0]) < 0.01 * mesh.bbox_diagonal


@pytest.mark.parametrize("call, code", [
    (lambda lib, s, v: lib.step("bend", ["nope"], translate=(1, 0, 0)), "unknown_handle"),
    (lambda lib, s, v: lib.blend({"nope": 1.0}), "unknown_pose"),
    (lambda lib, s, v: lib.blend({"bend": float("nan")}), "pose_bad_weights"),
    (lambda lib, s, v: lib.step("bend", ["tip"], rotate={"axis": (0, 0, 0), "angle": 10}), "pose_zero_axis"),
    (lambda lib, s, v: lib.create("bend"), "pose_exists"),
    (lambda lib, s, v: s.solve([Constraint("end", (np.nan, 0, 0), vertex=v)]), "constraint_bad_target"),
    (lambda lib, s, v: s.solve([Constraint("nope", (0, 0, 0), vertex=v)]), "unknown_handle"),
    (lambda lib, s, v: s.solve([Constraint("end", (0, 0, 0), vertex=int(s.handles["base"].vertices[0]))]), "constraint_vertex_not_in_handle"),
    (lambda lib, s, v: s.solve([Constraint("end", (0, 0, 0), vertex=v)], energy={"bogus": 1}), "bad_energy"),
    (lambda lib, s, v: s.solve([]), "constraint_missing"),
])
def test_bad_input_raises_coded_errors(limb, call, code):
    mesh, handles, d = limb
    lib = library(d)
    search = DragSearch(lib, mesh.vertices, handles)
    with pytest.raises(PoseError) as err:
        call(lib, search, int(handles[2].vertices[0]))
    assert err.value.code == code


def test_an_empty_pose_library_is_a_coded_error(limb):
    mesh, handles, d = limb
    search = DragSearch(PoseLibrary(d.centers), mesh.vertices, handles)
    with pytest.raises(PoseError) as err:
        search.solve([Constraint("end", (0, 0, 0), vertex=int(handles[2].vertices[0]))])
    assert err.value.code == "pose_library_empty"


@pytest.fixture(scope="module")
def smpl():
    """The SMPL man with hand, foot and head handles and poses ``arm_raise`` and ``knee_bend``."""
    from engine.core.rigging.handles import Handle
    from engine.core.geometry.mesh import Mesh
    from tests.helpers import shared_mesh_path

    mesh = Mesh.load(shared_mesh_path("human-smpl-man.obj"))
    V = mesh.vertices
    handles = [Handle("hand", np.flatnonzero(V[:, 0] > 0.75), center=(0.18, 1.43, -0.02)),
               Handle("foot", np.flatnonzero((V[:, 1] < 0.12) & (V[:, 0] > 0)), center=(0.1, 0.5, 0.0)),
               Handle("other_foot", np.flatnonzero((V[:, 1] < 0.12) & (V[:, 0] < 0))),
               Handle("head", np.flatnonzero(V[:, 1] > 1.6))]
    lib = PoseLibrary({h.name: h.center_in(V) for h in handles})
    lib.create("arm_raise")
    lib.step("arm_raise", ["hand"], rotate={"axis": (0, 0, 1), "angle": 90})
    lib.create("knee_bend")
    lib.step("knee_bend", ["foot"], rotate={"axis": (1, 0, 0), "angle": 60})
    return mesh, handles, lib


def test_on_smpl_a_hand_drag_leaves_the_knee_and_a_foot_drag_leaves_the_arm_exactly(smpl):
    mesh, handles, lib = smpl
    search = DragSearch(lib, mesh.vertices, handles)
    hand, foot = (int(h.vertices[0]) for h in handles[:2])
    raised = lib.blend({"arm_raise": 0.6})["hand"]
    target = apply(raised, mesh.vertices[hand:hand + 1])[0]
    start = {"arm_raise": 0.1, "knee_bend": 0.25}
    for mode in ("step", "converge", "settle"):
        r = search.solve([Constraint("hand", target, vertex=hand)], mode=mode, start=start)
        assert r.weights["knee_bend"] == 0.25 and r.moved == ["arm_raise"]
    assert r.reached and r.weights["arm_raise"] == pytest.approx(0.6, abs=1e-3)
    bent = apply(lib.blend({"knee_bend": 0.5})["foot"], mesh.vertices[foot:foot + 1])[0]
    r = search.solve([Constraint("foot", bent, vertex=foot)], mode="converge", start=start)
    assert r.weights["arm_raise"] == 0.1 and r.moved == ["knee_bend"] and r.reached


def test_on_smpl_an_unreachable_target_stays_within_the_bounds(smpl):
    mesh, handles, lib = smpl
    search = DragSearch(lib, mesh.vertices, handles)
    hand = int(handles[0].vertices[0])
    far = mesh.vertices[hand] + (0.0, 3.0, 0.0)
    bounded = search.solve([Constraint("hand", far, vertex=hand)], mode="converge")
    assert 0.0 <= bounded.weights["arm_raise"] <= 1.0 and not bounded.reached and bounded.error > 1.0
    unbounded = search.solve([Constraint("hand", far, vertex=hand)], mode="converge", bounds=None)
    assert unbounded.error <= bounded.error
    lo = search.solve([Constraint("hand", far, vertex=hand)], mode="converge", bounds=(-0.2, 0.3))
    assert -0.2 <= lo.weights["arm_raise"] <= 0.3
    with pytest.raises(PoseError) as err:
        search.solve([Constraint("hand", far, vertex=hand)], bounds=(1.0, 0.0))
    assert err.value.code == "bad_argument"


@pytest.mark.serial
def test_settle_reaches_the_converge_error_within_its_budget(smpl):
    mesh, handles, lib = smpl
    search = DragSearch(lib, mesh.vertices, handles)
    hand = int(handles[0].vertices[0])
    target = apply(lib.blend({"arm_raise": 0.83})["hand"], mesh.vertices[hand:hand + 1])[0]
    drag = [Constraint("hand", target, vertex=hand)]
    search.solve(drag, mode="settle")  # compile
    converged = search.solve(drag, mode="converge")
    one_pass = search.solve(drag, mode="step")
    settled = search.solve(drag, mode="settle", budget_ms=50)
    assert settled.seconds <= 0.05 + 0.02 and settled.passes >= 1
    assert settled.error <= max(1.01 * converged.error, 1e-6) < one_pass.error


def test_a_chain_drag_changes_only_its_poses_and_widens_tier_by_tier(limb):
    mesh = limb[0]
    lib, search, v, target = end_drag(limb, {"bend": 0.35, "lift": 0.8})
    held = search.solve([Constraint("end", target, vertex=v)], mode="converge", poses=["bend"], start={"lift": 0.1})
    assert held.moved == ["bend"] and held.weights["lift"] == 0.1 and not held.reached
    widened = search.solve([Constraint("end", target, vertex=v)], mode="step", poses=[["bend"], ["lift"]])
    assert widened.reached and widened.moved == ["bend", "lift"] and widened.order == lib.names
    first = search.solve([Constraint("end", apply(lib.blend({"bend": 0.4})["end"], mesh.vertices[v][None])[0],
                                     vertex=v)], mode="step", poses=[["bend"], ["lift"]])
    assert first.reached and first.moved == ["bend"] and first.weights["lift"] == 0.0
    with pytest.raises(PoseError) as err:
        search.solve([Constraint("end", target, vertex=v)], poses=["nope"])
    assert err.value.code == "unknown_pose"


def test_chain_poses_unite_the_tiers_of_the_dragged_handles():
    from engine.core.poses.posespace import chain_poses

    chains = {"hand": [["elbow"], ["spine"]], "foot": [["knee"]]}
    assert chain_poses(chains, ["hand", "foot", "hand"]) == [["elbow", "knee"], ["spine"]]
    assert chain_poses(chains, ["hand", "prop"]) is None and chain_poses(None, ["hand"]) is None
