"""Keep the enclosed volume of a mesh: a localised normal offset scaled by a 1-D solve.

After a deformation ``P`` the correction is ``P + s * phi_i * n_i``: ``n_i`` the unit vertex
normals of ``P`` and ``phi_i`` where the surface lost area (or gained it, when the volume
grew), diffused over the neighbours, scaled by each vertex's mobility (0 on rigid handle
vertices, ``1 - w`` on semi-rigid ones) and floored so a loss without area change still has
somewhere to go. The enclosed volume is a cubic polynomial in ``s``; its root nearest the
linear estimate restores the rest volume exactly. Folds (skin compressed at a joint) lose
area too, and pushing them out can turn faces over: a correction that flips a face is
redone with the localised share cut to a quarter, then with a uniform offset. Cost: sparse
products and vectorised passes over the faces, no solve.

An open mesh (a character with a neck hole, shells cut at the sleeves) encloses the volume of
its :class:`Caps`: each boundary loop closed by a fan to the mean of its vertices, a virtual
vertex that moves with them, so the volume is the same wherever the mesh stands and the
cubic stays exact.
"""

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import connected_components

from engine.core.deformation.frames import vertex_normals
from engine.core.geometry.rows import unique_rows
from engine.core.deformation.thickness import Diffusion

#: Share of the mean offset weight that every movable vertex gets regardless of area change.
_FLOOR = 0.5
#: Diffusion passes per correction at most (each is one sparse product over the mesh).
_PASSES = 40
#: Localised shares tried in turn until no face turns over.
_SHARES = (1.0, 0.25, 0.0)
#: Most the correction may change a short edge's length by, over its rest length: where the
#: offsets of its two ends differ by more (a crease or a seam of millimetre edges, whose sides'
#: normals differ), both ends' offsets are cut. Uncut, Michelle's dance kept its volume with
#: 99.9th-percentile stretch 3.5; cut, 1.9. Edges are short under :data:`_SHORT` of the median
#: edge: cutting every edge spread a bent tube's correction badly (a 180-degree bend's strain
#: 0.94 -> 1.58; 1.00 with short edges only), and a regular mesh has none.
_REACH, _SHORT = 0.25, 0.5
#: Times at most the offsets are cut and their scale solved again.
_CLAMPS = 4


class VolumeKeeper:
    """Precomputed rest volume, rest vertex areas and smoothing for one mesh.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
        Closed, or closed by its :class:`Caps`.
    mobility : (n,) float array in [0, 1]
        How far each vertex may move for the volume: 0 rigid, 1 free.
    radius : float
        Length over which the area change is spread (mesh units), by diffusion
        (:class:`engine.core.deformation.thickness.Diffusion`, at most 40 passes).
    """

    def __init__(self, mesh, mobility, radius):
        self.faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self.n_vertices = mesh.n_vertices
        self.caps = Caps(self.faces, mesh.n_vertices)
        self.rest_volume = self.caps.volume(mesh.vertices)
        self.rest_area = _vertex_areas(mesh.vertices, self.faces, mesh.n_vertices)
        self.mobility = np.asarray(mobility, dtype=np.float64)
        length = np.linalg.norm(mesh.vertices[mesh.edges[:, 0]] - mesh.vertices[mesh.edges[:, 1]], axis=1)
        short = length < _SHORT * np.median(length) if len(length) else np.zeros(0, dtype=bool)
        self.edges = np.ascontiguousarray(mesh.edges[short].T)   # the only ones whose change is limited
        self.reach = _REACH * length[short]
        self._spread = Diffusion(mesh, radius, _PASSES)

    def correct(self, P):
        """``P`` ``(n,3)`` moved along its normals so the enclosed volume is the rest volume.

        The offsets of a short edge's two ends (under :data:`_SHORT` of the median edge)
        differ by at most :data:`_REACH` times its rest length: where they would differ more,
        both are cut and the offset scale is solved again, at most :data:`_CLAMPS` times.

        Returns
        -------
        (n,3) float array, and the offset scale ``s`` (mesh units) that was applied.
        """
        P = np.ascontiguousarray(P, dtype=np.float64)
        volume = self.caps.volume(P)
        sign = 1.0 if volume < self.rest_volume else -1.0
        area = _vertex_areas(P, self.faces, len(P))
        change = self._spread(np.maximum(sign * (1.0 - area / self.rest_area), 0.0))
        floor = _FLOOR * max(change.mean(), 1e-3)
        normals = self._spread(vertex_normals(P, self.faces, self.n_vertices))
        closed = self.caps.closed(P)

        def scale(D):
            return _cubic_root(_coefficients(closed, self.caps.closed(D), self.caps.faces), self.rest_volume - volume)

        for share in _SHARES:
            D = (self.mobility * (floor + share * change))[:, None] * normals
            s = scale(D)
            for _ in range(_CLAMPS):
                apart = abs(s) * np.linalg.norm(D[self.edges[0]] - D[self.edges[1]], axis=1)
                over = apart > self.reach
                if not over.any():
                    break
                cut = np.ones(len(D))
                for end in self.edges:
                    np.minimum.at(cut, end[over], self.reach[over] / apart[over])
                D *= cut[:, None]
                s = scale(D)
            out = P + s * D
            if not _turns_over(P, out, self.faces):
                break
        return out, s


class Caps:
    """The boundary loops of a mesh closed by fans to virtual vertices, one per loop at the mean
    of its vertices (nothing for a closed mesh).

    Parameters
    ----------
    faces : (m,3) int array
    n_vertices : int

    Attributes
    ----------
    faces : (m + b, 3) int array
        The mesh's faces, then a cap triangle ``(j, i, n + loop)`` against every boundary edge
        ``(i, j)`` of a face, so the caps take the mesh's orientation.
    loops : int
        Boundary loops (connected boundary edges; a pinched loop counts once).
    """

    def __init__(self, faces, n_vertices):
        F = np.asarray(faces, dtype=np.int64)
        halves = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        _, inverse, counts = unique_rows(np.sort(halves, axis=1))   # as Mesh counts edge uses
        edges = halves[counts[inverse] == 1]
        graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
        _, label = connected_components(graph, directed=False)
        on_loop = np.unique(edges)
        loops, loop_of = np.unique(label[on_loop], return_inverse=True)
        self.loops = len(loops)
        self._mean = sp.csr_matrix((np.ones(len(on_loop)), (loop_of, on_loop)), shape=(self.loops, n_vertices))
        self._mean = sp.diags(1.0 / np.maximum(np.asarray(self._mean.sum(axis=1)).ravel(), 1.0)) @ self._mean
        loop_index = np.full(n_vertices, -1, dtype=np.int64)
        loop_index[on_loop] = loop_of
        caps = np.column_stack([edges[:, 1], edges[:, 0], n_vertices + loop_index[edges[:, 0]]])
        self.faces = np.ascontiguousarray(np.vstack([F, caps]))

    def closed(self, P):
        """``P`` ``(n,3)`` with the loops' virtual vertices after it, ``(n + loops, 3)``."""
        return np.ascontiguousarray(np.vstack([P, self._mean @ P])) if self.loops else P

    def volume(self, P):
        """Signed volume enclosed by the mesh at ``P`` ``(n,3)`` and its caps (mesh units cubed)."""
        return _volume(self.closed(np.ascontiguousarray(P, dtype=np.float64)), self.faces)


def _cubic_root(coefficients, target):
    """Root nearest the linear estimate of ``c1 s + c2 s^2 + c3 s^3 = target``."""
    c1, c2, c3 = coefficients
    if abs(c1) < 1e-300:
        return 0.0
    roots = np.roots([c3, c2, c1, -target])
    real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(np.abs(roots), 1.0)].real
    guess = target / c1
    return float(real[np.argmin(np.abs(real - guess))]) if len(real) else guess


@njit(cache=True, inline="always")
def _det(ax, ay, az, bx, by, bz, cx, cy, cz):
    return ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)


@njit(cache=True)
def _volume(P, F):
    """Enclosed signed volume of faces ``F`` (as :func:`engine.core.deformation.quality.signed_volume`,
    compiled)."""
    total = 0.0
    for f in range(len(F)):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        total += _det(P[a, 0], P[a, 1], P[a, 2], P[b, 0], P[b, 1], P[b, 2], P[c, 0], P[c, 1], P[c, 2])
    return total / 6.0


@njit(cache=True)
def _coefficients(P, D, F):
    """``(c1, c2, c3)`` with ``V(P + s D) = V(P) + c1 s + c2 s^2 + c3 s^3``."""
    c1 = c2 = c3 = 0.0
    for f in range(len(F)):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        p = (P[a, 0], P[a, 1], P[a, 2], P[b, 0], P[b, 1], P[b, 2], P[c, 0], P[c, 1], P[c, 2])
        d = (D[a, 0], D[a, 1], D[a, 2], D[b, 0], D[b, 1], D[b, 2], D[c, 0], D[c, 1], D[c, 2])
        c1 += (_det(d[0], d[1], d[2], p[3], p[4], p[5], p[6], p[7], p[8])
               + _det(p[0], p[1], p[2], d[3], d[4], d[5], p[6], p[7], p[8])
               + _det(p[0], p[1], p[2], p[3], p[4], p[5], d[6], d[7], d[8]))
        c2 += (_det(d[0], d[1], d[2], d[3], d[4], d[5], p[6], p[7], p[8])
               + _det(d[0], d[1], d[2], p[3], p[4], p[5], d[6], d[7], d[8])
               + _det(p[0], p[1], p[2], d[3], d[4], d[5], d[6], d[7], d[8]))
        c3 += _det(d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8])
    return c1 / 6.0, c2 / 6.0, c3 / 6.0


@njit(cache=True)
def _turns_over(P, Q, F):
    """Whether any face of ``Q`` points against the same face of ``P``."""
    for f in range(len(F)):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        ux, uy, uz = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        vx, vy, vz = P[c, 0] - P[a, 0], P[c, 1] - P[a, 1], P[c, 2] - P[a, 2]
        sx, sy, sz = Q[b, 0] - Q[a, 0], Q[b, 1] - Q[a, 1], Q[b, 2] - Q[a, 2]
        tx, ty, tz = Q[c, 0] - Q[a, 0], Q[c, 1] - Q[a, 1], Q[c, 2] - Q[a, 2]
        dot = ((uy * vz - uz * vy) * (sy * tz - sz * ty) + (uz * vx - ux * vz) * (sz * tx - sx * tz)
               + (ux * vy - uy * vx) * (sx * ty - sy * tx))
        if dot <= 0.0:
            return True
    return False


@njit(cache=True)
def _vertex_areas(P, F, n):
    """A third of the area of every incident face, summed per vertex, ``(n,)``."""
    out = np.zeros(n)
    for f in range(len(F)):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        ux, uy, uz = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        vx, vy, vz = P[c, 0] - P[a, 0], P[c, 1] - P[a, 1], P[c, 2] - P[a, 2]
        third = np.sqrt((uy * vz - uz * vy) ** 2 + (uz * vx - ux * vz) ** 2 + (ux * vy - uy * vx) ** 2) / 6.0
        out[a] += third
        out[b] += third
        out[c] += third
    return out
