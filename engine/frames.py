"""Per-vertex orthonormal frames on a (smoothed) mesh, the carrier of rotation invariance.

A vertex frame is ``(t, b, n)``: the area-weighted vertex normal ``n``, the tangent ``t``
obtained by projecting the edge to one fixed neighbour into the tangent plane, and
``b = n x t``. Frames are rotation-equivariant: rotating the mesh rotates every frame.
Differential coordinates expressed in rest frames and re-expressed in deformed frames
therefore turn with the surface (the paper's section 2, after Lipman et al.).
"""

import numpy as np
import scipy.sparse as sp

_EPS = 1e-300


class FrameBuilder:
    """Precomputed connectivity for computing frames of one mesh many times.

    Parameters
    ----------
    F : (m,3) int array
        Triangles.
    n : int
        Number of vertices.
    V_ref : (n,3) float array
        Positions used once to pick each vertex's tangent neighbour: the neighbour whose
        edge has the longest tangential part, so the projection is well conditioned.
    """

    def __init__(self, F, n, V_ref):
        self._corners = [np.ascontiguousarray(F[:, k]) for k in range(3)]
        m = len(F)
        rows = np.concatenate(self._corners)
        self._face_to_vertex = sp.csr_matrix((np.ones(3 * m), (rows, np.tile(np.arange(m), 3))),
                                             shape=(n, m))
        self.neighbour = self._pick_neighbours(F, n, V_ref)

    def normals(self, P):
        """Unit area-weighted vertex normals ``(n,3)`` of positions ``P`` ``(n,3)``."""
        # np.take is several times faster than P[idx] for row gathers of this size
        a, b, c = (np.take(P, idx, axis=0) for idx in self._corners)
        N = self._face_to_vertex @ np.cross(b - a, c - a)
        return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), _EPS)

    def frames(self, P):
        """Frames of positions ``P`` ``(n,3)`` as three ``(n,3)`` arrays ``(t, b, n)``."""
        n = self.normals(P)
        e = np.take(P, self.neighbour, axis=0) - P
        t = e - np.einsum("ij,ij->i", e, n)[:, None] * n
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), _EPS)
        return t, np.cross(n, t), n

    def _pick_neighbours(self, F, n, V):
        i = np.concatenate(self._corners)
        j = np.concatenate([self._corners[1], self._corners[2], self._corners[0]])
        nrm = self.normals(V)
        e = V[j] - V[i]
        tangential = np.linalg.norm(e - np.einsum("ij,ij->i", e, nrm[i])[:, None] * nrm[i], axis=1)
        order = np.lexsort((-tangential, i))
        first = np.ones(len(order), dtype=bool)
        first[1:] = i[order][1:] != i[order][:-1]
        neighbour = np.arange(n)  # isolated vertices point at themselves: zero frame, zero detail
        neighbour[i[order][first]] = j[order][first]
        return neighbour


def to_local(delta, frames):
    """Coordinates ``(n,3)`` of vectors ``delta`` ``(n,3)`` in ``frames`` ``(t, b, n)``."""
    return np.stack([np.einsum("ij,ij->i", delta, axis) for axis in frames], axis=1)


def to_global(local, frames):
    """Vectors ``(n,3)`` from local coordinates ``(n,3)`` in ``frames`` ``(t, b, n)``."""
    t, b, n = frames
    return local[:, 0:1] * t + local[:, 1:2] * b + local[:, 2:3] * n
