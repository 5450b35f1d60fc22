"""Mesh Laplacians: the umbrella operator of eq. (1) and, as an option, cotangent weights.

Both are ``(n,n)`` CSR matrices with ``L[i,i] = -1`` and rows summing to zero, so ``L @ V``
gives the differential coordinates ``delta_i = sum_j w_ij v_j - v_i`` with ``sum_j w_ij = 1``.
Isolated vertices get an all-zero row.
"""

import numpy as np
import scipy.sparse as sp

from engine.errors import ArgumentError

KINDS = ("umbrella", "cotangent")


def laplacian(mesh, kind="umbrella"):
    """The ``kind`` Laplacian of ``mesh`` (a :class:`engine.core.mesh.Mesh`), ``(n,n)`` CSR."""
    if kind == "umbrella":
        return umbrella_laplacian(mesh.adjacency)
    if kind == "cotangent":
        return cotangent_laplacian(mesh.vertices, mesh.faces)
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


def cotangent_laplacian(V, F):
    """Cotangent-weighted Laplacian, each row normalised to sum 1 off the diagonal.

    Parameters
    ----------
    V : (n,3) float array
    F : (m,3) int array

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
    return _normalised(W)


def _normalised(W):
    """``D^-1 W - I`` for a non-negative-sum weight matrix ``W`` (zero rows stay zero)."""
    sums = np.asarray(W.sum(axis=1)).ravel()
    connected = sums > 0
    inv = np.where(connected, 1.0 / np.where(connected, sums, 1.0), 0.0)
    return (sp.diags(inv) @ W - sp.diags(connected.astype(np.float64))).tocsr()
