"""Keep the enclosed volume of a mesh: a localised normal offset scaled by a 1-D solve.

After a deformation ``P`` the correction is ``P + s * phi_i * n_i``: ``n_i`` the unit vertex
normals of ``P`` and ``phi_i`` where the surface lost area (or gained it, when the volume
grew), diffused over the neighbours, scaled by each vertex's mobility (0 on rigid handle
vertices, ``1 - w`` on semi-rigid ones) and floored so a loss without area change still has
somewhere to go. The enclosed volume is a cubic polynomial in ``s``; its root nearest the
linear estimate restores the rest volume exactly. No edge is stretched or compressed past a
cap (nor past its strain before the correction, where that is more), and no face turned over
(folds, skin compressed at a joint, lose area too, and pushing them out can turn faces over):
the offsets are cut where they would be, and the scale solved again; where the cuts leave too
little to move, the volume comes out short of the rest volume rather than the cap broken.
Cost: one diffusion and compiled passes over the faces and edges, no solve.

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
from engine.core.deformation.quality import EdgeLengths
from engine.core.geometry.rows import unique_rows
from engine.core.geometry.shells import group_diagonals
from engine.core.deformation.thickness import Diffusion

#: Share of the mean offset weight that every movable vertex gets regardless of area change.
_FLOOR = 0.5
#: Diffusion passes per correction at most (each is one sparse product over the mesh).
_PASSES = 40
#: Most strain (``|l / l_rest - 1|``) the correction may take an edge to, unless it was
#: strained more before (then it may not strain it further): where an edge would go past it,
#: both ends' offsets are cut and the offset scale solved again. Pushed out along their normals,
#: the millimetre edges of a crease or seam (whose sides' normals differ) and a tube thinner than
#: the offset stretch fastest: a Mannequin's run, its strain 0.29 solved, kept its volume at
#: 0.76 (at a 2 mm edge by the ankle) with only the short edges' offset differences limited.
_STRAIN_CAP = 0.25
#: Times at most the offsets are cut and their scale solved again. Should an edge still go past
#: its cap after the last, the offsets are cut twice more without solving again, then those of
#: the ends of any edge still past it are stilled, so the cap always holds (the volume then
#: comes out a little off the rest volume, unless solving once more keeps within the caps).
_CLAMPS = 6
#: Share of its way to the cap that a cut edge is brought: cut to the cap itself, the scale
#: solved again took it straight back over, and a hand bent 40 degrees kept its volume within
#: 6e-5 after four cuts; cut to 0.8 of the way, exactly.
_HEADROOM = 0.8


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
        self._spread = Diffusion(mesh, radius, _PASSES)
        # Where every corner is rigid the offsets stay 0: the scale's cubic, the strain caps and
        # the turned faces need only the faces and edges that touch a movable vertex (a third
        # of a skinned character's faces: its handles hold the rest).
        movable = self.caps.closed(self.mobility[:, None])[:, 0] > 0   # a cap's centre moves with its loop
        self._cap_faces = np.ascontiguousarray(self.caps.faces[movable[self.caps.faces].any(axis=1)])
        self._faces = np.ascontiguousarray(self.faces[movable[self.faces].any(axis=1)])
        edges = EdgeLengths(mesh)
        self._edges = edges.among(movable[edges.a] | movable[edges.b])

    def correct(self, P):
        """``P`` ``(n,3)`` moved along its normals so the enclosed volume is the rest volume.

        No edge is taken past :data:`_STRAIN_CAP` (or past its strain in ``P``, where that
        is more): where one would be, both ends' offsets are cut and the offset scale is solved
        again, at most :data:`_CLAMPS` times, then cut without solving again until none is.

        Returns
        -------
        (n,3) float array, and the offset scale ``s`` (mesh units) that was applied.
        """
        P = np.ascontiguousarray(P, dtype=np.float64)
        volume = self.caps.volume(P)
        sign = 1.0 if volume < self.rest_volume else -1.0
        area = _vertex_areas(P, self.faces, len(P))
        used = self.rest_area > 0   # an unreferenced vertex has no area to lose
        lost = np.where(used, np.maximum(sign * (1.0 - area / np.where(used, self.rest_area, 1.0)), 0.0), 0.0)
        spread = self._spread(np.column_stack([vertex_normals(P, self.faces, self.n_vertices), lost]))
        normals, change = spread[:, :3], spread[:, 3]   # one diffusion for both: one sweep a pass
        floor = _FLOOR * max(change.mean(), 1e-3)
        closed = self.caps.closed(P)
        edges = self._edges
        allowed = np.maximum(edges.strains(P), _STRAIN_CAP)

        def scale(D):
            return _cubic_root(_coefficients(closed, self.caps.closed(D), self._cap_faces), self.rest_volume - volume)

        def cut(D, s, reach):
            over = _cut(P, D, s, edges.a, edges.b, edges.rest, allowed, reach)
            return _still_turned(P, D, s, self._faces) or over

        D = (self.mobility * (floor + change))[:, None] * normals
        s = scale(D)
        for _ in range(_CLAMPS):
            if not cut(D, s, _HEADROOM):
                return P + s * D, s
            s = scale(D)
        passes = 0
        while cut(D, s, 1.0 if passes < 2 else 0.0):   # a pass that stills stills one more vertex at least
            passes += 1
        again = scale(D)
        if not cut(D.copy(), again, 1.0):   # the scale solved once more keeps within the caps
            s = again
        return P + s * D, s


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
        self._on_loop, self._loop_of = on_loop, loop_of
        self._mean = sp.csr_matrix((np.ones(len(on_loop)), (loop_of, on_loop)), shape=(self.loops, n_vertices))
        self._mean = sp.diags(1.0 / np.maximum(np.asarray(self._mean.sum(axis=1)).ravel(), 1.0)) @ self._mean
        loop_index = np.full(n_vertices, -1, dtype=np.int64)
        loop_index[on_loop] = loop_of
        caps = np.column_stack([edges[:, 1], edges[:, 0], n_vertices + loop_index[edges[:, 0]]])
        self.faces = np.ascontiguousarray(np.vstack([F, caps]))

    def closed(self, P):
        """``P`` ``(n,3)`` with the loops' virtual vertices after it, ``(n + loops, 3)``."""
        return np.ascontiguousarray(np.vstack([P, self._mean @ P])) if self.loops else P

    def loop_sizes(self, P):
        """``(loops,)`` the bounding-box diagonal of each loop's vertices at ``P (n,3)`` (mesh units)."""
        return group_diagonals(P[self._on_loop], self._loop_of)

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


@njit(cache=True, nogil=True)
def _volume(P, F):
    """Enclosed signed volume of faces ``F`` (as :func:`engine.core.deformation.quality.signed_volume`,
    compiled)."""
    total = 0.0
    for f in range(len(F)):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        total += _det(P[a, 0], P[a, 1], P[a, 2], P[b, 0], P[b, 1], P[b, 2], P[c, 0], P[c, 1], P[c, 2])
    return total / 6.0


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _cut(P, D, s, a, b, rest, allowed, reach):
    """Cut the offsets ``D (n,3)``, in place, where an edge ``(a, b)`` (``(e,)`` each) of
    ``P + s D`` strains past ``allowed (e,)`` (over its ``rest (e,)`` length): both its ends
    are scaled by ``reach`` times the share of its strain change that would keep it within (a
    vertex by the least such share of its edges; ``reach`` 0 stills them). Returns whether
    any edge was past it."""
    cut = np.ones(len(D))
    over = False
    for e in range(len(a)):
        i, j = a[e], b[e]
        ux, uy, uz = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
        vx, vy, vz = ux + s * (D[i, 0] - D[j, 0]), uy + s * (D[i, 1] - D[j, 1]), uz + s * (D[i, 2] - D[j, 2])
        after = abs(np.sqrt(vx * vx + vy * vy + vz * vz) / rest[e] - 1.0)
        if after > allowed[e] * (1.0 + 1e-9):
            over = True
            before = abs(np.sqrt(ux * ux + uy * uy + uz * uz) / rest[e] - 1.0)
            share = max(reach * (allowed[e] - before) / (after - before), 0.0)
            cut[i] = min(cut[i], share)
            cut[j] = min(cut[j], share)
    if over:
        for i in range(len(D)):
            D[i, 0] *= cut[i]
            D[i, 1] *= cut[i]
            D[i, 2] *= cut[i]
    return over


@njit(cache=True, nogil=True)
def _still_turned(P, D, s, F):
    """Zero the offsets ``D (n,3)``, in place, at the corners of every face of ``F (m,3)``
    that ``P + s D`` turns against (or flattens) from ``P (n,3)``; a face flat in ``P`` is
    left alone. Returns whether any face was turned."""
    turned = False
    for f in range(len(F)):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        ux, uy, uz = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        vx, vy, vz = P[c, 0] - P[a, 0], P[c, 1] - P[a, 1], P[c, 2] - P[a, 2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        if nx * nx + ny * ny + nz * nz == 0.0:
            continue
        ux, uy, uz = ux + s * (D[b, 0] - D[a, 0]), uy + s * (D[b, 1] - D[a, 1]), uz + s * (D[b, 2] - D[a, 2])
        vx, vy, vz = vx + s * (D[c, 0] - D[a, 0]), vy + s * (D[c, 1] - D[a, 1]), vz + s * (D[c, 2] - D[a, 2])
        if nx * (uy * vz - uz * vy) + ny * (uz * vx - ux * vz) + nz * (ux * vy - uy * vx) <= 0.0:
            turned = True
            for v in (a, b, c):
                D[v, 0] = D[v, 1] = D[v, 2] = 0.0
    return turned


@njit(cache=True, nogil=True)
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
