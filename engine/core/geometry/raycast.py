"""First hits of rays on a triangle mesh, with a uniform grid and compiled traversal (no Open3D).

The library needs ray casts at build time (a mesh's inner diameter, :mod:`engine.core.deformation.thickness`)
and must not load Open3D for them, so this is a small exact caster: triangles are binned into
a uniform grid of about ``cells_per_triangle`` cells per triangle over the bounding box, each ray
walks the cells it crosses in order (Amanatides and Woo's traversal), and each triangle in a
cell is tested with the Moeller-Trumbore intersection. A ray stops at the first cell whose
entry lies beyond the nearest hit found so far.

Examples
--------
>>> import numpy as np
>>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); F = np.array([[0, 1, 2]])
>>> first_hits(V, F, np.array([[0.2, 0.2, 1.0]]), np.array([[0.0, 0.0, -1.0]])).tolist()
[1.0]
"""

import numpy as np
from numba import njit

#: Barycentric slack: a ray through a shared edge or vertex hits one of its triangles despite rounding.
_EDGE = 1e-9


def first_hits(V, F, origins, directions, cells_per_triangle=4.0):
    """Distance along each ray to its first hit, ``(k,)`` float (``inf`` for a miss).

    Parameters
    ----------
    V : (n,3) float array
    F : (m,3) int array
    origins, directions : (k,3) float arrays
        Rays; directions need not be unit (distances are in units of their length).
    cells_per_triangle : float
        Grid resolution: about this many cells per triangle.
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    lo, hi = V.min(axis=0), V.max(axis=0)
    span = np.maximum(hi - lo, 1e-12 * max(float((hi - lo).max()), 1e-300))
    cell = (np.prod(span) / max(cells_per_triangle * len(F), 1.0)) ** (1.0 / 3.0)
    dims = np.clip(np.ceil(span / cell), 1, 1024).astype(np.int64)
    start, items = _bin(V, F, lo, span / dims, dims)
    out = np.empty(len(origins))
    _cast(V, F, lo, span / dims, dims, start, items, np.ascontiguousarray(origins, dtype=np.float64),
          np.ascontiguousarray(directions, dtype=np.float64), out)
    return out


@njit(cache=True)
def _bin(V, F, lo, size, dims):
    """CSR lists ``(start (cells+1,), items)`` of the triangles whose bounding box meets each cell."""
    cells = dims[0] * dims[1] * dims[2]
    count = np.zeros(cells + 1, dtype=np.int64)
    ranges = np.empty((len(F), 6), dtype=np.int64)
    for f in range(len(F)):
        for a in range(3):
            tlo, thi = np.inf, -np.inf
            for c in range(3):
                x = V[F[f, c], a]
                tlo, thi = min(tlo, x), max(thi, x)
            ranges[f, a] = min(max(int((tlo - lo[a]) / size[a]), 0), dims[a] - 1)
            ranges[f, 3 + a] = min(max(int((thi - lo[a]) / size[a]), 0), dims[a] - 1)
        for i in range(ranges[f, 0], ranges[f, 3] + 1):
            for j in range(ranges[f, 1], ranges[f, 4] + 1):
                for k in range(ranges[f, 2], ranges[f, 5] + 1):
                    count[(i * dims[1] + j) * dims[2] + k + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    items = np.empty(start[-1], dtype=np.int64)
    for f in range(len(F)):
        for i in range(ranges[f, 0], ranges[f, 3] + 1):
            for j in range(ranges[f, 1], ranges[f, 4] + 1):
                for k in range(ranges[f, 2], ranges[f, 5] + 1):
                    c = (i * dims[1] + j) * dims[2] + k
                    items[fill[c]] = f
                    fill[c] += 1
    return start, items


@njit(cache=True)
def _hit(V, F, f, o, d):
    """Moeller-Trumbore: distance along ``o + t d`` to triangle ``f``, or ``inf``. Scalars
    throughout: array temporaries would allocate on the heap for every triangle tested."""
    a, b, c = F[f, 0], F[f, 1], F[f, 2]
    ax, ay, az = V[a, 0], V[a, 1], V[a, 2]
    e1x, e1y, e1z = V[b, 0] - ax, V[b, 1] - ay, V[b, 2] - az
    e2x, e2y, e2z = V[c, 0] - ax, V[c, 1] - ay, V[c, 2] - az
    px, py, pz = d[1] * e2z - d[2] * e2y, d[2] * e2x - d[0] * e2z, d[0] * e2y - d[1] * e2x
    det = e1x * px + e1y * py + e1z * pz
    if abs(det) < 1e-300:
        return np.inf
    inv = 1.0 / det
    sx, sy, sz = o[0] - ax, o[1] - ay, o[2] - az
    u = (sx * px + sy * py + sz * pz) * inv
    if u < -_EDGE or u > 1.0 + _EDGE:
        return np.inf
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    v = (d[0] * qx + d[1] * qy + d[2] * qz) * inv
    if v < -_EDGE or u + v > 1.0 + _EDGE:
        return np.inf
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    return t if t > 0.0 else np.inf


@njit(cache=True)
def _cast(V, F, lo, size, dims, start, items, origins, directions, out):
    """Serial: the parallel kernel was no faster on 43k rays (42 ms either way), and its OpenMP
    thread pool would not survive the engine's fork of a job (:mod:`engine.server.forked`)."""
    for r in range(len(origins)):
        o, d = origins[r], directions[r]
        # clip the ray to the grid's box: [t0, t1]
        t0, t1 = 0.0, np.inf
        for a in range(3):
            bmin, bmax = lo[a], lo[a] + size[a] * dims[a]
            if abs(d[a]) < 1e-300:
                if o[a] < bmin or o[a] > bmax:
                    t0, t1 = 1.0, 0.0
            else:
                ta, tb = (bmin - o[a]) / d[a], (bmax - o[a]) / d[a]
                t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        best = np.inf
        if t0 <= t1 and t1 < np.inf:   # a zero direction (a vertex without a normal) hits nothing
            cell = np.empty(3, dtype=np.int64)
            step = np.empty(3, dtype=np.int64)
            t_next = np.empty(3)
            t_delta = np.empty(3)
            for a in range(3):
                x = o[a] + t0 * d[a]
                cell[a] = min(max(int((x - lo[a]) / size[a]), 0), dims[a] - 1)
                if d[a] > 0:
                    step[a] = 1
                    t_next[a] = (lo[a] + (cell[a] + 1) * size[a] - o[a]) / d[a]
                    t_delta[a] = size[a] / d[a]
                elif d[a] < 0:
                    step[a] = -1
                    t_next[a] = (lo[a] + cell[a] * size[a] - o[a]) / d[a]
                    t_delta[a] = -size[a] / d[a]
                else:
                    step[a] = 0
                    t_next[a] = np.inf
                    t_delta[a] = np.inf
            t_enter = t0
            while t_enter <= best:
                c = (cell[0] * dims[1] + cell[1]) * dims[2] + cell[2]
                for k in range(start[c], start[c + 1]):
                    best = min(best, _hit(V, F, items[k], o, d))
                a = 0
                if t_next[1] < t_next[a]:
                    a = 1
                if t_next[2] < t_next[a]:
                    a = 2
                t_enter = t_next[a]
                cell[a] += step[a]
                if cell[a] < 0 or cell[a] >= dims[a] or t_enter > t1:
                    break
                t_next[a] += t_delta[a]
        out[r] = best
