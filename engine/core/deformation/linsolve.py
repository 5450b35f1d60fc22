"""Sparse Cholesky factorisation with a fallback chain: CHOLMOD, cholespy, then scipy.

The deformer factors ``L~^T L~`` once per handle layout and then only back-substitutes.
CHOLMOD (scikit-sparse) is the fast path; cholespy installs anywhere from a wheel; scipy's
``splu`` always works but is the slow floor, so choosing it logs a warning.

:class:`Analysis` is the symbolic step on its own: the factor's size before any memory is
spent on it, so a caller can hold a budget, then the numeric factors of matrices with that
sparsity pattern (CHOLMOD reuses its ordering). Below ``SIMPLICIAL_NONZEROS`` it factors
simplicially: at a character's size (25k vertices, 2M non-zeros) that factors 1.2x and solves 2x
faster than CHOLMOD's supernodal choice (dense blocks too small to pay for BLAS), which wins on
the factorisation from about 5M non-zeros up (grids of 25k to 360k vertices).
"""

import logging

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import reverse_cuthill_mckee

log = logging.getLogger(__name__)

BACKENDS = ("cholmod", "cholespy", "scipy")
#: Resident bytes of a CHOLMOD factor per non-zero of ``L``: 8 for the value, the rest for
#: the zeros that supernodal amalgamation adds and the row indices (measured on grids of
#: 300k and 1M vertices: 9.4 to 10.1 for the bi-Laplacian, 10.9 to 12.2 for the Laplacian).
BYTES_PER_NONZERO = 11.0
#: Largest ``nnz(L)`` that :class:`Analysis` factors simplicially rather than supernodally.
SIMPLICIAL_NONZEROS = 4e6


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


class Analysis:
    """The symbolic Cholesky factorisation of one symmetric sparsity pattern.

    Parameters
    ----------
    A : (n,n) sparse matrix
        Symmetric, both triangles stored; only its pattern is read.
    backend : {"cholmod", "cholespy", "scipy"}, optional
        The backend :meth:`factorize` uses, as for :func:`factorize`.
    limit : float, optional
        Stop counting once the factor is known to exceed this many bytes (a budget only needs
        to know that), which bounds the count's cost.

    Attributes
    ----------
    nonzeros : int
        Non-zeros of the lower Cholesky factor ``L`` (with its diagonal) in CHOLMOD's
        fill-reducing order (reverse Cuthill-McKee, an upper bound, without scikit-sparse);
        past ``limit``, the count where it stopped.
    bytes : float
        ``BYTES_PER_NONZERO * nonzeros``: the factor's estimated resident size.
    """

    def __init__(self, A, backend=None, limit=None):
        A = sp.csc_matrix(A, dtype=np.float64)
        self.backend = backend
        self._symbolic = None
        try:
            from sksparse.cholmod import analyze
        except ImportError:
            order = reverse_cuthill_mckee(A, symmetric_mode=True)
        else:
            self._symbolic = analyze(A, mode="simplicial")
            order = self._symbolic.P()
        most = np.iinfo(np.int64).max if limit is None else int(limit / BYTES_PER_NONZERO)
        self.nonzeros = int(_factor_nonzeros(A.indptr, A.indices, order.astype(np.int64), most))
        self.bytes = BYTES_PER_NONZERO * self.nonzeros
        # a large factor is supernodal: analysed again when first factorised, not here (a
        # budget check or another backend would throw that second ordering away)
        self._supernodal = self._symbolic is not None and self.nonzeros > SIMPLICIAL_NONZEROS

    def factorize(self, A):
        """Factor of ``A`` ``(n,n)``, SPD with the analysed pattern (CHOLMOD skips the ordering)."""
        if self._symbolic is None or self.backend not in (None, "cholmod"):
            return factorize(A, self.backend)
        A = sp.csc_matrix(A, dtype=np.float64)
        if self._supernodal:
            from sksparse.cholmod import analyze

            self._symbolic, self._supernodal = analyze(A, mode="supernodal"), False
        return Factor("cholmod", self._symbolic.cholesky(A))


@njit(cache=True)
def _factor_nonzeros(indptr, indices, order, limit):
    """``nnz(L)`` of the symmetric pattern ``(indptr, indices)`` permuted by ``order`` ``(n,)``:
    the elimination tree (Liu's algorithm), then each row's subtree walked once, so the cost
    is the count itself; returns early once it passes ``limit``."""
    n = len(order)
    position = np.empty(n, np.int64)
    for k in range(n):      # a loop: an array assignment compiles seconds of error handling
        position[order[k]] = k
    parent = np.full(n, -1, np.int64)
    ancestor = np.full(n, -1, np.int64)
    for k in range(n):
        for p in range(indptr[order[k]], indptr[order[k] + 1]):
            i = position[indices[p]]
            while i != -1 and i < k:
                up = ancestor[i]
                ancestor[i] = k
                if up == -1:
                    parent[i] = k
                i = up
    mark = ancestor  # reused: row k's subtree is marked with k
    mark[:] = -1
    count = 0
    for k in range(n):
        mark[k] = k
        count += 1
        for p in range(indptr[order[k]], indptr[order[k] + 1]):
            i = position[indices[p]]
            while i < k and mark[i] != k:
                mark[i] = k
                count += 1
                i = parent[i]
        if count > limit:
            break
    return count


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
