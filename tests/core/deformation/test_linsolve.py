"""Sparse Cholesky backends: each installed one against a dense solve, and the fallback order."""

import logging
import sys

import numpy as np
import pytest
import scipy.sparse as sp

from engine.core.deformation import linsolve
from engine.core.deformation.laplacian import laplacian
from engine.core.geometry.mesh import Mesh
from tests.helpers import shared_mesh_path

MODULES = {"cholmod": "sksparse", "cholespy": "cholespy", "scipy": "scipy"}


@pytest.fixture(scope="module")
def system():
    """The deformer's kind of matrix, ``L^T L`` plus constraint weights, and a 3-column right side."""
    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    L = laplacian(mesh)
    w = np.zeros(mesh.n_vertices)
    w[:40] = 1.0
    A = (L.T @ L + sp.diags(w)).tocsc()
    B = np.random.default_rng(0).normal(size=(mesh.n_vertices, 3))
    return A, B, np.linalg.solve(A.toarray(), B)


@pytest.mark.parametrize("backend", linsolve.BACKENDS)
def test_each_installed_backend_matches_a_dense_solve(system, backend):
    pytest.importorskip(MODULES[backend])
    A, B, dense = system
    factor = linsolve.factorize(A, backend)
    assert factor.backend == backend
    scale = np.abs(dense).max()
    np.testing.assert_allclose(factor.solve(B), dense, atol=1e-9 * scale)
    np.testing.assert_allclose(factor.solve(B[:, 0]), dense[:, 0], atol=1e-9 * scale)


def test_the_first_installed_backend_is_used_in_order(system, monkeypatch, caplog):
    A, B, dense = system
    installed = [b for b in linsolve.BACKENDS if _importable(MODULES[b])]
    assert linsolve.factorize(A).backend == installed[0]

    def missing(A):
        raise ImportError("not here")

    monkeypatch.setitem(linsolve._FACTORIZERS, "cholmod", missing)
    monkeypatch.setitem(linsolve._FACTORIZERS, "cholespy", missing)
    with caplog.at_level(logging.WARNING, logger="engine.core.deformation.linsolve"):
        factor = linsolve.factorize(A)
    assert factor.backend == "scipy" and "slower" in caplog.text
    np.testing.assert_allclose(factor.solve(B), dense, atol=1e-9 * np.abs(dense).max())


def test_forcing_a_backend_that_is_not_installed_is_an_import_error(system, monkeypatch):
    def missing(A):
        raise ImportError("not here")

    monkeypatch.setitem(linsolve._FACTORIZERS, "cholespy", missing)
    with pytest.raises(ImportError, match="cholespy"):
        linsolve.factorize(system[0], "cholespy")


def _importable(name):
    try:
        __import__(name)
    except ImportError:
        return False
    return True


def test_the_analysis_counts_the_factors_non_zeros_and_stops_at_a_limit(system):
    cholmod = pytest.importorskip("sksparse.cholmod")
    A, B, dense = system
    analysis = linsolve.Analysis(A)
    assert analysis.nonzeros == cholmod.cholesky(A, mode="simplicial").L().nnz
    assert analysis.bytes == linsolve.BYTES_PER_NONZERO * analysis.nonzeros
    stopped = linsolve.Analysis(A, limit=0.1 * analysis.bytes)
    assert 0.1 * analysis.nonzeros < stopped.nonzeros < analysis.nonzeros
    scale = np.abs(dense).max()
    np.testing.assert_allclose(analysis.factorize(A).solve(B), dense, atol=1e-9 * scale)
    shifted = A + sp.identity(A.shape[0], format="csc")
    np.testing.assert_allclose(analysis.factorize(shifted).solve(B), np.linalg.solve(shifted.toarray(), B),
                               atol=1e-9 * scale)


def test_the_analysis_counts_without_scikit_sparse_too(system, monkeypatch):
    A, B, dense = system
    monkeypatch.setitem(sys.modules, "sksparse.cholmod", None)  # import fails
    analysis = linsolve.Analysis(A, backend="scipy")
    assert analysis.nonzeros > A.shape[0]
    assert analysis.factorize(A).backend == "scipy"
