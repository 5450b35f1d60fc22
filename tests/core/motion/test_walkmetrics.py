"""Walk metrics: edge strain, folded faces and carried joints, read from vertices alone."""

import numpy as np
import pytest

from engine.core.motion import walkmetrics
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.shapes import tube
from engine.core.poses.transforms import rotation_matrix
from engine.core.rigging.handles import Handle
from tests.helpers import grid


def rigidly_moved(V, angle=0.7, shift=(0.3, -0.2, 1.0)):
    return V @ rotation_matrix(np.array([1.0, 2.0, 3.0]) / np.sqrt(14), angle).T + shift


def test_rigid_motion_has_no_strain_and_no_folds():
    mesh = tube()
    frames = np.stack([mesh.vertices, rigidly_moved(mesh.vertices)])
    np.testing.assert_allclose(walkmetrics.edge_strain(mesh, frames), 0.0, atol=1e-9)
    assert (walkmetrics.folded_faces(mesh, frames) == 0).all()


def test_uniform_stretch_strains_every_edge_alike():
    mesh = tube()
    stretched = 1.1 * mesh.vertices[None]
    assert walkmetrics.edge_strain(mesh, stretched)[0] == pytest.approx(0.1)
    assert walkmetrics.edge_strain(mesh, stretched, percentile=50.0)[0] == pytest.approx(0.1)


def test_a_vertex_pushed_past_its_neighbours_folds_its_faces():
    V, F = grid(n=8, size=1.0)
    mesh = Mesh(V, F)
    folded = V.copy()
    centre = 3 * 8 + 3
    folded[centre, 0] += 2.5 / 7          # across two columns of the grid
    counts = walkmetrics.folded_faces(mesh, np.stack([V, folded]))
    assert counts[0] == 0 and counts[1] > 0
    creased = Mesh(folded, F)                 # folded at rest: not the deformation's doing
    assert walkmetrics.folded_faces(creased, folded[None])[0] == 0


def test_carried_points_follow_a_rigid_motion_exactly():
    mesh = tube()
    points = np.array([[0.0, 0.0, 0.2], [0.05, 0.0, -0.3]])
    moved = rigidly_moved(mesh.vertices)
    carried = walkmetrics.carried_points(mesh.vertices, moved[None], points)
    np.testing.assert_allclose(carried[0], rigidly_moved(points), atol=1e-9)
    hip, knee, ankle = np.array([0, 0, 0.4]), np.array([0, 0, 0.0]), np.array([0, 0, -0.4])
    assert walkmetrics.knee_angles(mesh.vertices, moved[None], hip, knee, ankle)[0] == pytest.approx(0, abs=1e-6)


def _box_leg(n=4):
    """A leg of two boxes, thigh over shin, meeting at the knee (origin); ``n`` vertices a side."""
    side = np.linspace(-0.05, 0.05, n)
    box = np.stack(np.meshgrid(side, side, np.linspace(0.0, 0.4, 3 * n)), axis=-1).reshape(-1, 3)
    return np.concatenate([box, box * (1, 1, -1)]), np.arange(len(box)), len(box) + np.arange(len(box))


@pytest.mark.parametrize("bend", [20.0, 65.0])
def test_knee_angles_read_the_turn_between_thigh_and_shin(bend):
    rest, thigh, shin = _box_leg()
    bent = rest.copy()
    bent[shin] = rest[shin] @ rotation_matrix(np.array([1.0, 0.0, 0.0]), np.radians(bend)).T
    frames = rigidly_moved(np.stack([rest, bent]))
    hip, knee, ankle = np.array([0, 0, 0.4]), np.zeros(3), np.array([0, 0, -0.4])
    named = walkmetrics.knee_angles(rest, frames, hip, knee, ankle, thigh=thigh, shin=shin)
    np.testing.assert_allclose(named, [0.0, bend], atol=1e-4)
    by_bones = walkmetrics.knee_angles(rest, frames, hip, knee, ankle)     # markers at the bones' middles
    np.testing.assert_allclose(by_bones, [0.0, bend], atol=1e-4)


def test_a_leg_handle_along_a_line_gives_way_to_the_bones_markers():
    """A low-poly thigh handle of two vertices leaves a turn about their line free, and a fit
    to them alone misreads the knee: it is then read from the vertices at the bone's middle."""
    rest, thigh, shin = _box_leg()
    bent = rest.copy()
    bent[shin] = rest[shin] @ rotation_matrix(np.array([1.0, 0.0, 0.0]), np.radians(40.0)).T
    moved = rigidly_moved(bent[None], angle=1.1)
    side = rest[thigh]
    pair = thigh[[np.argmin(np.abs(side[:, 2] - 0.2) + side[:, 0] + side[:, 1]),
                  np.argmin(np.abs(side[:, 2] - 0.2) - side[:, 0] + side[:, 1])]]   # across the thigh
    joints = {"left_hip": np.array([0, 0, 0.4]), "left_knee": np.zeros(3), "left_ankle": np.array([0, 0, -0.4])}
    handles = [Handle("left_thigh", pair), Handle("left_shin", shin)]
    assert walkmetrics.leg_knee_angles(rest, moved, joints, "left", handles)[0] == pytest.approx(40.0, abs=1e-3)
    alone = walkmetrics.knee_angles(rest, moved, *joints.values(), thigh=pair, shin=shin)[0]
    assert abs(alone - 40.0) > 1.0


def test_mid_swing_frames_are_the_middles_of_unplanted_runs():
    planted = np.array([1, 0, 0, 0, 1, 1, 0, 0, 1], dtype=bool)
    assert walkmetrics.mid_swing_frames(planted).tolist() == [2, 6]


def _two_touching_tubes():
    t = tube(radius=0.1, height=1.0)
    beside = t.vertices + (0.2005, 0.0, 0.0)    # 0.5 mm apart at the side
    return Mesh(np.vstack([t.vertices, beside]), np.vstack([t.faces, t.faces + len(t.vertices)])), len(t.vertices)


def test_shell_left_behind_travels_zero_and_a_carried_one_travels_as_the_body():
    mesh, n = _two_touching_tubes()
    together = np.stack([mesh.vertices, mesh.vertices + (0.0, 0.0, 1.0)])
    behind = together.copy()
    behind[1, n:] = mesh.vertices[n:]
    assert np.allclose(walkmetrics.shell_travel(mesh, together), 1.0)
    travel = walkmetrics.shell_travel(mesh, behind)
    assert travel[mesh.component_labels[n]] == 0.0 and travel[mesh.component_labels[0]] > 0.9


def test_contact_gap_grows_only_when_touching_shells_part():
    mesh, n = _two_touching_tubes()
    pairs = walkmetrics.contact_pairs(mesh, 0.002)
    labels = mesh.component_labels
    assert len(pairs) and (labels[pairs[:, 0]] != labels[pairs[:, 1]]).all()
    together = np.stack([mesh.vertices, mesh.vertices + (0.0, 0.0, 1.0)])
    parted = together.copy()
    parted[1, n:] += (0.05, 0.0, 0.0)
    assert walkmetrics.contact_gap(mesh, together, pairs) < 1e-12
    assert abs(walkmetrics.contact_gap(mesh, parted, pairs) - 0.05) < 1e-3
