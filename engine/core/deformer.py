"""Rotation-invariant Laplacian editing (the paper's section 2): precompute once, deform per frame.

With handle constraints ``w_i v_i = w_i c_i`` stacked under the Laplacian (eq. 2), the
least-squares positions are (eq. 3)::

    P = A^-1 (L^T D + S^T W^2 C),     A = L~^T L~ = L^T L + S^T W^2 S.

Split ``P = P_s + A^-1 L^T D`` where ``P_s = A^-1 S^T W^2 C`` is the smoothed mesh (the
solve with ``D = 0``). Each target ``c_i = M_h [v_i; 1]`` is linear in its handle's matrix,
so ``P_s = B @ M`` with a precomputed basis ``B`` ``(n, 4H)`` and the stacked matrices ``M``
``(4H, 3)``: one dense product. The rest differential coordinates ``L V`` are stored in
frames of the rest smoothed mesh and re-expressed in frames of the deformed smoothed mesh,
which leaves a single 3-column sparse back-substitution per frame.
"""

import logging
import time
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from threadpoolctl import ThreadpoolController

from engine.errors import DeformError, HandleError
from engine.core.frames import FrameBuilder, to_local
from engine.core.laplacian import laplacian as build_laplacian
from engine.core.linsolve import factorize

log = logging.getLogger(__name__)


class Deformer:
    """Laplacian deformer for one mesh and one handle layout.

    Parameters
    ----------
    mesh : engine.core.mesh.Mesh
    handles : sequence of engine.core.handles.Handle
        Names must be unique. Vertices may belong to several handles.
    laplacian : {"umbrella", "cotangent"}
        Weights of the Laplacian; the paper uses the umbrella operator (eq. 1).
    rotation_invariant : bool
        Rotate the differential coordinates with the smoothed-mesh frames (the paper's
        method). ``False`` keeps them fixed, which is only useful as a comparison.
    pin_unconstrained : bool
        A connected component without any constrained vertex makes the system singular.
        By default that raises ``unconstrained_component``; ``True`` pins such components
        at rest instead. Unreferenced (isolated) vertices are always pinned at rest.
    solver : {"cholmod", "cholespy", "scipy"}, optional
        Force a factorisation backend (see :mod:`engine.core.linsolve`).

    Examples
    --------
    >>> d = Deformer(mesh, [foot, hand])                       # doctest: +SKIP
    >>> P = d.deform({"left_foot": M})                         # doctest: +SKIP
    """

    def __init__(self, mesh, handles, laplacian="umbrella", rotation_invariant=True,
                 pin_unconstrained=False, solver=None):
        start = time.perf_counter()
        self.mesh = mesh
        self.handles = list(handles)
        self.rotation_invariant = rotation_invariant
        self._index = _handle_index(self.handles, mesh.n_vertices)
        V, n = mesh.vertices, mesh.n_vertices
        self.centers = {h.name: h.center_in(V) for h in self.handles}

        L = build_laplacian(mesh, laplacian)
        weight2 = np.zeros(n)
        handle_rhs = np.zeros((n, 4 * len(self.handles)))
        V1 = np.hstack([V, np.ones((n, 1))])
        for k, h in enumerate(self.handles):
            w2 = h.weights ** 2
            weight2[h.vertices] += w2
            handle_rhs[h.vertices, 4 * k:4 * k + 4] = w2[:, None] * V1[h.vertices]
        pinned = self._pinned_vertices(weight2 > 0, pin_unconstrained)

        A = (L.T @ L + sp.diags(weight2 + pinned)).tocsc()
        self._factor = factorize(A, solver)
        solved = self._factor.solve(np.hstack([handle_rhs, pinned[:, None] * V]))
        self._basis = np.ascontiguousarray(solved[:, :-3])   # (n, 4H)
        self._pinned_part = np.ascontiguousarray(solved[:, -3:])  # (n, 3)
        self._LT = L.T.tocsr()
        self._blas = _blas_controller()  # found once here, not in the first frame

        rest_smooth = self.smooth({})
        self._frames = FrameBuilder(mesh.faces, n, rest_smooth)
        delta = L @ V
        if rotation_invariant:
            self._local = to_local(delta, self._frames.frames(rest_smooth))
        else:
            self._fixed_detail = self._factor.solve(self._LT @ delta)
        self.precompute_seconds = time.perf_counter() - start
        log.info("deformer for %s: %d vertices, %d handles, %s, %.3f s", mesh.name or "mesh", n,
                 len(self.handles), self._factor.backend, self.precompute_seconds)

    @property
    def backend(self):
        """Name of the sparse factorisation library in use."""
        return self._factor.backend

    @property
    def handle_names(self):
        return [h.name for h in self.handles]

    def deform(self, transforms):
        """Deformed positions for handle transforms.

        Parameters
        ----------
        transforms : dict of str to (4,4) array_like
            Affine matrix per handle name, mapping rest positions to deformed positions;
            handles not named stay at rest.

        Returns
        -------
        (n,3) float64 array
        """
        with self._blas.limit(limits=1, user_api="blas"):
            smooth = self.smooth(transforms)
            if not self.rotation_invariant:
                return smooth + self._fixed_detail
            delta = self._frames.rotate(self._local, smooth)
            return smooth + self._factor.solve(self._LT @ delta)

    def smooth(self, transforms):
        """The smoothed mesh ``(n,3)``: eq. (3) with ``D = 0``, by one dense product."""
        return self._basis @ self.stack(transforms) + self._pinned_part

    def stack(self, transforms):
        """Transforms as the ``(4H,3)`` stack of ``M_h[:3,:]^T`` blocks, checked.

        Raises
        ------
        DeformError
            ``unknown_handle``, ``bad_transform``, ``transform_non_finite`` or
            ``transform_not_affine``.
        """
        stacked = np.tile(np.eye(4, 3), (len(self.handles), 1))
        for name, M in transforms.items():
            k = self._index.get(name)
            if k is None:
                raise DeformError(f"no handle named '{name}'; handles are {self.handle_names}",
                                  code="unknown_handle")
            stacked[4 * k:4 * k + 4] = checked_matrix(M, name)[:3, :].T
        return stacked

    def _pinned_vertices(self, constrained, pin_unconstrained):
        """``(n,)`` 0/1 array of vertices held at rest; raises on a free component."""
        labels = self.mesh.component_labels
        has_constraint = np.bincount(labels, weights=constrained, minlength=labels.max() + 1) > 0
        isolated = np.asarray(self.mesh.adjacency.sum(axis=1)).ravel() == 0
        free = ~has_constraint[labels] & ~isolated
        if free.any() and not pin_unconstrained:
            comp = labels[np.flatnonzero(free)[0]]
            members = np.flatnonzero(labels == comp)
            raise DeformError(
                f"connected component with {len(members)} vertices (e.g. vertex {int(members[0])}) "
                "has no constrained vertex, so its position is undetermined: add a handle on it "
                "or build the deformer with pin_unconstrained=True",
                code="unconstrained_component", vertices=len(members), sample_vertex=int(members[0]))
        return (free | isolated).astype(np.float64)


@lru_cache(maxsize=1)
def _blas_controller():
    """Threaded BLAS only slows the per-frame products (n x 4H by 4H x 3): they are too small
    to split, and on a busy machine spinning threads cost 50x. Limit it inside ``deform``."""
    return ThreadpoolController()


def checked_matrix(M, name="transform"):
    """``M`` as a ``(4,4)`` float64 affine matrix, or a coded :class:`DeformError`."""
    try:
        M = np.asarray(M, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DeformError(f"{name}: transform is not numeric", code="bad_transform") from exc
    if M.shape != (4, 4):
        raise DeformError(f"{name}: transform must be 4x4, got shape {M.shape}", code="bad_transform")
    if not np.isfinite(M).all():
        raise DeformError(f"{name}: transform has NaN or infinite entries", code="transform_non_finite")
    if not np.allclose(M[3], (0, 0, 0, 1), atol=1e-9):
        raise DeformError(f"{name}: the last row of a transform must be (0, 0, 0, 1), got {M[3].tolist()}",
                          code="transform_not_affine")
    return M


def _handle_index(handles, n_vertices):
    index = {}
    for k, h in enumerate(handles):
        if h.name in index:
            raise HandleError(f"two handles are named '{h.name}'", code="handle_duplicate_name")
        h.check_against(n_vertices)
        index[h.name] = k
    return index
