"""Local inner diameter of a closed mesh, and where the body is limb-like enough to be solid.

For each vertex a ray is cast inwards along the vertex normal; the first hit is the local
inner diameter (a tube of radius ``r`` gives ``2 r``). Rays that escape (open meshes, stray
normals) take the median of the others, and the field is diffused over a quarter of the
median diameter, which removes the ray-to-ray noise of scans at any resolution. The rays are
cast by :mod:`engine.core.geometry.raycast` (compiled, no Open3D: the library never loads it to deform).

:func:`solidity` turns the diameter into the refinement's material: where the diameter is
locally uniform (a limb, a tube) the body bends like a solid rod; where it changes (joints,
where a limb meets the torso, scan relief) it folds like skin, which is what surface ARAP
and the ARAP-energy measure reward there.
"""

import numpy as np
import scipy.sparse as sp
from numba import njit

from engine.core.deformation.frames import vertex_normals
from engine.core.geometry.raycast import first_hits

#: Diffusion radius as a fraction of the median inner diameter.
SMOOTHING = 0.25
#: Never more neighbour-averaging passes than this (fine meshes with fat parts).
_MAX_PASSES = 400


def inner_diameter(mesh):
    """Inner diameter at every vertex, ``(n,)`` float, mesh units (see the module docstring)."""
    V, F = mesh.vertices, mesh.faces
    N = vertex_normals(V, F, mesh.n_vertices)
    hit = first_hits(V, F, V - 1e-6 * mesh.bbox_diagonal * N, -N)
    ok = np.isfinite(hit) & (hit > 0)
    d = np.where(ok, hit, np.median(hit[ok]) if ok.any() else mesh.bbox_diagonal)
    return Diffusion(mesh, SMOOTHING * np.median(d))(d)


def solidity(mesh, diameter, skin=0.1, solid=1.0, gradient=0.3):
    """Per-vertex solidity ``(n,)``: ``solid`` where ``diameter`` is uniform, ``skin`` where it varies.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
    diameter : (n,) float array
        From :func:`inner_diameter`.
    skin, solid : float
        Bending thickness as a fraction of the diameter at joints and along limbs.
    gradient : float
        Diameter change per unit length (dimensionless) at and above which a vertex is skin;
        below it the solidity rises linearly to ``solid`` at zero change. At 0.3 a body's
        knees and elbows, where a limb narrows and widens again, bend mostly like skin, while
        tubes and other limbs of even width stay solid (0.5 left SMPL's knees three-quarters
        solid: walk strain 0.27 behind the knee against 0.24; 0.25 lets a coarse tube's
        handle ends soften and its bend kink).
    """
    E = mesh.edges
    V = mesh.vertices
    slope = np.abs(diameter[E[:, 0]] - diameter[E[:, 1]]) / np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    steepest = np.zeros(mesh.n_vertices)
    np.maximum.at(steepest, E[:, 0], slope)
    np.maximum.at(steepest, E[:, 1], slope)
    steepest = Diffusion(mesh, SMOOTHING * np.median(diameter))(steepest)
    limb = np.clip(1.0 - steepest / gradient, 0.0, 1.0)
    return skin + (solid - skin) * limb


class Diffusion:
    """Explicit diffusion over ``radius``: ``(radius / mean edge)^2`` neighbour-averaging
    passes, at most ``limit``."""

    def __init__(self, mesh, radius, limit=_MAX_PASSES):
        A = (mesh.adjacency + sp.eye(mesh.n_vertices)).tocsr()   # ones: a row's weights are equal
        self._ring = (A.indptr, A.indices, 1.0 / np.asarray(A.sum(axis=1)).ravel())
        self.average = (sp.diags(self._ring[2]) @ A).tocsr()
        E = mesh.edges
        edge = np.linalg.norm(mesh.vertices[E[:, 0]] - mesh.vertices[E[:, 1]], axis=1).mean()
        self.passes = int(min(np.ceil((radius / edge) ** 2), limit))

    def __call__(self, x):
        """``x`` ``(n,)`` or ``(n,k)`` after :attr:`passes` averagings; up to :data:`BLOCK`
        columns go through one sweep of the matrix a pass (:func:`_average_block`)."""
        x = np.asarray(x)
        if x.ndim == 2 and 1 < x.shape[1] <= BLOCK and self.passes:
            block = np.zeros((len(x), BLOCK))
            block[:, :x.shape[1]] = x
            return _average_block(*self._ring, block, self.passes)[:, :x.shape[1]]
        for _ in range(self.passes):
            x = self.average @ x
        return x


#: Columns :class:`Diffusion` averages in one compiled sweep a pass (a vertex's normal and one
#: more value): 2.2 ms for 17 passes at 14k vertices, against 3.7 ms through scipy's product
#: (2.6 ms with a weight read for every entry; in a retarget, whose solves evict it from the
#: caches, 2.2 against 4.6 ms).
BLOCK = 4


@njit(cache=True, nogil=True)
def _average_block(indptr, indices, scale, X, passes):
    """``A^passes X`` for ``X (n, BLOCK)`` and ``A`` the CSR pattern (``indptr``, ``indices``)
    whose row ``i`` weighs each of its entries ``scale[i]``: a ring's mean, summed first and
    scaled once, each row's four sums kept in scalars."""
    src, dst = X.copy(), np.empty_like(X)
    for _ in range(passes):
        for i in range(len(src)):
            s0 = s1 = s2 = s3 = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                s0 += src[j, 0]
                s1 += src[j, 1]
                s2 += src[j, 2]
                s3 += src[j, 3]
            w = scale[i]
            dst[i, 0], dst[i, 1], dst[i, 2], dst[i, 3] = w * s0, w * s1, w * s2, w * s3
        src, dst = dst, src
    return src
