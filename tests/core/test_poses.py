import numpy as np
import pytest

from engine.core.deformer import Deformer
from engine.core.shapes import tube
from engine.errors import PoseError
from engine.core.handles import Handle
from engine.core.poses import PoseLibrary
from engine.core.posespace import Constraint, DragSearch
from engine.core.transforms import Transform

Y = (0.0, 1.0, 0.0)


@pytest.fixture(scope="module")
def limb():
    """A tube along z with a fixed base, a free joint zone at z = 0 and a rigid tip half."""
    mesh = tube(radius=0.08, height=1.0, resolution=24, split=40)
    z = mesh.vertices[:, 2]
    handles = [Handle("base", np.flatnonzero(z < -0.35)),
               Handle("tip", np.flatnonzero(z > 0.1), center=(0.0, 0.0, 0.0)),
               Handle("end", np.flatnonzero(z > 0.45))]
    return mesh, handles, Deformer(mesh, handles)


def library(deformer):
    lib = PoseLibrary(deformer.centers)
    lib.create("bend")
    lib.step("bend", ["tip", "end"], rotate={"axis": Y, "angle": 60})
    lib.create("lift")
    lib.step("lift", ["tip", "end"], translate=(0.2, 0.1, 0.0))
    return lib


def apply(M, P):
    return P @ M[:3, :3].T + M[:3, 3]


def test_transform_scaled_scales_angle_and_translation():
    T = Transform(axis=(0, 0, 2), angle=90, center=(1, 0, 0), translation=(0, 0, 4))
    half = T.scaled(0.5)
    assert half.angle == 45 and np.allclose(half.translation, (0, 0, 2)) and np.allclose(half.axis, (0, 0, 1))
    M = T.matrix()
    assert np.allclose(apply(M, np.array([[1.0, 0, 0]])), [[1, 0, 4]])  # the centre only translates
    assert np.allclose(apply(M, np.array([[2.0, 0, 0]])), [[1, 1, 4]])


def test_poses_do_not_commute(limb):
    mesh, handles, d = limb
    lib = library(d)
    forward = lib.blend({"bend": 1, "lift": 1}, order=["bend", "lift"])
    backward = lib.blend({"bend": 1, "lift": 1}, order=["lift", "bend"])
    assert not np.allclose(forward["end"], backward["end"])
    gap = np.abs(d.deform(forward) - d.deform(backward)).max()
    assert gap > 0.05 * mesh.bbox_diagonal


def test_fractional_transforms_keep_limb_length_where_linear_interpolation_shortens_it(limb):
    mesh, handles, d = limb
    lib = PoseLibrary(d.centers)
    lib.create("fold")
    lib.step("fold", ["tip", "end"], rotate={"axis": Y, "angle": 150})
    end = handles[2].vertices
    joint = np.zeros(3)

    def reach(P):
        return np.linalg.norm(P[end].mean(axis=0) - joint)

    rest, full = mesh.vertices, d.deform(lib.blend({"fold": 1.0}))
    linear = 0.5 * (rest + full)
    blended = d.deform(lib.blend({"fold": 0.5}))
    assert reach(linear) < 0.5 * reach(rest)          # the chord of 150 degrees: cos(75) ~ 0.26
    assert reach(blended) == pytest.approx(reach(rest), rel=0.02)


def test_semi_rigid_weights_change_the_blended_pose(limb):
    mesh, handles, d = limb
    lib = library(d)
    z = mesh.vertices[:, 2]
    tip = handles[1].vertices
    graded = Handle("tip", tip, weights=np.clip((z[tip] - 0.1) / 0.3, 0, 1), center=(0, 0, 0))
    soft = Deformer(mesh, [handles[0], graded, handles[2]])
    M = lib.blend({"bend": 1.0})
    assert np.abs(soft.deform(M) - d.deform(M)).max() > 1e-3 * mesh.bbox_diagonal


def test_multi_handle_steps_rotate_about_the_first_handles_centre(limb):
    mesh, handles, d = limb
    lib = PoseLibrary(d.centers)
    lib.create("p")
    lib.step("p", ["end", "tip"], rotate={"axis": Y, "angle": 90})
    M = lib.blend({"p": 1})
    centre = d.centers["end"]
    assert np.allclose(apply(M["tip"], centre[None]), centre[None])   # the first centre is fixed
    assert np.allclose(M["tip"], M["end"])
    assert not np.allclose(apply(M["tip"], d.centers["tip"][None]), d.centers["tip"][None])


def test_undo_removes_the_last_step(limb):
    _, _, d = limb
    lib = library(d)
    lib.step("bend", ["end"], translate=(1, 0, 0))
    before = lib.blend({"bend": 1})["end"]
    lib.undo("bend")
    assert not np.allclose(lib.blend({"bend": 1})["end"], before)
    lib.undo("bend")
    with pytest.raises(PoseError) as err:
        lib.undo("bend")
    assert err.value.code == "pose_nothing_to_undo"


def test_library_round_trips_through_plain_data(limb):
    _, _, d = limb
    lib = library(d)
    again = PoseLibrary.from_dict(lib.to_dict(), d.centers)
    assert again.names == lib.names
    w = {"bend": 0.3, "lift": 1.7}
    assert all(np.allclose(lib.blend(w)[h], again.blend(w)[h]) for h in lib.blend(w))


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
