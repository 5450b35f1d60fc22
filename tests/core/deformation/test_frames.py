"""Per-vertex frames: orthonormal, rotation-equivariant, and the one-pass rotation equals the two-step one."""

import numpy as np
import pytest

from engine.core.deformation.frames import FrameBuilder, to_global, to_local
from engine.core.geometry.mesh import Mesh
from engine.core.poses.transforms import Transform
from tests.helpers import shared_mesh_path


@pytest.fixture(scope="module")
def knight():
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    return mesh, FrameBuilder(mesh.faces, mesh.n_vertices, mesh.vertices)


def area_weighted_normals(V, F):
    """Reference vertex normals: the sum of the unnormalised face normals around each vertex."""
    face = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], face)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


def test_frames_are_right_handed_orthonormal_with_the_area_weighted_normal(knight):
    mesh, builder = knight
    t, b, n = builder.frames(mesh.vertices)
    R = np.stack([t, b, n], axis=2)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(n, area_weighted_normals(mesh.vertices, mesh.faces), atol=1e-12)


def test_the_tangent_points_along_the_chosen_neighbours_edge(knight):
    mesh, builder = knight
    V = mesh.vertices
    t, _, n = builder.frames(V)
    edge = V[builder.neighbour] - V
    tangential = edge - np.einsum("ij,ij->i", edge, n)[:, None] * n
    np.testing.assert_allclose(t, tangential / np.linalg.norm(tangential, axis=1, keepdims=True), atol=1e-12)


@pytest.mark.parametrize("angle, axis", [(37.0, (1, 2, 3)), (179.0, (0, 0, 1)), (-90.0, (1, 0, 0))])
def test_frames_rotate_with_the_mesh(knight, angle, axis):
    mesh, builder = knight
    M = Transform(axis=axis, angle=angle, center=(0.3, 0.1, -0.2), translation=(1.0, -2.0, 0.5)).matrix()
    moved = mesh.vertices @ M[:3, :3].T + M[:3, 3]
    for rest, turned in zip(builder.frames(mesh.vertices), builder.frames(moved)):
        np.testing.assert_allclose(turned, rest @ M[:3, :3].T, atol=1e-10)


def test_local_coordinates_round_trip_and_rotate_equals_to_global_of_frames(knight):
    mesh, builder = knight
    rng = np.random.default_rng(1)
    delta = rng.normal(size=(mesh.n_vertices, 3))
    frames = builder.frames(mesh.vertices)
    local = to_local(delta, frames)
    np.testing.assert_allclose(to_global(local, frames), delta, atol=1e-12)
    bent = mesh.vertices + 0.05 * rng.normal(size=mesh.vertices.shape)
    np.testing.assert_allclose(builder.rotate(local, bent), to_global(local, builder.frames(bent)), atol=1e-12)


def test_an_isolated_vertex_gets_a_zero_frame_and_no_detail():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]], float)
    mesh = Mesh(V, [[0, 1, 2]])
    builder = FrameBuilder(mesh.faces, 4, V)
    assert builder.neighbour[3] == 3
    assert np.allclose(builder.rotate(np.ones((4, 3)), V)[3], 0.0)
