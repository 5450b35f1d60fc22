"""Strain limiting (engine.core.deformation.strainlimit): a frame's few edges past the limit
brought within it by small moves, and left as solved where that would show."""

import numpy as np
import pytest

from engine.core.deformation.quality import EdgeLengths
from engine.core.deformation.strainlimit import MOST_MOVE, StrainLimiter
from engine.core.geometry.shapes import tube

LIMIT = 0.3


@pytest.fixture(scope="module")
def mesh():
    return tube(radius=0.1, height=1.0, resolution=24, split=24)


def _bumped(mesh, vertex, by):
    """The rest shape with ``vertex`` pushed ``by`` (3,) off its place."""
    P = mesh.vertices.copy()
    P[vertex] += by
    return P


def test_a_few_edges_stretched_by_one_vertex_are_brought_within_the_limit_by_small_moves(mesh):
    """One vertex pulled out by 1.2 times its shortest edge: its edges strain about 0.5, their
    neighbours not at all. Limited, none is over the limit, the held vertices have not moved,
    and nothing moved farther than the pull."""
    edges = EdgeLengths(mesh)
    v = 2 + 24 * 12                                  # a ring vertex halfway up
    spoke = edges.rest[(edges.a == v) | (edges.b == v)].min()
    P = _bumped(mesh, v, 1.2 * spoke * mesh.vertices[v] / np.linalg.norm(mesh.vertices[v]) * (1, 1, 0))
    assert edges.strains(P).max() > 0.4
    held = mesh.vertices[:, 2] < -0.3
    mobility = np.where(held, 0.0, 1.0)
    Q, moved = StrainLimiter(mesh, mobility, LIMIT).apply(P)
    assert moved
    assert edges.strains(Q).max() <= LIMIT
    np.testing.assert_array_equal(Q[held], P[held])
    assert np.linalg.norm(Q - P, axis=1).max() <= 1.2 * spoke


def test_a_frame_within_the_limit_is_returned_as_it_is(mesh):
    P = mesh.vertices * (1.0, 1.0, 1.2)            # stretched 20 % along the axis
    Q, moved = StrainLimiter(mesh, np.ones(mesh.n_vertices), LIMIT).apply(P)
    assert not moved
    np.testing.assert_array_equal(Q, P)


def test_a_strain_the_held_vertices_impose_is_left_as_solved(mesh):
    """Both ends held and pulled 80 % apart: every edge along the tube must stretch, which no
    small move undoes; the frame comes back unchanged."""
    P = mesh.vertices * (1.0, 1.0, 1.8)
    ends = np.abs(mesh.vertices[:, 2]) > 0.45
    Q, moved = StrainLimiter(mesh, np.where(ends, 0.0, 1.0), LIMIT).apply(P)
    assert not moved
    np.testing.assert_array_equal(Q, P)


def test_a_frame_that_would_move_a_vertex_past_the_reach_is_left_as_solved(mesh):
    """Free vertices, but the whole tube stretched 40 % along its axis: limiting it would move its
    ends by far more than MOST_MOVE of the diagonal."""
    P = mesh.vertices * (1.0, 1.0, 1.4)
    assert 0.1 * 0.5 > MOST_MOVE * mesh.bbox_diagonal    # the least move back within the limit
    Q, moved = StrainLimiter(mesh, np.ones(mesh.n_vertices), LIMIT).apply(P)
    assert not moved
    np.testing.assert_array_equal(Q, P)


def test_a_frame_with_non_finite_positions_comes_back_as_it_is(mesh):
    P = mesh.vertices.copy()
    P[5] = np.nan
    Q, moved = StrainLimiter(mesh, np.ones(mesh.n_vertices), LIMIT).apply(P)
    assert not moved and np.isnan(Q[5]).all()


def test_the_deformer_limits_a_solved_frame_its_held_vertices_kept(mesh):
    """Deformer.limit_strain on a deform's result: the bumped vertex's edges come within the limit."""
    from engine.core.deformation.deformer import Deformer
    from engine.core.rigging.handles import Handle

    bottom = np.flatnonzero(mesh.vertices[:, 2] < -0.4)
    top = np.flatnonzero(mesh.vertices[:, 2] > 0.4)
    d = Deformer(mesh, [Handle("bottom", bottom), Handle("top", top)])
    P = d.deform({}, refine=1)
    v = 2 + 24 * 12
    P[v] += 0.03 * np.array([1.0, 0.0, 0.0])
    edges = EdgeLengths(mesh)
    assert edges.strains(P).max() > LIMIT
    Q, moved = d.limit_strain(P, LIMIT)
    assert moved and edges.strains(Q).max() <= LIMIT
    np.testing.assert_allclose(Q[top], P[top])
