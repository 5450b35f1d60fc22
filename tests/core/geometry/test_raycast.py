"""The ray caster against a brute-force test of every triangle, and against known distances."""

import numpy as np

from engine.core.geometry.raycast import _hit, first_hits
from engine.core.geometry.shapes import tube


def test_first_hits_equal_brute_force_over_every_triangle():
    mesh = tube(0.1, 1.0, 16, 8)
    V, F = mesh.vertices, mesh.faces
    rng = np.random.default_rng(0)
    origins, directions = rng.uniform(-0.3, 0.3, (400, 3)), rng.normal(size=(400, 3))
    brute = np.array([min(_hit(V, F, f, o, d) for f in range(len(F))) for o, d in zip(origins, directions)])
    got = first_hits(V, F, origins, directions)
    assert np.isfinite(got).sum() > 50
    np.testing.assert_allclose(got, brute)


def test_inward_rays_of_a_tube_cross_its_diameter():
    mesh = tube(0.1, 1.0, 64, 20)
    V = mesh.vertices
    side = np.flatnonzero(np.abs(V[:, 2]) < 0.3)
    inward = -V[side] * [1, 1, 0] / np.linalg.norm(V[side, :2], axis=1, keepdims=True)
    hits = first_hits(V, mesh.faces, V[side] + 1e-9 * inward, inward)
    np.testing.assert_allclose(hits, 0.2, rtol=2e-3)  # the polygon's diameter, vertex to vertex
    assert np.isinf(first_hits(V, mesh.faces, np.array([[1.0, 1.0, 1.0]]), np.array([[1.0, 0, 0]])))[0]


def test_a_ray_without_direction_inside_the_grid_hits_nothing_and_returns():
    mesh = tube(0.1, 1.0, 16, 8)
    origins = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.2]])    # inside the grid's box
    assert np.isinf(first_hits(mesh.vertices, mesh.faces, origins, np.zeros((2, 3)))).all()
