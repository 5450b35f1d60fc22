"""Per-vertex orthonormal frames on a (smoothed) mesh, the carrier of rotation invariance.

A vertex frame is ``(t, b, n)``: the area-weighted vertex normal ``n``, the tangent ``t``
obtained by projecting the edge to one fixed neighbour into the tangent plane, and
``b = n x t``. Frames are rotation-equivariant: rotating the mesh rotates every frame.
Differential coordinates expressed in rest frames and re-expressed in deformed frames
therefore turn with the surface (the paper's section 2, after Lipman et al.).
"""

import numpy as np
from numba import njit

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
        self.faces = np.ascontiguousarray(F, dtype=np.int64)
        self.n = n
        V_ref = np.ascontiguousarray(V_ref, dtype=np.float64)
        self.neighbour = _pick_neighbours(V_ref, self.faces, _normals(V_ref, self.faces, n))

    def normals(self, P):
        """Unit area-weighted vertex normals ``(n,3)`` of positions ``P`` ``(n,3)``."""
        return vertex_normals(P, self.faces, self.n)

    def frames(self, P):
        """Frames of positions ``P`` ``(n,3)`` as three ``(n,3)`` arrays ``(t, b, n)``."""
        out = np.empty((3, self.n, 3))
        _frames(np.ascontiguousarray(P, dtype=np.float64), self.faces, self.neighbour, out)
        return out[0], out[1], out[2]

    def rotate(self, local, P):
        """``to_global(local, self.frames(P))`` ``(n,3)`` in one compiled pass (the per-frame path)."""
        out = np.empty((self.n, 3))
        _rotate(local, np.ascontiguousarray(P, dtype=np.float64), self.faces, self.neighbour, out)
        return out


def vertex_normals(P, F, n):
    """Unit area-weighted vertex normals ``(n,3)`` of positions ``P`` ``(n,3)`` on triangles
    ``F`` ``(m,3)``, in one compiled pass."""
    return _normals(np.ascontiguousarray(P, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64), n)


def to_local(delta, frames):
    """Coordinates ``(n,3)`` of vectors ``delta`` ``(n,3)`` in ``frames`` ``(t, b, n)``."""
    return np.stack([np.einsum("ij,ij->i", delta, axis) for axis in frames], axis=1)


def to_global(local, frames):
    """Vectors ``(n,3)`` from local coordinates ``(n,3)`` in ``frames`` ``(t, b, n)``."""
    t, b, n = frames
    return local[:, 0:1] * t + local[:, 1:2] * b + local[:, 2:3] * n


# -- compiled kernels: one pass over the faces, one over the vertices -------------------------


@njit(cache=True, nogil=True)
def _normals(P, F, n):
    N = np.zeros((n, 3))
    for f in range(len(F)):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        ux, uy, uz = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        vx, vy, vz = P[c, 0] - P[a, 0], P[c, 1] - P[a, 1], P[c, 2] - P[a, 2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx  # twice the area
        N[a, 0] += nx
        N[a, 1] += ny
        N[a, 2] += nz
        N[b, 0] += nx
        N[b, 1] += ny
        N[b, 2] += nz
        N[c, 0] += nx
        N[c, 1] += ny
        N[c, 2] += nz
    for i in range(n):
        inv = 1.0 / max(np.sqrt(N[i, 0] ** 2 + N[i, 1] ** 2 + N[i, 2] ** 2), _EPS)
        N[i, 0] *= inv
        N[i, 1] *= inv
        N[i, 2] *= inv
    return N


@njit(cache=True, nogil=True)
def _pick_neighbours(V, F, N):
    """Each vertex's neighbour ``(n,) int64`` with the longest edge part tangent to the unit
    normals ``N``; ties go to the first edge met (face order, then corner), and isolated
    vertices point at themselves (zero frame, zero detail)."""
    n = len(V)
    neighbour = np.arange(n)
    longest = np.full(n, -1.0)
    for k in range(3):
        for f in range(len(F)):
            i, j = F[f, k], F[f, (k + 1) % 3]
            ex, ey, ez = V[j, 0] - V[i, 0], V[j, 1] - V[i, 1], V[j, 2] - V[i, 2]
            d = ex * N[i, 0] + ey * N[i, 1] + ez * N[i, 2]
            tx, ty, tz = ex - d * N[i, 0], ey - d * N[i, 1], ez - d * N[i, 2]
            tangential = np.sqrt(tx * tx + ty * ty + tz * tz)
            if tangential > longest[i]:
                longest[i] = tangential
                neighbour[i] = j
    return neighbour


@njit(cache=True, nogil=True)
def _frame(P, N, neighbour, i):
    """``(t, b, n)`` of vertex ``i`` as nine scalars, given the unit normals ``N``."""
    nx, ny, nz = N[i, 0], N[i, 1], N[i, 2]
    j = neighbour[i]
    ex, ey, ez = P[j, 0] - P[i, 0], P[j, 1] - P[i, 1], P[j, 2] - P[i, 2]
    d = ex * nx + ey * ny + ez * nz
    tx, ty, tz = ex - d * nx, ey - d * ny, ez - d * nz
    inv = 1.0 / max(np.sqrt(tx * tx + ty * ty + tz * tz), _EPS)
    tx, ty, tz = tx * inv, ty * inv, tz * inv
    return tx, ty, tz, ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx, nx, ny, nz


@njit(cache=True, nogil=True)
def _frames(P, F, neighbour, out):
    N = _normals(P, F, len(P))
    for i in range(len(P)):
        tx, ty, tz, bx, by, bz, nx, ny, nz = _frame(P, N, neighbour, i)
        out[0, i, 0], out[0, i, 1], out[0, i, 2] = tx, ty, tz
        out[1, i, 0], out[1, i, 1], out[1, i, 2] = bx, by, bz
        out[2, i, 0], out[2, i, 1], out[2, i, 2] = nx, ny, nz


@njit(cache=True, nogil=True)
def _rotate(local, P, F, neighbour, out):
    N = _normals(P, F, len(P))
    for i in range(len(P)):
        tx, ty, tz, bx, by, bz, nx, ny, nz = _frame(P, N, neighbour, i)
        l0, l1, l2 = local[i, 0], local[i, 1], local[i, 2]
        out[i, 0] = l0 * tx + l1 * bx + l2 * nx
        out[i, 1] = l0 * ty + l1 * by + l2 * ny
        out[i, 2] = l0 * tz + l1 * bz + l2 * nz
