"""Deformation quality metrics: strain, volume, flips, degeneracy and the ARAP energy.

All functions compare deformed positions ``P`` ``(n,3)`` with rest positions ``V`` ``(n,3)``
of the same triangles ``F`` ``(m,3)``; lengths are in mesh units, every result is
dimensionless unless stated.

Definitions
-----------
ARAP energy per area
    Sorkine and Alexa (2007): ``sum_i sum_{j in N(i)} w_ij |e'_ij - R_i e_ij|^2`` with the
    cotangent weights ``w_ij = max((cot a_ij + cot b_ij) / 2, 0)``, ``e_ij = v_j - v_i`` and
    the optimal rotation ``R_i`` of each ring (SVD), divided by the total rest area. The
    clamp matters on scans: about 5% of the armadillo's weights are negative, and with them
    the energy of a good deformation comes out negative.
Flipped face
    The deformed normal points against the rest normal carried by the ring rotations of its
    corners: ``n'_f . (R_a + R_b + R_c) n_f < 0``, with ``R_i`` fitted to the ring with
    uniform weights (cotangent weights go negative at obtuse corners, and on real scans such
    rings fit nonsense rotations to undeformed faces). A rigid motion flips nothing.
Degenerate face
    Deformed area below ``1e-3`` of the mean rest face area.
"""

import numpy as np
from numba import njit


class EdgeLengths:
    """A mesh's edges gathered fast: contiguous end ids ``a``, ``b`` ``(e,)`` (strided fancy
    indexing is several times slower) and rest lengths ``rest (e,)`` (at least 1e-12)."""

    def __init__(self, mesh):
        self.a, self.b = (np.ascontiguousarray(ends) for ends in mesh.edges.T)
        self.rest = np.maximum(self.lengths(mesh.vertices), 1e-12)

    def among(self, keep):
        """These edges where ``keep (e,)`` bool is set, as an :class:`EdgeLengths` of their own."""
        out = object.__new__(EdgeLengths)
        out.a, out.b, out.rest = (np.ascontiguousarray(x[keep]) for x in (self.a, self.b, self.rest))
        return out

    def lengths(self, P):
        """``(e,)`` edge lengths at positions ``P (n,3)``."""
        return _lengths(np.ascontiguousarray(P), self.a, self.b)

    def strains(self, P):
        """``(e,)`` relative length changes ``|l / l_rest - 1|`` at positions ``P (n,3)``."""
        return np.abs(self.lengths(P) / self.rest - 1.0)


@njit(cache=True)
def _lengths(P, a, b):
    """``(e,)`` distances between ``P[a]`` and ``P[b]`` (float64 whatever ``P``'s float type):
    one pass, over ten times faster than numpy's gathers and norm at 43k edges."""
    out = np.empty(len(a))
    for k in range(len(a)):
        i, j = a[k], b[k]
        dx, dy, dz = float(P[i, 0]) - P[j, 0], float(P[i, 1]) - P[j, 1], float(P[i, 2]) - P[j, 2]
        out[k] = np.sqrt(dx * dx + dy * dy + dz * dz)
    return out


def cotangent_weights(V, F):
    """Symmetric edge weights ``(cot a + cot b) / 2`` as a dict-free triple.

    Returns
    -------
    i, j : (e,) int arrays
        Each undirected edge once, ``i < j``.
    w : (e,) float array
        Its weight (negative across obtuse angles, as in the energy's definition).
    """
    rows, cols, vals = [], [], []
    for k in range(3):
        a, b, o = F[:, (k + 1) % 3], F[:, (k + 2) % 3], F[:, k]
        u, v = V[a] - V[o], V[b] - V[o]
        cot = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(np.cross(u, v), axis=1), 1e-300)
        rows.append(np.minimum(a, b))
        cols.append(np.maximum(a, b))
        vals.append(0.5 * cot)
    rows, cols, vals = map(np.concatenate, (rows, cols, vals))
    key = rows * len(V) + cols
    uniq, inverse = np.unique(key, return_inverse=True)
    return uniq // len(V), uniq % len(V), np.bincount(inverse, weights=vals)


def ring_rotations(V, P, i, j, w):
    """Optimal rotations ``(n,3,3)`` of every vertex ring and their energies ``(n,)``.

    Parameters
    ----------
    V, P : (n,3) float arrays
        Rest and deformed positions.
    i, j, w : (e,) arrays
        Undirected edges and weights, as from :func:`cotangent_weights`.
    """
    n = len(V)
    src = np.concatenate([i, j])
    dst = np.concatenate([j, i])
    ww = np.concatenate([w, w])
    e, e2 = V[dst] - V[src], P[dst] - P[src]
    outer = ww[:, None, None] * e2[:, :, None] * e[:, None, :]  # target x rest^T
    S = np.zeros((n, 3, 3))
    np.add.at(S, src, outer)
    U, _, Vt = np.linalg.svd(S)
    R = U @ Vt
    bad = np.linalg.det(R) < 0
    U[bad, :, 2] *= -1
    R[bad] = U[bad] @ Vt[bad]
    residual = e2 - np.einsum("kab,kb->ka", R[src], e)
    energy = np.bincount(src, weights=ww * np.einsum("ij,ij->i", residual, residual), minlength=n)
    return R, energy


def signed_volume(P, F):
    """Enclosed signed volume of a closed, outward-oriented mesh (mesh units cubed)."""
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def face_normals(P, F):
    """Area-weighted face normals ``(m,3)`` (length = twice the area)."""
    return np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])


def report(V, F, P):
    """All metrics of one deformation as a dict.

    Returns
    -------
    dict
        ``strain_mean``, ``strain_max`` (of ``|l/l0 - 1|`` over edges), ``volume_change``
        (relative, signed), ``flipped`` and ``degenerate`` (face counts) and
        ``arap_per_area`` (see the module docstring).
    """
    i, j, w = cotangent_weights(V, F)
    l0 = np.linalg.norm(V[j] - V[i], axis=1)
    strain = np.abs(np.linalg.norm(P[j] - P[i], axis=1) / l0 - 1.0)
    _, energy = ring_rotations(V, P, i, j, np.maximum(w, 0.0))
    R, _ = ring_rotations(V, P, i, j, np.ones_like(w))
    n0, n1 = face_normals(V, F), face_normals(P, F)
    carried = np.einsum("fab,fb->fa", R[F[:, 0]] + R[F[:, 1]] + R[F[:, 2]], n0)
    area0 = 0.5 * np.linalg.norm(n0, axis=1)
    return {
        "strain_mean": float(strain.mean()),
        "strain_max": float(strain.max()),
        "volume_change": signed_volume(P, F) / signed_volume(V, F) - 1.0,
        "flipped": int((np.einsum("ij,ij->i", n1, carried) < 0).sum()),
        "degenerate": int((0.5 * np.linalg.norm(n1, axis=1) < 1e-3 * area0.mean()).sum()),
        "arap_per_area": float(energy.sum() / area0.sum()),
    }


def tube_rings(V, axis=2, tol=1e-9):
    """Vertex rings of a generated tube (:func:`engine.core.geometry.shapes.tube`), ``(r,k)`` int array.

    Rings are the vertices at one rest height along ``axis``, ordered by angle; the cap
    centres (on the axis) are left out. Rows run from the lowest to the highest ring.
    """
    plane = [a for a in range(3) if a != axis]
    radial = np.linalg.norm(V[:, plane], axis=1)
    ids = np.flatnonzero(radial > tol)
    height = np.round(V[ids, axis] / tol) * tol
    angle = np.arctan2(V[ids, plane[1]], V[ids, plane[0]])
    order = np.lexsort((angle, height))
    return ids[order].reshape(len(np.unique(height)), -1)


def cross_sections(P, V, rings):
    """Ring areas of ``P`` relative to ``V``, ``(r,)``: ``|sum p_k x p_k+1| / 2`` (vector area)."""
    def area(X):
        ring = X[rings]
        return 0.5 * np.linalg.norm(np.cross(ring, np.roll(ring, -1, axis=1)).sum(axis=1), axis=1)
    return area(P) / area(V)


def line_curvature(points, spacing):
    """Curvature ``(p - 2s,)`` of a polyline ``(p,3)``, from the circle through points ``k-s, k, k+s``.

    ``s = spacing`` samples; a wide stencil measures the bend, not the faceting.
    """
    a, b, c = points[:-2 * spacing], points[spacing:-spacing], points[2 * spacing:]
    ab, bc, ca = (np.linalg.norm(x, axis=1) for x in (b - a, c - b, a - c))
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return 2.0 * twice_area / (ab * bc * ca)
