import threading

import numpy as np
import pytest

from engine.core.motion.animation import Track, animate, snapped
from engine.core.motion.gait import walk
from engine.errors import Cancelled
from engine.core.rigging.characters import biped
from engine.core.deformation.deformer import Deformer
from engine.core.geometry.shapes import tube
from engine.errors import ArgumentError
from engine.core.rigging.handles import Handle
from engine.core.geometry.mesh import Mesh
from engine.core.motion.paths import Path
from engine.core.poses.library import PoseLibrary
from engine.core.poses.transforms import rotation_matrix
from tests.helpers import shared_mesh_path


@pytest.fixture(scope="module")
def character():
    return biped()


@pytest.fixture(scope="module")
def walker(character):
    c = character
    return Deformer(c.mesh, [c.handle("left_foot"), c.handle("right_foot"), c.handle("pelvis")])


def test_polyline_path_is_parameterised_by_arc_length():
    path = Path([[0, 0, 0], [1, 0, 0], [1, 3, 0]])
    assert path.length == pytest.approx(4.0)
    assert np.allclose(path.at([0.25, 0.5, 1.0]), [[1, 0, 0], [1, 1, 0], [1, 3, 0]])


def test_catmull_rom_passes_through_its_control_points_and_eases():
    pts = np.array([[0, 0, 0], [1, 1, 0], [2, 0, 0], [3, 1, 0]], float)
    path = Path(pts, kind="catmull-rom", ease="in-out")
    dense = path.at(np.linspace(0, 1, 2001))
    assert all(np.linalg.norm(dense - p, axis=1).min() < 2e-3 for p in pts)
    steps = np.linalg.norm(np.diff(path.at(np.linspace(0, 1, 101)), axis=0), axis=1)
    assert steps[0] < 0.2 * steps[50] and steps[-1] < 0.2 * steps[50]  # slow in, slow out


@pytest.mark.parametrize("kwargs, code", [({"points": [[0, 0, 0]]}, "path_bad_points"),
                                          ({"points": [[0, 0, 0], [1, 0, np.nan]]}, "path_bad_points"),
                                          ({"points": [[0, 0, 0], [1, 0, 0]], "kind": "bezier"}, "path_bad_kind")])
def test_bad_paths_raise_coded_errors(kwargs, code):
    with pytest.raises(ArgumentError) as err:
        Path(**kwargs)
    assert err.value.code == code


def test_direct_track_moves_the_handle_along_its_path():
    mesh = tube()
    z = mesh.vertices[:, 2]
    base, tip = Handle("base", np.flatnonzero(z < -0.4)), Handle("tip", np.flatnonzero(z > 0.4))
    d = Deformer(mesh, [base, tip])
    v = int(tip.vertices[0])
    p0 = mesh.vertices[v]
    track = Track("tip", v, Path([p0, p0 + (0.3, 0, 0), p0 + (0.3, 0.3, 0)]), start=0.0, end=1.0)
    anim = animate(d, [track], duration=1.0, fps=20, mode="direct")
    assert anim.vertices.shape == (21, mesh.n_vertices, 3)
    assert anim.errors.max() < 1e-3 * mesh.bbox_diagonal
    assert np.allclose(anim.points[-1, 0], p0 + (0.3, 0.3, 0), atol=1e-3)


def test_pose_space_track_follows_a_reachable_path_through_the_example_poses():
    mesh = tube()
    z = mesh.vertices[:, 2]
    handles = [Handle("base", np.flatnonzero(z < -0.4)), Handle("tip", np.flatnonzero(z > 0.3), center=(0, 0, 0))]
    d = Deformer(mesh, handles)
    lib = PoseLibrary(d.centers)
    lib.create("bend")
    lib.step("bend", ["tip"], rotate={"axis": (0, 1, 0), "angle": 80})
    v = int(handles[1].vertices[0])
    arc = [lib.blend({"bend": s})["tip"] @ np.r_[mesh.vertices[v], 1] for s in np.linspace(0, 1, 9)]
    track = Track("tip", v, Path(np.array(arc)[:, :3], kind="catmull-rom"))
    anim = animate(d, [track], duration=1.0, fps=24, mode="pose", library=lib)
    assert anim.errors.max() < 5e-3 * mesh.bbox_diagonal
    bend = [w["bend"] for w in anim.weights]
    assert bend[0] == pytest.approx(0, abs=0.01) and bend[-1] == pytest.approx(1, abs=0.01)
    assert np.all(np.diff(bend) > -1e-3)  # continuity: no jumping back and forth


def walk_checks(anim, rest_diagonal):
    assert np.isfinite(anim.vertices).all()
    extent = np.linalg.norm(np.ptp(anim.vertices, axis=1), axis=1)
    assert extent.max() < 2.0 * rest_diagonal
    assert anim.max_foot_slide <= 0.01 * anim.leg_length
    assert anim.max_foot_error <= 0.01 * anim.leg_length


def test_character_walks_four_steps_down_a_10_degree_slope(character, walker):
    anim = walk(walker, "left_foot", "right_foot", steps=4, slope_deg=10.0, root="pelvis")
    walk_checks(anim, character.mesh.bbox_diagonal)
    up = np.array([0, 1, 0])
    start, end = anim.points[0].mean(axis=0), anim.points[-1].mean(axis=0)
    travel = end - start
    assert travel[2] > 3 * 0.45 * anim.leg_length * 0.9           # forward (+z) by about the steps
    assert travel @ up == pytest.approx(-np.tan(np.radians(10)) * travel[2], rel=0.05)  # down the slope
    assert anim.stance.all(axis=1).any() and (~anim.stance).any()  # double support and swings
    assert (anim.points[:, :, 1] - anim.targets[:, :, 1]).max() < 0.01 * anim.leg_length


def test_walk_follows_a_height_function_and_a_curved_path(character, walker):
    bumps = lambda P: 0.05 * np.sin(3 * P[:, 2])  # noqa: E731
    route = Path([[0, 0, 0], [0, 0, 0.8], [0.5, 0, 1.5]], kind="catmull-rom")
    anim = walk(walker, "left_foot", "right_foot", steps=4, ground=bumps, path=route, root="pelvis")
    walk_checks(anim, character.mesh.bbox_diagonal)
    assert anim.points[-1, :, 0].mean() > anim.points[0, :, 0].mean() + 0.1  # turned towards +x


def test_walk_in_pose_space_mode_uses_the_example_poses(character):
    c = character
    d = Deformer(c.mesh, c.handles)
    lib = PoseLibrary.from_steps(c.poses, d.centers)
    anim = walk(d, "left_foot", "right_foot", steps=2, slope_deg=5.0, mode="pose", library=lib)
    assert np.isfinite(anim.vertices).all()
    steps = [w["left_step"] for w in anim.weights], [w["right_step"] for w in anim.weights]
    assert max(steps[0]) > 0.1 and max(steps[1]) > 0.1        # both step poses get used
    assert np.median(anim.errors) < 0.1 * anim.leg_length


@pytest.mark.parametrize("name", ["human-smpl-man.obj", "armadillo-odedstein-14k.obj"])
def test_walk_runs_on_real_bipeds_given_only_their_foot_handles(name):
    from engine.core.rigging import selection

    mesh = Mesh.load(shared_mesh_path(name))
    V = mesh.vertices
    low = V[:, 1].min() + 0.08 * np.ptp(V[:, 1])
    lo, hi = V.min(axis=0), V.max(axis=0)
    left = selection.box(mesh, [0.0, lo[1] - 1, lo[2] - 1], [hi[0] + 1, low, hi[2] + 1])
    right = selection.box(mesh, [lo[0] - 1, lo[1] - 1, lo[2] - 1], [0.0, low, hi[2] + 1])
    d = Deformer(mesh, [Handle("left_foot", left), Handle("right_foot", right)])
    anim = walk(d, "left_foot", "right_foot", steps=4, slope_deg=10.0)
    walk_checks(anim, mesh.bbox_diagonal)


def test_walk_reports_progress_and_can_be_cancelled(walker):
    seen = []
    walk(walker, "left_foot", "right_foot", steps=1, progress=lambda f, i, m: seen.append(f))
    assert seen[-1] == pytest.approx(1.0) and np.all(np.diff(seen) > 0)
    stop = threading.Event()

    def stop_at_five(fraction, frame, message):
        if frame == 5:
            stop.set()

    with pytest.raises(Cancelled) as err:
        walk(walker, "left_foot", "right_foot", steps=4, progress=stop_at_five, cancel=stop)
    assert err.value.code == "cancelled"


@pytest.mark.parametrize("kwargs, code", [
    ({"steps": 0}, "walk_bad_steps"),
    ({"stance": 0.3}, "walk_bad_stance"),
    ({"cadence": 0}, "walk_bad_cadence"),
    ({"fps": 1e9}, "animation_bad_timing"),           # not gigabytes of frames
    ({"slope_deg": float("nan")}, "walk_bad_slope"),
    ({"step_length": -1}, "walk_bad_gait"),
    ({"direction": (0, 1, 0)}, "walk_bad_direction"),
    ({"left_foot": "tail"}, "unknown_handle"),
    ({"mode": "pose"}, "pose_library_empty"),
    ({"mode": "teleport"}, "animation_bad_mode"),
    ({"steps": 3, "in_place": True}, "walk_bad_steps"),
    ({"in_place": True, "slope_deg": 5.0}, "walk_in_place_conflict"),
    ({"crouch": -0.1}, "walk_bad_gait"),
    ({"leg_length": 0.0}, "walk_bad_gait"),
    ({"swing_knee": float("nan")}, "walk_bad_gait"),
    ({"swing_knee": -5.0}, "walk_bad_gait"),
    ({"swing_knee": 30.0}, "walk_bad_gait"),          # no joints to measure the knee with
    ({"joints": {"left_hip": [0, 0, 0]}}, "walk_bad_joints"),
    ({"hold": {"arms_down": 1.0}}, "pose_library_empty"),
    ({"handles": ["tail"]}, "unknown_handle"),
])
def test_bad_walk_arguments_raise_coded_errors(walker, kwargs, code):
    args = {"left_foot": "left_foot", "right_foot": "right_foot", **kwargs}
    with pytest.raises(ArgumentError) as err:
        walk(walker, args.pop("left_foot"), args.pop("right_foot"), **args)
    assert err.value.code == code


def test_heel_off_on_a_slope_is_a_rotation_about_the_toe(walker):
    from engine.core.motion.gait import _GroundFrame, checked_layout
    from engine.core.poses.transforms import rotation_matrix

    frame = _GroundFrame(walker, "left_foot", "right_foot", *checked_layout(
        [h.name for h in walker.handles], "left_foot", "right_foot"), "pelvis")
    downhill = np.stack([rotation_matrix(np.cross(frame.forward, frame.up), np.radians(30))] * 3)
    sole = np.zeros((3, 3))
    targets, rotations = frame.heel_off(0, sole, downhill, np.array([0.0, 0.02, 0.05]))
    np.testing.assert_allclose(rotations @ rotations.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)
    rocker = lambda R, t: R @ frame.toe_rockers[0] + t           # noqa: E731  the toe stays where it was
    for i in range(3):
        np.testing.assert_allclose(rocker(rotations[i], targets[i]), rocker(downhill[i], sole[i]), atol=1e-12)


def test_a_snap_puts_two_constraints_on_their_targets_and_a_share_goes_part_way():
    """The correction after a pose search: sole and toe of a foot land on their targets; half a
    share turns half the angle and moves the mean half the way."""
    rest = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.2]])
    blend = np.eye(4)
    blend[:3, 3] = [0.1, 0.0, 0.0]
    turn = rotation_matrix(np.array([1.0, 0.0, 0.0]), np.radians(-30.0))
    targets = rest @ turn.T + [0.0, 0.05, 0.3]
    T = snapped(blend, rest, targets)
    np.testing.assert_allclose(rest @ T[:3, :3].T + T[:3, 3], targets, atol=1e-12)
    half = snapped(blend, rest, targets, 0.5)
    moved = rest @ half[:3, :3].T + half[:3, 3]
    np.testing.assert_allclose(moved.mean(axis=0), 0.5 * (targets.mean(axis=0) + (rest + [0.1, 0, 0]).mean(axis=0)), atol=1e-12)
    angle = np.degrees(np.arccos(np.clip(np.trace(half[:3, :3]) * 0.5 - 0.5, -1, 1)))
    assert angle == pytest.approx(15.0, abs=1e-9)
    np.testing.assert_allclose(snapped(blend, rest, targets, 0.0), blend, atol=1e-12)


def test_a_rotation_between_opposite_directions_is_half_a_turn():
    from engine.core.poses.transforms import rotation_between

    a = np.array([[1.0, 0.0, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 2.0]])
    R = rotation_between(a, -a)
    moved = np.einsum("nij,nj->ni", R, a)
    np.testing.assert_allclose(moved, -a, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
