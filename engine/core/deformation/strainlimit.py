"""Strain limiting: a deformed frame's few edges stretched or squeezed past a limit, brought
within it by moving the free vertices about them a little.

A solve minimises an energy over the whole surface, so it may leave a handful of short edges
past the limit where the stretch gathers (the front of a knee folded 90 degrees, a skirt's
panel between the thighs) while the edges beside them have room. Each edge over the limit is
projected back to it, moving its two ends along it in proportion to their mobility (Provot
1995's strain limiting, as position-based dynamics runs it: Gauss-Seidel sweeps over the
edges about the strained ones), until a sweep finds none over or the sweeps run out.

The frame is kept only when that helps and shows no more than a touch: its largest strain
falls, no face about the moved vertices turns over, and none moves farther than
:data:`MOST_MOVE` of the mesh's diagonal. A strain that the surface's shape imposes (a robe's
hem spanning two striding feet) would take a visible move, and the frame is left as solved.
"""

import numpy as np
from numba import njit

from engine.core.deformation.quality import EdgeLengths
from engine.core.geometry.mesh import within_rings

#: Rings of vertices about the strained edges whose edges the sweeps cover.
RINGS = 8
#: Sweeps over those edges at most.
SWEEPS = 300
#: Farthest a vertex may move, fraction of the mesh's bounding-box diagonal (the moves, in
#: heights: a CMU crouch's knee on the Mannequin 0.0005, Madara's skirt panels up to 0.005,
#: Michelle's dance 0.012; the robed Farmer's hem would take 0.04 and still strain over 1).
MOST_MOVE = 0.01
#: Edges are brought to this share of the limit, so rounding leaves none over it.
AIM = 0.98


class StrainLimiter:
    """Strain limiting on one mesh.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
    mobility : (n,) float array
        How freely each vertex moves, 0 (held) to 1 (free): a handle's rigid vertices stay.
    limit : float
        The largest ``|l / l_rest - 1|`` allowed.
    edges : engine.core.deformation.quality.EdgeLengths, optional
        The mesh's edges, if the caller has them already.
    """

    def __init__(self, mesh, mobility, limit, edges=None):
        self.mesh, self.limit = mesh, float(limit)
        self.edges = EdgeLengths(mesh) if edges is None else edges
        self.mobility = np.ascontiguousarray(mobility, dtype=np.float64)
        self._faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self._reach = MOST_MOVE * mesh.bbox_diagonal

    def apply(self, P):
        """``(P', moved)``: ``P (n,3)`` with its strains limited, as a new float64 array, and
        whether it was changed (``P`` itself, as float64, when nothing was over the limit or
        the limited frame was not kept)."""
        P = np.array(P, dtype=np.float64)
        strains = self.edges.strains(P)
        over = strains > self.limit
        if not over.any():           # within the limit (or non-finite): nothing to limit
            return P, False
        worst = float(strains.max())
        region = within_rings(self.mesh.adjacency, np.unique(np.concatenate([self.edges.a[over], self.edges.b[over]])),
                              RINGS)
        local = region[self.edges.a] | region[self.edges.b]
        near_edges = self.edges.among(local)
        weight = np.where(region, self.mobility, 0.0)      # nothing outside the region moves
        Q = P.copy()
        _project(Q, near_edges.a, near_edges.b, near_edges.rest, weight, AIM * self.limit, self.limit, SWEEPS)
        outside = float(strains[~local].max(initial=0.0))  # edges the sweeps left alone
        lower = max(outside, float(near_edges.strains(Q).max())) < worst
        near = np.linalg.norm(Q[region] - P[region], axis=1).max() <= self._reach
        if not (lower and near) or _turned_over(P, Q, self._faces, region):
            return P, False
        return Q, True


@njit(cache=True)
def _turned_over(P, Q, F, region):
    """Whether a face ``F (m,3)`` with a corner in ``region (n,)`` points against itself from
    ``P (n,3)`` to ``Q (n,3)`` (normals with a negative dot product)."""
    for f in range(len(F)):
        i, j, k = F[f, 0], F[f, 1], F[f, 2]
        if not (region[i] or region[j] or region[k]):
            continue
        ax, ay, az = _normal(P, i, j, k)
        bx, by, bz = _normal(Q, i, j, k)
        if ax * bx + ay * by + az * bz < 0.0:
            return True
    return False


@njit(cache=True, inline="always")
def _normal(X, i, j, k):
    """The (unnormalised) normal of the face ``i, j, k`` of ``X (n,3)``."""
    ux, uy, uz = X[j, 0] - X[i, 0], X[j, 1] - X[i, 1], X[j, 2] - X[i, 2]
    vx, vy, vz = X[k, 0] - X[i, 0], X[k, 1] - X[i, 1], X[k, 2] - X[i, 2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@njit(cache=True)
def _project(P, a, b, rest, weight, aim, limit, sweeps):
    """Bring each edge ``a[k]-b[k]`` of ``P (n,3)`` (in place) within ``1 +- aim`` times its
    ``rest`` length by moving its ends along it in proportion to their ``weight``, sweep after
    sweep until a sweep meets none past ``limit`` (of those that can move) or ``sweeps`` are
    done; returns the sweeps run."""
    lo, hi = 1.0 - aim, 1.0 + aim
    for sweep in range(sweeps):
        worst = 0.0
        for k in range(len(a)):
            i, j = a[k], b[k]
            wi, wj = weight[i], weight[j]
            if wi + wj <= 0.0:
                continue
            dx, dy, dz = P[j, 0] - P[i, 0], P[j, 1] - P[i, 1], P[j, 2] - P[i, 2]
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            worst = max(worst, abs(length / rest[k] - 1.0))
            target = min(max(length, lo * rest[k]), hi * rest[k])
            if target == length or length == 0.0:
                continue
            c = (length - target) / (length * (wi + wj))
            P[i, 0] += wi * c * dx
            P[i, 1] += wi * c * dy
            P[i, 2] += wi * c * dz
            P[j, 0] -= wj * c * dx
            P[j, 1] -= wj * c * dy
            P[j, 2] -= wj * c * dz
        if worst <= limit:
            return sweep
    return sweeps
