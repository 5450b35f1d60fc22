"""Plane cross-sections of a closed triangle mesh: the loops a plane cuts, with centroids and lengths.

A plane ``x . normal = offset`` splits the vertices into those at or above it and those
below. An edge crosses the plane when its ends are on different sides; every face then has
zero or two crossing edges, and linking the two crossing edges of each face chains them into
closed loops, one per connected piece of the section (a leg, an arm, the torso). This is
exact whatever the mesh density, and cheap: many parallel planes are cut together, with two
binary searches per edge and one connected-components call for all of them.

Each loop also gets its signed area: every segment is run along ``normal x N`` (``N`` its
face's normal, outward on a consistently oriented surface, and turned outward if the whole
surface encloses a negative volume), so an outer boundary runs counter-clockwise seen from
the normal's tip and counts positive, and a hole (the inside of a shoe or a robe open at the
bottom, a cavity) counts negative.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from engine.core.geometry.rows import unique_rows


@dataclass
class Section:
    """The loops of one plane section.

    ``offset`` is the plane's position along its normal (mesh units); ``centroids (k,3)``
    the length-weighted centres of its ``k`` loops, ``lengths (k,)`` their perimeters (mesh
    units), ``areas (k,)`` their signed areas (mesh units squared; negative for holes), loops
    sorted by decreasing perimeter.
    """

    offset: float
    centroids: np.ndarray
    lengths: np.ndarray
    areas: np.ndarray

    @property
    def count(self):
        return len(self.lengths)


class Slicer:
    """Cuts one mesh by many planes; builds the edge table once.

    Parameters
    ----------
    vertices : (n,3) float array
    faces : (m,3) int array
        A closed (watertight) surface; open borders give open chains, still counted as loops.
    """

    def __init__(self, vertices, faces):
        self.V = np.asarray(vertices, dtype=np.float64)
        F = np.asarray(faces, dtype=np.int64)
        corners = np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1).reshape(-1, 2)
        half = np.sort(corners, axis=1)
        first, inverse, uses = unique_rows(half)
        edges = half[first]
        self.edge_faces = np.argsort(inverse, kind="stable") // 3   # faces of edge e: edge_faces[ptr[e]:ptr[e + 1]]
        self.ptr = np.concatenate([[0], np.cumsum(uses)])
        self.a, self.b = np.ascontiguousarray(edges[:, 0]), np.ascontiguousarray(edges[:, 1])   # (E,) ends
        a, b, c = (self.V[F[:, k]] for k in range(3))
        self.normals = np.cross(b - a, c - a)                        # (m,3), twice the face areas
        if np.einsum("ij,ij->", a, self.normals) < 0:                # encloses a negative volume
            self.normals = -self.normals

    def section(self, normal, offset):
        """The :class:`Section` of the plane ``x . normal = offset`` (``normal (3,)`` unit)."""
        return self.sections(normal, [offset])[0]

    def sections(self, normal, offsets):
        """One :class:`Section` per offset ``(k,)`` along ``normal`` (``(3,)`` unit), in one pass.

        Edge ``e`` crosses the plane at ``o`` when ``lo[e] < o <= hi[e]`` (its ends' heights),
        so it crosses a run of the sorted offsets: one crossing point per (edge, plane) pair.
        A face that a plane cuts holds exactly two of them, which join into a segment; one
        connected-components call then labels the loops of every plane at once.
        """
        h = self.V @ np.asarray(normal, dtype=np.float64)
        offsets = np.asarray(offsets, dtype=np.float64).ravel()
        order = np.argsort(offsets, kind="stable")
        planes = offsets[order]
        ha, hb = h[self.a], h[self.b]
        low, high = np.minimum(ha, hb), np.maximum(ha, hb)
        # only edges within the planes' span can cross one: the sorted search runs on those alone
        near = np.flatnonzero((high >= planes[0]) & (low < planes[-1])) if len(planes) else np.zeros(0, np.int64)
        first = np.searchsorted(planes, low[near], side="right")
        last = np.searchsorted(planes, high[near], side="right")
        edge, plane = _runs(first, last)                    # the crossing points
        edge = near[edge]
        a, b = self.a[edge], self.b[edge]
        s = (planes[plane] - h[a]) / (h[b] - h[a])
        points = self.V[a] + s[:, None] * (self.V[b] - self.V[a])

        point, slot = _runs(self.ptr[edge], self.ptr[edge + 1])   # each point once per face of its edge
        key = self.edge_faces[slot] * len(planes) + plane[point]
        by_face = np.argsort(key, kind="stable")
        cut = point[by_face].reshape(-1, 2)                       # the two points of a cut face
        face = self.edge_faces[slot[by_face[::2]]]

        k = len(edge)
        graph = sp.coo_matrix((np.ones(len(cut)), (cut[:, 0], cut[:, 1])), shape=(k, k))
        count, label = connected_components(graph, directed=False)
        seg = np.linalg.norm(points[cut[:, 0]] - points[cut[:, 1]], axis=1)
        loop = label[cut[:, 0]]
        lengths = np.bincount(loop, weights=seg, minlength=count).astype(np.float64)   # float when empty too
        mid = 0.5 * (points[cut[:, 0]] + points[cut[:, 1]])
        sums = np.stack([np.bincount(loop, weights=seg * mid[:, i], minlength=count) for i in range(3)], axis=1)
        n = np.asarray(normal, dtype=np.float64)
        step = points[cut[:, 1]] - points[cut[:, 0]]
        run = np.sign(np.einsum("ij,ij->i", step, np.cross(n, self.normals[face])))
        origin = n * planes[plane[cut[:, 0]], None]                # a point of each segment's plane
        twice = run * (np.cross(points[cut[:, 0]] - origin, points[cut[:, 1]] - origin) @ n)
        areas = 0.5 * np.bincount(loop, weights=twice, minlength=count)
        loop_plane = np.zeros(count, dtype=np.int64)
        loop_plane[label] = plane
        kept = np.flatnonzero(lengths > 0)
        kept = kept[np.lexsort((-lengths[kept], loop_plane[kept]))]   # by plane, longest first
        bounds = np.searchsorted(loop_plane[kept], np.arange(len(planes) + 1))
        result = [None] * len(planes)
        for i, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
            loops = kept[lo:hi]
            result[order[i]] = Section(float(planes[i]), sums[loops] / lengths[loops, None], lengths[loops],
                                       areas[loops])
        return result


def _runs(first, last):
    """The members of the half-open index runs ``[first[i], last[i])`` (``(n,)`` int arrays):
    for each member its run ``i`` and its index, two ``(sum(last - first),)`` arrays."""
    counts = last - first
    base = np.cumsum(counts) - counts
    owner = np.repeat(np.arange(len(counts)), counts)
    return owner, first[owner] + np.arange(len(owner)) - base[owner]
