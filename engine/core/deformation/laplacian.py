"""Mesh Laplacians: the umbrella operator of eq. (1) and, as an option, cotangent weights.

Both are ``(n,n)`` CSR matrices with ``L[i,i] = -1`` and rows summing to zero, so ``L @ V``
gives the differential coordinates ``delta_i = sum_j w_ij v_j - v_i`` with ``sum_j w_ij = 1``.
Isolated vertices get an all-zero row. Glue edges (:mod:`engine.core.geometry.shells`) join touching
shells: the umbrella operator counts a glue partner as ``GLUE`` neighbours; cotangent rows
give it ``GLUE`` times the row's mean weight.
"""

import numpy as np
import scipy.sparse as sp

from engine.core.geometry.shells import GLUE
from engine.errors import ArgumentError

KINDS = ("umbrella", "cotangent")


def laplacian(mesh, kind="umbrella", glue=None):
    """The ``kind`` Laplacian of ``mesh`` (a :class:`engine.core.geometry.mesh.Mesh`), ``(n,n)`` CSR,
    with extra edges ``glue`` ``(g,2)`` int (each once) between touching shells."""
    G = None
    if glue is not None and len(glue):
        pairs = np.asarray(glue, dtype=np.int64)
        G = sp.csr_matrix((np.full(2 * len(pairs), GLUE), (pairs.ravel(), pairs[:, ::-1].ravel())),
                          shape=(mesh.n_vertices,) * 2)
    if kind == "umbrella":
        return umbrella_laplacian(mesh.adjacency if G is None else mesh.adjacency + G)
    if kind == "cotangent":
        return cotangent_laplacian(mesh.vertices, mesh.faces, G)
    raise ArgumentError(f"unknown Laplacian '{kind}', expected one of {KINDS}",
                        code="bad_laplacian")


def umbrella_laplacian(adjacency):
    """Eq. (1): ``L_ij = 1/|N_i|`` for neighbours, ``L_ii = -1``.

    Parameters
    ----------
    adjacency : (n,n) sparse matrix
        Symmetric, ones on edges.
    """
    return _normalised(sp.csr_matrix(adjacency, dtype=np.float64))


def cotangent_laplacian(V, F, glue=None):
    """Cotangent-weighted Laplacian, each row normalised to sum 1 off the diagonal.

    Parameters
    ----------
    V : (n,3) float array
    F : (m,3) int array
    glue : (n,n) sparse matrix, optional
        Extra edges, weighted in units of the row's mean weight.

    A row with a negative weight (an edge whose two opposite angles add up to more than
    180 degrees) falls back to umbrella weights, so every row stays a convex combination of
    the neighbours and ``D = 0`` still places a vertex inside its ring.
    """
    n = len(V)
    rows, cols, weights = [], [], []
    for k in range(3):
        i, j, o = (np.ascontiguousarray(F[:, (k + s) % 3]) for s in range(3))
        u, w = V[i] - V[o], V[j] - V[o]
        cot = np.einsum("ij,ij->i", u, w) / np.maximum(np.linalg.norm(np.cross(u, w), axis=1), 1e-300)
        rows += [i, j]
        cols += [j, i]
        weights += [0.5 * cot, 0.5 * cot]
    W = sp.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    ones = W.copy()
    ones.data[:] = 1.0
    W.sum_duplicates()
    negative = np.zeros(n, dtype=bool)
    negative[np.repeat(np.arange(n), np.diff(W.indptr))[W.data < 0]] = True
    W = sp.diags((~negative).astype(float)) @ W + sp.diags(negative.astype(float)) @ ones
    if glue is not None:
        mean = np.asarray(W.sum(axis=1)).ravel() / np.maximum(np.diff(W.tocsr().indptr), 1)
        W = W + sp.diags(mean) @ glue
    return _normalised(W)


def _normalised(W):
    """``D^-1 W - I`` for a non-negative-sum weight matrix ``W`` (zero rows stay zero)."""
    sums = np.asarray(W.sum(axis=1)).ravel()
    connected = sums > 0
    inv = np.where(connected, 1.0 / np.where(connected, sums, 1.0), 0.0)
    return (sp.diags(inv) @ W - sp.diags(connected.astype(np.float64))).tocsr()
