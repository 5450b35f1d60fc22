"""Mesh Laplacians: eq. (1)'s umbrella weights and the cotangent option with its umbrella fallback."""

import numpy as np
import pytest

from engine.core.deformation.laplacian import cotangent_laplacian, laplacian, umbrella_laplacian
from engine.core.geometry.mesh import Mesh
from engine.errors import ArgumentError
from tests.helpers import grid, shared_mesh_path


@pytest.mark.parametrize("kind", ["umbrella", "cotangent"])
def test_rows_sum_to_zero_with_minus_one_on_the_diagonal(kind):
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    L = laplacian(mesh, kind)
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    np.testing.assert_allclose(L.diagonal(), -1.0)


def test_umbrella_weights_are_one_over_the_valence():
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    L = umbrella_laplacian(mesh.adjacency).tocsr()
    valence = np.diff(mesh.adjacency.tocsr().indptr)
    for i in (0, 17, 250):
        row = L.getrow(i).toarray().ravel()
        off = np.delete(row, i)
        np.testing.assert_allclose(off[off != 0], 1.0 / valence[i])


def test_both_laplacians_vanish_on_a_flat_grid_interior_and_on_constants():
    V, F = grid(6)
    mesh = Mesh(V, F)
    interior = np.flatnonzero((V[:, 0] > 0.01) & (V[:, 0] < 0.99) & (V[:, 1] > 0.01) & (V[:, 1] < 0.99))
    for L in (laplacian(mesh, "umbrella"), laplacian(mesh, "cotangent")):
        np.testing.assert_allclose(L @ np.ones(len(V)), 0.0, atol=1e-12)
        np.testing.assert_allclose((L @ V)[interior], 0.0, atol=1e-12)  # a regular grid is flat


def cot(a, b, c):
    """Cotangent of the angle at ``c`` in triangle ``abc``."""
    u, w = a - c, b - c
    return u @ w / np.linalg.norm(np.cross(u, w))


@pytest.mark.parametrize("rim2, obtuse", [((0.3, 1.0, 0.0), False), ((0.5, 0.1, 0.0), True)])
def test_a_row_with_an_obtuse_edge_falls_back_to_umbrella_weights(rim2, obtuse):
    # a flat fan around vertex 0; with rim vertex 2 near the edge 0-1 the angles opposite
    # that edge add up to more than 180 degrees and its cotangent weight turns negative
    V = np.array([[0, 0, 0], [1, 0, 0], rim2, [-1, 0, 0], [0, -1, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    row = cotangent_laplacian(V, F).toarray()[0, 1:]
    rim = [1, 2, 3, 4]
    w = np.array([cot(V[0], V[j], V[rim[(k + 1) % 4]]) + cot(V[0], V[j], V[rim[k - 1]]) for k, j in enumerate(rim)])
    assert (w.min() < 0) == obtuse
    np.testing.assert_allclose(row, 0.25 if obtuse else w / w.sum(), atol=1e-12)


def test_an_unknown_kind_is_a_coded_error():
    with pytest.raises(ArgumentError) as err:
        laplacian(Mesh(*grid(3)), "mean-value")
    assert err.value.code == "bad_laplacian"
