"""The drag search in pose space: weights recovered, targets reached, the four energy terms, warm starts."""

import numpy as np
import pytest

from engine.core.poses import PoseLibrary
from engine.core.posespace import Constraint, DragSearch
from engine.errors import PoseError
from tests.core.limb import Y, library
from tests.helpers import apply


def test_known_weights_are_recovered_and_the_target_reached(limb):
    mesh, handles, d = limb
    lib = library(d)
    truth = {"bend": 0.35, "lift": 0.8}
    order = ["bend", "lift"]
    M = lib.blend(truth, order)
    v = int(handles[2].vertices[0])
    target = apply(M["end"], mesh.vertices[v][None])[0]
    search = DragSearch(lib, mesh.vertices, handles)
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


def test_one_minus_sum_term_keeps_the_weight_sum_near_one(limb):
    mesh, handles, d = limb
    lib = library(d)
    lib.create("wave")  # moves only the base, which is not constrained
    lib.step("wave", ["base"], translate=(0.0, 0.0, -0.1))
    v = int(handles[2].vertices[0])
    search = DragSearch(lib, mesh.vertices, handles)
    at_rest = [Constraint("end", mesh.vertices[v], vertex=v)]
    free = search.solve(at_rest, energy={}, mode="converge")
    kept = search.solve(at_rest, energy={"one_minus_sum": 1e-2}, mode="converge")
    assert abs(sum(free.weights.values())) < 1e-6
    assert sum(kept.weights.values()) == pytest.approx(1.0, abs=1e-3)
    assert kept.reached


def test_one_pass_mode_improves_and_warm_starts_continue(limb):
    mesh, handles, d = limb
    lib = library(d)
    v = int(handles[2].vertices[0])
    target = apply(lib.blend({"bend": 0.77, "lift": 0.4})["end"], mesh.vertices[v][None])[0]
    search = DragSearch(lib, mesh.vertices, handles)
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
