"""A clean stand-in for a character's surface: closed, evenly dense shells, for slicing.

Real characters are rarely one closed surface: eyes, teeth, hair cards, clothing layers and
separate shoes are shells of their own, game bodies are built of segments, and low-poly meshes
have a few hundred vertices. Plane sections of such a surface show extra, open or overlapping
loops. The proxy is what the union of all shells encloses: samples of every face, denser than
the cells, mark a voxel grid of :data:`VOXELS` cells along the longest extent (shells that touch
or overlap, a shoe on a leg, clothing on a body, become one wall), the inside is filled (eyes and
teeth vanish into the head; a wall with open cuts is sealed first by a small dilation), the
largest connected piece is kept (stray hair cards and floating props go; when what goes lay far
off and set the grid's extent, the grid is drawn again over the piece alone), and marching cubes
over the smoothed grid turns it back into one closed surface (closed a cell or two first if
its pieces touched too thinly to stay one shell; a segmented robot's arm or leg that still
falls apart stays as a closed shell of its own, and only bubbles of a few vertices go).

The grid is centred on the bounding box's centre, so a quarter turn about a coordinate axis or
a change of unit gives the same proxy turned or scaled.
"""

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.csgraph import connected_components
from skimage.measure import marching_cubes

from engine.errors import RigError

#: Voxels along the mesh's longest extent: a cell of 1/128 of a body's height (1.4 cm on an
#: adult) keeps a wrist or an ankle several cells thick and the gap between arms-down hands
#: and hips (a few cm) open, while the proxy stays near 20k vertices.
VOXELS = 128
#: Largest distance between neighbouring surface samples, in voxels: under half a cell, every
#: cell the surface passes through gets a sample, so each closed shell marks a sealed wall.
SPACING = 0.45
#: Iso-level of the smoothed occupancy the surface is drawn at: the outermost marked cells hold
#: the true surface, on average at their centres, where a step smoothed by a Gaussian of 0.7
#: cells reads 0.76; the usual 0.5 would draw it half a cell outside and merge the thighs early.
#: A wall only one cell thick peaks at 0.53 and fades out: a single-layer open dress or a hair
#: card leaves the proxy, and the legs or head inside it are sliced as if bare.
LEVEL = 0.76
#: Width of that Gaussian, in cells: it rounds the voxel staircase off without thinning a part
#: a few cells thick.
SMOOTH = 0.7
#: A closed body encloses 2 to 3.5 times as many cells as its wall marks at this resolution; a
#: filled grid under this many times its wall was not sealed (a mesh with open cuts).
FILLED = 1.5
#: Dilations tried, in cells, to seal such a wall before filling it (and eroded off again):
#: three close an open shoulder where an arm was cut off (10 cm across).
SEAL = 3
#: Share of the proxy's vertices under which a shell of its own is a bubble: smoothing can leave
#: a few vertices inside a thick part (dropped), but pieces that touched only along a cell's edge
#: (a segmented robot's limbs: a leg 5 %, an arm 10 %) fall apart under it ...
BUBBLE = 0.01
#: ... and are joined by closing the grid by up to this many cells first; pieces still apart
#: then stay, each a shell of the proxy.
BRIDGE = 2
#: When the largest piece spans less than this share of the faces' longest extent, something
#: far off (a stray card, a light, a prop set aside) set the cells: the grid is drawn again
#: over the faces within the piece's box, so a stray shell never coarsens the body's cells.
BODY_SHARE = 0.8
#: Empty cells around the marked ones, so the sealing and the smoothed surface stay inside the grid.
PAD = max(SEAL, BRIDGE) + 2


def proxy_surface(V, F):
    """The closed surface enclosed by all the shells of ``(V, F)``.

    Parameters
    ----------
    V : (n,3) float array
        Vertices, any unit.
    F : (m,3) int array
        Triangles; any number of shells, open or closed.

    Returns
    -------
    P : (p,3) float64 array
        Proxy vertices, same unit and frame as ``V``.
    T : (t,3) int64 array
        Proxy triangles: closed, consistently oriented shells, nearly always one.
    """
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    grid, origin, cell = _solid(V, F)
    marked = np.argwhere(grid)
    lo, hi = origin + (marked.min(axis=0) - PAD) * cell, origin + (marked.max(axis=0) + PAD) * cell
    if (hi - lo).max() < BODY_SHARE * VOXELS * cell:   # a stray shell far off set the cells
        inside = ((V[F] >= lo) & (V[F] <= hi)).all(axis=(1, 2))
        if inside.any():
            grid, origin, cell = _solid(V, F[inside])
    for r in range(BRIDGE + 1):
        solid = ndimage.binary_closing(grid, iterations=r) if r else grid
        field = ndimage.gaussian_filter(solid.astype(np.float32), SMOOTH)
        if not field.min() < LEVEL < field.max():   # a flat or a scattered mesh encloses nothing
            raise RigError("the mesh encloses no volume that could be a body (flat, or a few scattered "
                           "points): rig a closed humanoid, or give its joints", code="rig_not_humanoid")
        P, T, _, _ = marching_cubes(field, LEVEL, allow_degenerate=False)
        keep, joined = _big_shells(T, len(P))
        if joined:
            break
    index = np.cumsum(keep) - 1
    return origin + P[keep].astype(np.float64) * cell, index[T[keep[T[:, 0]]]].astype(np.int64)


def _solid(V, F):
    """The largest piece of what the faces ``F (m,3)`` over ``V (n,3)`` enclose, on a grid of
    :data:`VOXELS` cells along their longest extent: ``(grid, origin, cell)``, ``grid`` 3-d bool,
    ``origin (3,)`` the first cell's centre and ``cell`` its size (mesh units)."""
    used = V[np.unique(F)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    cell = (hi - lo).max() / VOXELS
    shape = np.ceil((hi - lo) / cell).astype(int) + 1 + 2 * PAD
    origin = 0.5 * (lo + hi) - 0.5 * (shape - 1) * cell      # cell centres symmetric about the centre
    samples = surface_samples(V, F, cell)
    idx = np.clip(np.rint((samples - origin) / cell).astype(np.int64), 0, shape - 1)
    grid = np.zeros(shape, dtype=bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    grid = _filled(grid)
    label, count = ndimage.label(grid)
    if count > 1:
        grid = label == 1 + np.argmax(np.bincount(label.ravel())[1:])
    return grid, origin, cell


def _filled(wall):
    """The cells of ``wall`` (3-d bool) with what they enclose: filled as marked if that fills
    :data:`FILLED` of it, else dilated first by 1 to :data:`SEAL` cells, filled and eroded back,
    with the least dilation that does."""
    for r in range(SEAL + 1):
        solid = ndimage.binary_fill_holes(ndimage.binary_dilation(wall, iterations=r) if r else wall)
        if r:
            solid = ndimage.binary_erosion(solid, iterations=r, border_value=0) | wall
        if solid.sum() >= FILLED * wall.sum():
            break
    return solid


def _big_shells(T, n):
    """Which of the ``n`` vertices of triangles ``T (t,3)`` lie on its largest shell or on shells
    over :data:`BUBBLE` of them, ``(n,)`` bool, and whether that is one shell."""
    graph = sp.coo_matrix((np.ones(2 * len(T)), (T[:, [0, 1]].ravel(), T[:, [1, 2]].ravel())), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    counts = np.bincount(label)
    big = counts > BUBBLE * n
    big[np.argmax(counts)] = True
    return big[label], big.sum() == 1


def surface_samples(V, F, cell):
    """``(s,3)`` points on the faces ``F (m,3)`` over ``V (n,3)`` and their vertices, no two
    neighbours more than ``SPACING * cell`` apart (mesh units).

    Each face is sampled on a barycentric grid of ``k`` steps per edge, ``k`` from its longest
    edge; faces are grouped by ``k`` so each group is one broadcast.
    """
    F = np.asarray(F, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    longest = np.max([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                      np.linalg.norm(a - c, axis=1)], axis=0)
    steps = np.maximum(1, np.ceil(longest / (SPACING * cell))).astype(np.int64)
    out = [V[np.unique(F)]]
    for k in np.unique(steps):
        i, j = np.triu_indices(k + 1)
        u, w = (j - i) / k, i / k                 # all (u, w) >= 0 with u + w <= 1
        faces = steps == k
        A, B, C = a[faces, None], b[faces, None], c[faces, None]
        out.append((A + u[None, :, None] * (B - A) + w[None, :, None] * (C - A)).reshape(-1, 3))
    return np.vstack(out)
