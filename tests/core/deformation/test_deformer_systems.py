"""The deformer's factor budget (issue 15): least squares by default, the Poisson form past the budget."""

import logging

import numpy as np
import pytest

from engine.core.deformation import systems
from engine.core.deformation.deformer import Deformer
from engine.core.deformation.frames import to_global, to_local
from engine.core.rigging.handles import Handle
from engine.core.deformation.laplacian import laplacian
from engine.core.geometry.mesh import Mesh
from engine.errors import ArgumentError, DeformError
from tests.core.deformation.test_deformer import knight_handles, reference_frames, rigid
from tests.helpers import apply, shared_mesh_path


@pytest.fixture(scope="module")
def knight():
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    return mesh, knight_handles(mesh)


def edit(d):
    return {"h0": rigid(40, (0, 0, 1), d.centers["h0"], (0, 0.05, 0)),
            "h2": rigid(-30, (1, 0, 0), d.centers["h2"], (0.02, 0, 0))}


def handle_error(d, P, transforms):
    V = d.mesh.vertices
    return max(np.abs(P[h.vertices] - apply(transforms.get(h.name, np.eye(4)), V[h.vertices])).max()
               for h in d.handles)


def test_the_default_is_least_squares_unchanged(knight):
    mesh, handles = knight
    d = Deformer(mesh, handles)
    explicit = Deformer(mesh, handles, system="least_squares")
    assert d.system == "least_squares"
    np.testing.assert_array_equal(d.deform(edit(d)), explicit.deform(edit(d)))
    assert d.last_stats["system"] == "least_squares"


def test_a_budget_below_the_least_squares_factor_falls_back_to_poisson(knight, caplog):
    mesh, handles = knight
    least, poisson = (Deformer(mesh, handles, system=s) for s in systems.SYSTEMS)
    assert poisson.factor_bytes < 0.5 * least.factor_bytes
    budget = np.sqrt(least.factor_bytes * poisson.factor_bytes)
    with caplog.at_level(logging.WARNING, logger="engine.core.deformation.deformer"):
        d = Deformer(mesh, handles, max_factor_bytes=budget)
    assert d.system == "poisson"
    assert [r.getMessage() for r in caplog.records if "Poisson form" in r.getMessage()]
    transforms = edit(d)
    P, expected = d.deform(transforms), poisson.deform(transforms)
    assert d.last_stats["system"] == "poisson"
    np.testing.assert_array_equal(P, expected)
    np.testing.assert_array_equal(d.smooth(transforms), poisson.smooth(transforms))
    reference = least.deform(transforms)
    moved = np.sqrt(np.mean(np.sum((reference - mesh.vertices) ** 2, axis=1)))
    assert np.sqrt(np.mean(np.sum((P - reference) ** 2, axis=1))) < moved  # nearer to it than rest is
    assert handle_error(d, P, transforms) <= 2 * handle_error(least, reference, transforms) + 1e-4 * mesh.bbox_diagonal


def test_a_budget_even_poisson_exceeds_still_builds_with_a_warning(knight, caplog):
    mesh, handles = knight
    with caplog.at_level(logging.WARNING, logger="engine.core.deformation.deformer"):
        d = Deformer(mesh, handles, max_factor_bytes=1)
    assert d.system == "poisson"
    assert any("even the Poisson factor" in r.getMessage() for r in caplog.records)


def test_an_explicit_system_ignores_the_budget(knight):
    mesh, handles = knight
    assert Deformer(mesh, handles, system="least_squares", max_factor_bytes=1).system == "least_squares"


def test_poisson_equals_a_dense_solve_of_its_equations(knight):
    mesh, handles = knight
    handles = list(handles)
    handles[1] = Handle("h1", handles[1].vertices, weights=np.linspace(1.0, 0.3, len(handles[1].vertices)))
    d = Deformer(mesh, handles, system="poisson", rigidity="paint")
    transforms = edit(d)
    V, F, n = mesh.vertices, mesh.faces, mesh.n_vertices
    L = laplacian(mesh).toarray()
    degree = (L[np.arange(n)] > 0).sum(axis=1).astype(float)
    K = -degree[:, None] * L
    np.testing.assert_allclose(K, K.T, atol=1e-12)
    w2, wc, wc_rest = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3))
    for h in handles:
        np.add.at(w2, h.vertices, h.weights ** 2)
        np.add.at(wc, h.vertices, (h.weights ** 2)[:, None] * apply(transforms.get(h.name, np.eye(4)), V[h.vertices]))
        np.add.at(wc_rest, h.vertices, (h.weights ** 2)[:, None] * V[h.vertices])
    g = systems.HANDLE_GAIN * degree
    A = K + np.diag(g * w2)

    def solve(D, targets):  # -d (L P - D) + g d W^2 (P - C) = 0
        return np.linalg.solve(A, -degree[:, None] * D + g[:, None] * targets)

    rest_smooth, smooth = solve(np.zeros((n, 3)), wc_rest), solve(np.zeros((n, 3)), wc)
    local = to_local(L @ V, reference_frames(rest_smooth, F, rest_smooth))
    expected = solve(to_global(local, reference_frames(smooth, F, rest_smooth)), wc)
    assert np.abs(d.deform(transforms) - expected).max() <= 1e-8 * mesh.bbox_diagonal


@pytest.mark.parametrize("kind", ["umbrella", "cotangent"])
def test_poisson_reproduces_rest_and_rigid_motions(knight, kind):
    mesh, handles = knight
    d = Deformer(mesh, handles, system="poisson", laplacian=kind)
    assert np.abs(d.deform({}) - mesh.vertices).max() <= 1e-10 * mesh.bbox_diagonal
    M = rigid()
    P = d.deform({h.name: M for h in handles})
    assert np.abs(P - apply(M, mesh.vertices)).max() <= 1e-8 * mesh.bbox_diagonal


def test_poisson_with_semi_rigid_weights_and_refinement(knight):
    mesh, handles = knight
    handles = list(handles)
    handles[1] = Handle("h1", handles[1].vertices, weights=np.full(len(handles[1].vertices), 0.5))
    d = Deformer(mesh, handles, system="poisson")
    transforms = edit(d)
    plain = d.deform(transforms)
    refined = d.deform(transforms, refine=3)
    assert d.last_stats["system"] == "poisson" and d.last_stats["iterations"] >= 1
    assert np.isfinite(refined).all() and not np.allclose(plain, refined)
    rigid_handles = [h for h in d.handles if h.name != "h1"]
    assert max(np.abs(refined[h.vertices] - apply(transforms.get(h.name, np.eye(4)), mesh.vertices[h.vertices])).max()
               for h in rigid_handles) <= 1e-9


@pytest.mark.parametrize("value", [0, -1.0, float("nan"), float("inf"), "2GB", None, True])
def test_a_bad_budget_is_a_coded_error(knight, value):
    mesh, handles = knight
    with pytest.raises(ArgumentError) as err:
        Deformer(mesh, handles, max_factor_bytes=value)
    assert err.value.code == "bad_max_factor_bytes"


def test_an_unknown_system_is_a_coded_error(knight):
    mesh, handles = knight
    with pytest.raises(ArgumentError) as err:
        Deformer(mesh, handles, system="multigrid")
    assert err.value.code == "bad_system"


def test_past_the_budget_refinement_is_refused_rather_than_run_out_of_memory(knight):
    mesh, handles = knight
    least, poisson = (Deformer(mesh, handles, system=s) for s in systems.SYSTEMS)
    budget = np.sqrt(least.factor_bytes * poisson.factor_bytes)
    d = Deformer(mesh, handles, max_factor_bytes=budget)
    assert d.over_budget and not least.over_budget
    for deformer in (d, Deformer(mesh, handles, system="poisson", max_factor_bytes=budget)):
        with pytest.raises(DeformError) as err:   # the refinement's factor has least squares' fill
            deformer.deform(edit(deformer), refine=2)
        assert err.value.code == "refine_too_large"
        assert np.isfinite(deformer.deform(edit(deformer))).all(), "refine=0 still deforms"
    assert np.isfinite(least.deform(edit(least), refine=2)).all()
