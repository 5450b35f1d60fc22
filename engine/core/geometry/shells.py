"""Many-shell characters: touching shells glued into one surface, loose shells bound to it.

A character is made of many connected components, *shells*: eyes, teeth, hair cards,
clothing over the body, separate shoes, rigid body segments, props. Everything here is
precomputed once per handle layout (KD-trees, nearest points on triangles); per frame only
gathers, products and one batched 3x3 SVD remain.

Glue
    A vertex whose distance to another shell's surface is at most ``TOUCH`` times its mean
    edge length (and at most ``TOUCH_MAX`` of the bounding-box diagonal) touches that shell:
    it gets a glue edge to the nearest corner of the nearest triangle there. The Laplacian
    (:mod:`engine.core.deformation.laplacian`) and the refinement's spokes (:mod:`engine.core.deformation.refine`)
    take glue edges as edges worth ``GLUE`` ordinary ones, so touching shells are one surface
    to every solve (a shoe and its leg, a shirt and the torso, the segments of a robot). Rest
    differential coordinates include the glue, so the rest pose and rigid motions stay exact.
    Two shells each held by one handle alone are not glued when both handles belong to a chain
    of parents and neither is the other's parent (:func:`unrelated_glue`): a segmented
    character's feet side by side touch without being joined.
Binding
    A *group* (shells joined by glue, or one shell) without any handle vertex cannot be
    solved. It is held at rest in the linear system and then bound to the nearest solved
    surface: each of its vertices ``v`` has its nearest point ``a`` there (a triangle and
    barycentrics) and its offset in that triangle's frame ``F`` (unit edge, normal x edge,
    unit normal, as columns). A large layer lying close to that surface (clothing: extent over
    ``LAYER_EXTENT`` of the solved surface's diagonal, median offset under ``LAYER_OFFSET`` of its extent)
    follows it vertex by vertex, ``p = a' + F' F^T (v - a)``. Any other group (eyes, teeth, a
    helmet, a shield) moves rigidly: by the rotation that best maps its anchor points ``a``
    and their triangle frames to the deformed ones (Kabsch; the frame term keeps the rotation
    determined when the anchors are few, coincident or collinear). Both maps are exact under a
    rigid motion of the solved surface.

Pieces
    A small shell that is solved without a handle of its own (glued to one that has: an
    armour plate, a buckle, a robot's segment) would be stretched by the free zone it is
    glued in, its own edges far shorter than the zone's. Each one whose bounding-box
    diagonal is under ``PIECE_EXTENT`` of the solved surface's moves rigidly instead, by the rotation
    that best maps its rest shape onto its solved positions (Kabsch about their centroids,
    its glued vertices weighing ``GLUED_FIT``); where that fit would lift a glued vertex more
    than ``PIECE_SLACK`` of the diagonal off its solved place (a bend too sharp for a rigid
    piece to stay on), the piece goes only that far towards its fit.

``pin=True`` keeps the earlier explicit choice: shells without a handle stay at rest and are
not glued to anything. Unreferenced vertices are always held at rest.
"""

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from engine.errors import DeformError

#: A vertex touches another shell within this many times its mean edge length ...
TOUCH = 0.5
#: ... and never farther than this fraction of the bounding-box diagonal.
TOUCH_MAX = 0.01
#: Weight of a glue edge in the Laplacian, in neighbours (and in the refinement's spokes, in mean
#: spoke weights): 1 let a robe panel of Madara glued at a few vertices drift 9% of the
#: height from the body in a 40 degree bend of a free waist, 4 halves that, 8 keeps it at 3%.
GLUE = 8.0
#: A group is a layer (bound per vertex) when its extent is over this fraction of the solved
#: surface's diagonal (:func:`body_diagonal`) ...
LAYER_EXTENT = 0.25
#: ... and its median distance to the solved surface under this fraction of its extent.
LAYER_OFFSET = 0.05
#: A carried shell (solved through glue, without a handle) whose bounding-box diagonal is under
#: this fraction of the solved surface's moves rigidly (:class:`Pieces`): Madara's hip plates, glued in
#: the free zone of the hip, stretched 1.05 as it bent; rigid, the gap to the body they touch
#: grows by at most 0.4 % of the height (RobotExpressive's segments).
PIECE_EXTENT = 0.1
#: Weight of a piece's glued vertices in its rigid fit, against 1 for the others.
GLUED_FIT = 10.0
#: How far a piece's fit may move its glued vertices off their solved places, fraction of
#: the solved surface's diagonal (:class:`Pieces`). At 0.004 Madara's belt knots, glued where the hip
#: bends, went only part way to their fits and stretched 1.65 (4-step walk strain 0.65 -> 0.46
#: at 0.005, with :func:`engine.core.rigging.humanoid.propose_handles` leaving such pieces out
#: of its handles; the gaps to the body they touch grow by 0.6 % of the height); at 0.006 the
#: robot's segments, bent by coarse handles, part 1.6 % of its height from their neighbours.
PIECE_SLACK = 0.005
#: Candidate triangles (nearest centroids) examined per nearest-point query.
_CANDIDATES = 8


class Shells:
    """How the shells of one mesh are glued and bound, for one set of constrained vertices.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
    constrained : (n,) bool array
        Vertices in some handle (any weight above zero).
    pin : bool
        Hold shells without a handle at rest, unglued, instead of binding them.
    owner : (n,) int array, optional
        Each vertex's handle (``-1`` for none), with ``related (h,h)`` bool: which handles a
        shell held by one handle alone may be glued to (:func:`unrelated_glue`).
    related : (h,h) bool array, optional

    Attributes
    ----------
    glue : (g,2) int64 array
        Glue edges, each once, smaller vertex first.
    degree : (n,) float array
        Neighbour weight of each vertex: 1 an edge, ``GLUE`` a glue edge (the Poisson form's
        row weights, :mod:`engine.core.deformation.systems`).
    carried : (c,) int array
        Solved vertices of shells without a handle (glued to a shell with one). Their
        smoothed mesh collapses toward the glue, so the deformer turns their detail with the
        handle-rotation blend instead of smoothed-mesh frames.
    held : (n,) bool array
        Vertices the linear system holds at rest: unreferenced ones, and every vertex of a
        group without a handle (bound afterwards unless ``pin``).
    binding : Binding or None
        How the held groups follow (``None`` with ``pin`` or when every group has a handle).
    pieces : Pieces or None
        The small carried shells, moved rigidly (``None`` when there are none).
    free_groups : int
        Groups without a handle (bound, or pinned with ``pin``).

    Raises
    ------
    DeformError
        ``unconstrained_component`` when no shell has a handle (and ``pin`` is off).
    """

    def __init__(self, mesh, constrained, pin=False, owner=None, related=None):
        V, F, n = mesh.vertices, mesh.faces, mesh.n_vertices
        shell = mesh.component_labels
        referenced = np.zeros(n, dtype=bool)
        referenced[F.ravel()] = True
        handled = np.bincount(shell, weights=constrained, minlength=shell.max() + 1)[shell] > 0
        glue = mesh.touching
        if owner is not None and len(glue):
            glue = glue[~unrelated_glue(glue, shell, owner, related)]
        if pin:
            glue = glue[handled[glue].all(axis=1)]
        self.glue = glue
        glued = np.bincount(glue.ravel(), minlength=n)   # glue edges per vertex
        self.degree = np.diff(mesh.adjacency.indptr) + GLUE * glued
        group = shell
        if len(glue):
            G = sp.csr_matrix((np.ones(len(glue)), (glue[:, 0], glue[:, 1])), shape=(n, n))
            group = connected_components(mesh.adjacency + G, directed=False)[1]
        solved = (np.bincount(group, weights=constrained, minlength=group.max() + 1)[group] > 0) & referenced
        self.held = ~solved
        self.carried = np.flatnonzero(solved & ~handled)
        size = body_diagonal(V, solved, mesh.bbox_diagonal)
        self.pieces = Pieces.small(V, self.carried, shell[self.carried], glued[self.carried] > 0,
                                   PIECE_EXTENT * size, PIECE_SLACK * size)
        loose = self.held & referenced
        self.free_groups = len(np.unique(group[loose]))
        self.binding = None
        if not loose.any():
            return
        if not solved.any():
            if pin:
                return
            raise DeformError(f"none of the mesh's {len(np.unique(shell[referenced]))} shells (connected "
                              "components) has a handle, so its position is undetermined: add a handle",
                              code="unconstrained_component", vertices=int(loose.sum()),
                              sample_vertex=int(np.flatnonzero(loose)[0]))
        if not pin:
            bound = np.flatnonzero(loose)
            surface = F[solved[F].all(axis=1)]
            self.binding = Binding(V, surface, bound, np.unique(group[bound], return_inverse=True)[1], size)


class Pieces:
    """Shells moved rigidly onto their solved positions (module docstring).

    Parameters
    ----------
    V : (n,3) float array
        Rest positions.
    vertices : (p,) int array
        The pieces' vertices.
    groups : (p,) int array
        Their piece, ``0 .. G-1``.
    glued : (p,) bool array
        Vertices with a glue edge: they count :data:`GLUED_FIT` times more in the fit, so a
        piece stays on where it touches the body.
    slack : float
        How far (mesh units) the fit may move a glued vertex off its solved place: a piece
        whose fit would move one farther (a collar glued to a neck that bends) goes that
        share of the way from its solved shape to the fitted one.
    """

    def __init__(self, V, vertices, groups, glued, slack):
        self.vertices, self._g, self._slack, self._glued = vertices, groups, slack, glued
        weights = np.where(glued, GLUED_FIT, 1.0)
        self._sum = _group_sum(groups, weights)
        self._mean = sp.diags(1.0 / np.bincount(groups, weights=weights)) @ self._sum   # weighted centroids
        self._rest = V[vertices] - (self._mean @ V[vertices])[groups]     # v - centroid

    @classmethod
    def small(cls, V, carried, shells, glued, extent, slack):
        """The pieces among the ``carried (c,)`` vertices of ``shells (c,)`` whose bounding-box
        diagonal is under ``extent`` (mesh units), or ``None``; ``glued (c,)`` flags those
        with a glue edge; ``slack`` as for the class."""
        if not len(carried):
            return None
        groups = np.unique(shells, return_inverse=True)[1]
        keep = (group_diagonals(V[carried], groups) < extent)[groups]
        if not keep.any():
            return None
        return cls(V, carried[keep], np.unique(groups[keep], return_inverse=True)[1], glued[keep], slack)

    def apply(self, P):
        """Replace the pieces' rows of ``P`` ``(n,3)`` by their rest shapes best fitted to them, in place."""
        moved = P[self.vertices]
        centre = self._mean @ moved
        R = _rotations(self._sum, np.einsum("bi,bj->bij", self._rest, moved - centre[self._g]))
        fitted = np.einsum("bij,bj->bi", R[self._g], self._rest) + centre[self._g]
        off = np.zeros(len(centre))
        np.maximum.at(off, self._g[self._glued], np.linalg.norm(fitted - moved, axis=1)[self._glued])
        share = np.minimum(1.0, self._slack / np.maximum(off, 1e-300))[self._g, None]
        P[self.vertices] = moved + share * (fitted - moved)
        return P


class Binding:
    """Vertices of groups without a handle, bound to the solved surface (module docstring).

    Parameters
    ----------
    V : (n,3) float array
        Rest positions.
    surface : (s,3) int array
        The solved triangles, to bind to.
    vertices : (b,) int array
        The bound vertices.
    groups : (b,) int array
        Their group, ``0 .. G-1``.
    diagonal : float
        The solved surface's bounding-box diagonal (:func:`body_diagonal`), mesh units.

    Attributes
    ----------
    layers : (G,) bool array
        Groups bound vertex by vertex; the others move rigidly.
    """

    def __init__(self, V, surface, vertices, groups, diagonal):
        distance, triangle, bary = nearest_points(V, surface, V[vertices])
        self.vertices, self.groups = vertices, groups
        self._corners = surface[triangle]                       # (b,3) anchor triangles
        self._bary = bary                                       # (b,3)
        anchors = np.einsum("bk,bkd->bd", bary, V[self._corners])
        frames = triangle_frames(V, self._corners)
        self._offset = np.einsum("bdk,bd->bk", frames, V[vertices] - anchors)   # F^T (v - a)
        size = np.bincount(groups)
        extent = group_diagonals(V[vertices], groups)
        offset = distance[np.lexsort((distance, groups))[np.cumsum(size) - size + (size - 1) // 2]]  # medians
        self.layers = (extent > LAYER_EXTENT * diagonal) & (offset < LAYER_OFFSET * extent)
        rigid = ~self.layers[groups]
        self._layer, self._rigid = np.flatnonzero(~rigid), np.flatnonzero(rigid)
        self._layer_rows, self._rigid_rows = vertices[self._layer], vertices[self._rigid]   # rows of P written
        self._layer_offset = self._offset[self._layer]
        self._g = g = groups[self._rigid]
        self._sum = _group_sum(g, np.ones(len(g)), len(size))
        self._mean = sp.diags(1.0 / size) @ self._sum
        rest = anchors[self._rigid]
        centre = self._mean @ rest
        self._rest_spread = rest - centre[g]                          # a - mean a
        self._rest_frames = frames[self._rigid]
        self._frame_weight = ((0.5 * extent[g]) ** 2)[:, None, None]  # s^2, mesh units squared
        self._rest_relative = V[vertices[self._rigid]] - centre[g]    # v - mean a

    def apply(self, P):
        """Write the bound vertices' rows of ``P`` ``(n,3)`` from its solved rows, in place."""
        corners = P[self._corners]                                   # (b,3,3)
        anchors = np.einsum("bk,bkd->bd", self._bary, corners)
        frames = _frames(corners[:, 0], corners[:, 1], corners[:, 2])
        layer = self._layer
        P[self._layer_rows] = anchors[layer] + np.einsum("bdk,bk->bd", frames[layer], self._layer_offset)
        moved = anchors[self._rigid]
        centre = self._mean @ moved
        centres = centre[self._g]
        R = _rotations(self._sum, np.einsum("bi,bj->bij", self._rest_spread, moved - centres)
                       + self._frame_weight * np.einsum("bik,bjk->bij", self._rest_frames, frames[self._rigid]))
        P[self._rigid_rows] = np.einsum("bij,bj->bi", R[self._g], self._rest_relative) + centres
        return P


def _group_sum(groups, weights, count=None):
    """``(G,p)`` sparse: row ``g`` sums the ``weights``-weighted rows of group ``g`` of ``groups (p,)``."""
    count = groups.max() + 1 if count is None else count
    return sp.csr_matrix((weights, (groups, np.arange(len(groups)))), shape=(count, len(groups)))


def group_boxes(points, groups):
    """``(lo (G,3), hi (G,3))``: the bounding box of each group ``0 .. G-1`` of ``points (p,3)``."""
    count = groups.max() + 1
    lo, hi = np.full((count, 3), np.inf), np.full((count, 3), -np.inf)
    np.minimum.at(lo, groups, points)
    np.maximum.at(hi, groups, points)
    return lo, hi


def body_diagonal(V, solved, whole):
    """The bounding-box diagonal of the solved vertices (``solved (n,) bool`` over ``V (n,3)``),
    mesh units, or ``whole`` (the mesh's) if none is: the scale of what counts as a small piece
    or a layer, so that a loose card or stray shell far off, which widens the mesh's box, does
    not make the body's own clothing small pieces (Ely with a card five heights away: the
    walk's strain 0.30 -> 0.72 by the mesh's diagonal)."""
    return float(np.linalg.norm(np.ptp(V[solved], axis=0))) if solved.any() else whole


def group_diagonals(points, groups):
    """``(G,)`` the bounding-box diagonal of each group ``0 .. G-1`` of ``points (p,3)``."""
    lo, hi = group_boxes(points, groups)
    return np.linalg.norm(hi - lo, axis=1)


def _rotations(group_sum, products):
    """``(G,3,3)`` Kabsch rotations ``V U^T`` (no reflection) of the per-group sums, by
    ``group_sum (G,p)``, of the cross-covariance terms ``products (p,3,3)``."""
    H = (group_sum @ products.reshape(-1, 9)).reshape(-1, 3, 3)
    U, _, Vt = np.linalg.svd(H)
    Vt[:, 2] *= np.where(np.linalg.det(U) * np.linalg.det(Vt) < 0, -1.0, 1.0)[:, None]
    return np.swapaxes(Vt, 1, 2) @ np.swapaxes(U, 1, 2)


def unrelated_glue(glue, shell, owner, related):
    """``(g,)`` bool over the glue edges ``(g,2)``: those joining two shells of ``shell (n,)``
    that are each held by one handle alone (``owner (n,)``, each vertex's handle or ``-1``),
    two handles that ``related (h,h)`` says are no kin (the two feet of a segmented
    character, side by side at rest: glued, the free toes of each were pulled to the other
    as they parted, strain 2.5)."""
    count = shell.max() + 1
    held = owner >= 0
    pairs = np.unique(np.stack([shell[held], owner[held]]), axis=1)      # (2,k) shell, handle
    holders = np.bincount(pairs[0], minlength=count)
    alone = np.full(count, -1)
    alone[pairs[0]] = np.where(holders[pairs[0]] == 1, pairs[1], -1)
    a, b = alone[shell[glue[:, 0]]], alone[shell[glue[:, 1]]]
    both = (a >= 0) & (b >= 0)
    out = np.zeros(len(glue), dtype=bool)
    out[both] = ~related[a[both], b[both]]
    return out


def touching_pairs(mesh, referenced):
    """Glue edges ``(g,2)`` int64 between touching shells (module docstring), each once.

    One pass per shell: a KD-tree of its triangle centroids, queried by the referenced
    vertices of other shells inside its padded bounding box (found with one KD-tree of all
    vertices, so a pass costs in proportion to the shell and its surroundings)."""
    V, F = mesh.vertices, mesh.faces
    shell = mesh.component_labels
    face_shell = shell[F[:, 0]]
    order = np.argsort(face_shell, kind="stable")
    shells, starts = np.unique(face_shell[order], return_index=True)
    if len(shells) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    E = mesh.edges
    length = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    mean_edge = (np.bincount(E.ravel(), weights=np.repeat(length, 2), minlength=len(V))
                 / np.maximum(np.bincount(E.ravel(), minlength=len(V)), 1))
    reach = np.minimum(TOUCH * mean_edge, TOUCH_MAX * mesh.bbox_diagonal)
    pad = reach.max()
    best = np.full(len(V), np.inf)
    partner = np.full(len(V), -1)
    everything = cKDTree(V)
    for s, faces in zip(shells, np.split(F[order], starts[1:])):
        corners = V[faces].reshape(-1, 3)
        lo, hi = corners.min(axis=0) - pad, corners.max(axis=0) + pad
        near = np.asarray(everything.query_ball_point(0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo)), dtype=np.int64)
        query = near[((V[near] >= lo) & (V[near] <= hi)).all(axis=1) & referenced[near] & (shell[near] != s)]
        if not len(query):
            continue
        distance, triangle, bary = nearest_points(V, faces, V[query])
        closer = (distance <= reach[query]) & (distance < best[query])
        best[query[closer]] = distance[closer]
        partner[query[closer]] = faces[triangle[closer], np.argmax(bary[closer], axis=1)]
    glued = np.flatnonzero(partner >= 0)
    pairs = np.sort(np.stack([glued, partner[glued]], axis=1), axis=1)
    return np.unique(pairs, axis=0).astype(np.int64).reshape(-1, 2)


def nearest_points(V, F, points):
    """Nearest points on triangles ``F`` ``(m,3)`` (positions ``V`` ``(n,3)``) to ``points`` ``(k,3)``.

    Examines the triangles with the ``_CANDIDATES`` nearest centroids of each point, which
    finds the nearest one unless the triangles around it differ much in size.

    Returns
    -------
    distance : (k,) float array
        Mesh units.
    triangle : (k,) int array
        Row of ``F``.
    bary : (k,3) float array
        Barycentric coordinates of the nearest point in that triangle.
    """
    k = min(_CANDIDATES, len(F))
    candidates = cKDTree(V[F].mean(axis=1)).query(points, k=k)[1].reshape(len(points), k)
    return _nearest_of(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(V, dtype=np.float64),
                       np.ascontiguousarray(F, dtype=np.int64), np.ascontiguousarray(candidates, dtype=np.int64))


@njit(cache=True)
def _nearest_of(points, V, F, candidates):
    """``(distance (k,), triangle (k,), bary (k,3))``: for each point the nearest of its
    ``candidates (k,c)`` triangles (rows of ``F``), compiled: the array version took 0.42 s of
    the Y Bot's 1.2 s deformer build (95 shells)."""
    k = len(points)
    distance = np.empty(k)
    triangle = np.empty(k, dtype=np.int64)
    bary = np.empty((k, 3))
    for i in range(k):
        p = points[i]
        distance[i] = np.inf
        for t in candidates[i]:
            a, b, c = V[F[t, 0]], V[F[t, 1]], V[F[t, 2]]
            u, v, w = _closest_bary(p, a, b, c)
            dx = p[0] - (u * a[0] + v * b[0] + w * c[0])
            dy = p[1] - (u * a[1] + v * b[1] + w * c[1])
            dz = p[2] - (u * a[2] + v * b[2] + w * c[2])
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            if d < distance[i]:
                distance[i], triangle[i] = d, t
                bary[i, 0], bary[i, 1], bary[i, 2] = u, v, w
    return distance, triangle, bary


@njit(cache=True, inline="always")
def _closest_bary(p, a, b, c):
    """Barycentric coordinates of the point of triangle ``(a, b, c)`` closest to ``p`` (each
    ``(3,)``), by the Voronoi regions of corners, edges and face (Ericson, *Real-Time Collision
    Detection*, 5.1.5); a degenerate triangle gives a corner or an edge's point."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    d1 = ab0 * (p[0] - a[0]) + ab1 * (p[1] - a[1]) + ab2 * (p[2] - a[2])
    d2 = ac0 * (p[0] - a[0]) + ac1 * (p[1] - a[1]) + ac2 * (p[2] - a[2])
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0
    d3 = ab0 * (p[0] - b[0]) + ab1 * (p[1] - b[1]) + ab2 * (p[2] - b[2])
    d4 = ac0 * (p[0] - b[0]) + ac1 * (p[1] - b[1]) + ac2 * (p[2] - b[2])
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0
    d5 = ab0 * (p[0] - c[0]) + ab1 * (p[1] - c[1]) + ab2 * (p[2] - c[2])
    d6 = ac0 * (p[0] - c[0]) + ac1 * (p[1] - c[1]) + ac2 * (p[2] - c[2])
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / _nonzero(d1 - d3)
        return 1.0 - t, t, 0.0
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / _nonzero(d2 - d6)
        return 1.0 - t, 0.0, t
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 >= d3 and d5 >= d6:
        t = (d4 - d3) / _nonzero((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - t, t
    total = _nonzero(va + vb + vc)
    v, w = vb / total, vc / total
    return 1.0 - v - w, v, w


def triangle_frames(P, corners):
    """Orthonormal frames ``(k,3,3)`` of triangles ``corners`` ``(k,3)`` over positions ``P``
    ``(n,3)``: columns the unit first edge, normal x edge and the unit normal (a collapsed
    triangle gets zero columns, never NaN)."""
    return _frames(*(P[corners[:, i]] for i in range(3)))


def _frames(a, b, c):
    """:func:`triangle_frames` of triangles with corners ``a, b, c`` ``(k,3)`` each."""
    edge = _unit(b - a)
    normal = _unit(np.cross(b - a, c - a))
    return np.stack([edge, np.cross(normal, edge), normal], axis=2)


def _unit(x):
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-300)


@njit(cache=True, inline="always")
def _nonzero(x):
    return x if abs(x) > 1e-300 else 1e-300
