"""The deformer's linear system: the paper's least squares, or a Poisson form with a third of the fill or less.

Least squares (eq. 3) minimises ``|L P - D|^2 + |W (P - C)|^2``; it is stationary where

    L^T (L P - D) + W^2 (P - C) = 0,        A = L^T L + W^2,

a bi-Laplacian (2-ring stencil). The Poisson form weighs each vertex's detail residual by its
degree ``d_i`` instead of applying ``L^T``:

    -d (L P - D) + g d W^2 (P - C) = 0,        A = K + g d W^2,   K = -d L,

with ``K`` the graph Laplacian of ``d L``'s symmetrised weights (``Dg - Adj`` for the umbrella
operator; a 1-ring stencil: a quarter to a third of the Cholesky fill). The two share their
stationary structure: a ``P`` that reproduces the detail (``L P = D``) and meets the
handles (``P = C``) solves both, so both reproduce the rest mesh and rigid motions exactly.
They differ where the detail cannot be met. Least squares spreads the residual smoothly
(the ``D = 0`` mesh is biharmonic, C1 at the handles). The Poisson form meets the detail
exactly at every free vertex (the ``D = 0`` mesh is harmonic, with a crease at the handle
borders), so the rotated detail's net sum, which is not zero, has to be taken up at the
handles: the gain ``g = HANDLE_GAIN`` makes them stiff enough to stay as close to their
targets as least squares keeps them.

Rest differential coordinates are the system's own: ``L V`` for least squares, ``-(K V) / d``
for the Poisson form (the same for the umbrella operator; for cotangent weights they absorb
what symmetrising changed, so rest and rigid motions stay exact).
"""

import numpy as np
import scipy.sparse as sp

SYSTEMS = ("least_squares", "poisson")
#: ``g``: the Poisson form's constraint weights over the paper's (times the degree). 100
#: takes the handle error of the quality scenes from 1e-3 to 2e-5 of the bounding-box
#: diagonal, about least squares' own, and changes the distance to least squares by 1%.
HANDLE_GAIN = 100.0


class LeastSquares:
    """The paper's normal equations for row-normalised Laplacian ``L`` ``(n,n)`` (``L_ii = -1``)
    and rest positions ``V`` ``(n,3)``.

    Attributes
    ----------
    constraint_scale : (n,) float array
        Ones: constraint weights are the paper's.
    delta : (n,3) float array
        Rest differential coordinates ``L V``.
    """

    name = "least_squares"

    def __init__(self, L, V):
        self.constraint_scale = np.ones(len(V))
        self.delta = np.ascontiguousarray(L @ V)
        self._LT = L.T.tocsr()

    def detail(self, D):
        """Right-hand side ``L^T D`` ``(n,3)`` of the detail term for coordinates ``D`` ``(n,3)``."""
        return self._LT @ D


class Poisson:
    """The degree-weighted square system (see the module docstring).

    Parameters
    ----------
    K : (n,n) sparse matrix
        The stiffness, :func:`poisson_stiffness`.
    V : (n,3) float array
        Rest positions.
    degree : (n,) float array
        ``d``, the row weights ``K`` was built with.

    Attributes
    ----------
    constraint_scale : (n,) float array
        ``g d``: a constraint weight ``w^2`` enters as ``g d w^2``.
    delta : (n,3) float array
        Rest differential coordinates ``-(K V) / d``.
    """

    name = "poisson"

    def __init__(self, K, V, degree):
        self.constraint_scale = HANDLE_GAIN * degree
        self.delta = np.ascontiguousarray(-(K @ V) / degree[:, None])
        self._minus_degree = -degree[:, None]

    def detail(self, D):
        """Right-hand side ``-d D`` ``(n,3)`` of the detail term for coordinates ``D`` ``(n,3)``."""
        return self._minus_degree * D


def poisson_stiffness(L, degree):
    """``K`` ``(n,n)`` CSC, the graph Laplacian of the symmetrised weights of ``diag(degree) L``:
    symmetric positive semi-definite, rows summing to zero, ``-diag(degree) L`` when that is
    symmetric (always for the umbrella operator)."""
    K = sp.diags(degree) @ L
    K = (K + K.T).tocsc()
    K.data *= -0.5  # off-diagonals: minus the symmetrised weights
    return (K - sp.diags(np.asarray(K.sum(axis=1)).ravel())).tocsc()


def build(kind, L, V, degree):
    """The system ``kind`` (one of :data:`SYSTEMS`) and its stiffness ``(n,n)`` CSC.

    Parameters
    ----------
    kind : str
    L : (n,n) sparse matrix
        Row-normalised Laplacian (``L_ii = -1``).
    V : (n,3) float array
        Rest positions.
    degree : (n,) int array
        Neighbours per vertex; the Poisson row weights (isolated vertices count as 1).

    The stiffness is returned apart so the caller can add the constraints and drop it: the
    system keeps only what the per-frame path needs.
    """
    if kind == "least_squares":
        return LeastSquares(L, V), (L.T @ L).tocsc()
    degree = np.maximum(np.asarray(degree, dtype=np.float64), 1.0)
    K = poisson_stiffness(L, degree)
    return Poisson(K, V, degree), K
