"""Sparse Cholesky factorisation with a fallback chain: CHOLMOD, cholespy, then scipy.

The deformer factors ``L~^T L~`` once per handle layout and then only back-substitutes.
CHOLMOD (scikit-sparse) is the fast path; cholespy installs anywhere from a wheel; scipy's
``splu`` always works but is the slow floor, so choosing it logs a warning.
"""

import logging

import numpy as np
import scipy.sparse as sp

log = logging.getLogger(__name__)

BACKENDS = ("cholmod", "cholespy", "scipy")


class Factor:
    """A factored symmetric positive definite ``(n,n)`` matrix.

    ``factor.solve(B)`` solves ``A X = B`` for ``B`` ``(n,)`` or ``(n,k)``; ``factor.backend``
    names the library used.
    """

    def __init__(self, backend, solve):
        self.backend = backend
        self._solve = solve

    def solve(self, B):
        B = np.ascontiguousarray(B, dtype=np.float64)
        return self._solve(B)


def factorize(A, backend=None):
    """Factor the SPD matrix ``A`` ``(n,n)`` with the first backend that is installed.

    Parameters
    ----------
    A : (n,n) sparse matrix
        Symmetric positive definite.
    backend : {"cholmod", "cholespy", "scipy"}, optional
        Force one backend; by default try them in that order.
    """
    A = sp.csc_matrix(A, dtype=np.float64)
    for name in (backend,) if backend else BACKENDS:
        try:
            factor = _FACTORIZERS[name](A)
        except ImportError:
            continue
        if name == "scipy" and backend is None:
            log.warning("neither scikit-sparse (CHOLMOD) nor cholespy is installed: using scipy's "
                        "splu, which is several times slower per frame")
        return factor
    raise ImportError(f"sparse solver backend '{backend}' is not installed")


def _cholmod(A):
    from sksparse.cholmod import cholesky

    chol = cholesky(A)
    return Factor("cholmod", chol)


def _cholespy(A):
    from cholespy import CholeskySolverD, MatrixType

    coo = A.tocoo()
    solver = CholeskySolverD(A.shape[0], coo.row.astype(np.int32), coo.col.astype(np.int32),
                             coo.data, MatrixType.COO)

    def solve(B):
        X = np.empty_like(B)
        solver.solve(B, X)
        return X

    return Factor("cholespy", solve)


def _scipy(A):
    from scipy.sparse.linalg import splu

    lu = splu(A)
    return Factor("scipy", lu.solve)


_FACTORIZERS = {"cholmod": _cholmod, "cholespy": _cholespy, "scipy": _scipy}
