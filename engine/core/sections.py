"""Plane cross-sections of a closed triangle mesh: the loops a plane cuts, with centroids and lengths.

A plane ``x . normal = offset`` splits the vertices into those at or above it and those
below. An edge crosses the plane when its ends are on different sides; every face then has
zero or two crossing edges, and linking the two crossing edges of each face chains them into
closed loops, one per connected piece of the section (a leg, an arm, the torso). This is
exact whatever the mesh density, and cheap: one boolean test per edge and one
connected-components call per plane.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


@dataclass
class Section:
    """The loops of one plane section.

    ``offset`` is the plane's position along its normal (mesh units); ``centroids (k,3)``
    the length-weighted centres of its ``k`` loops, ``lengths (k,)`` their perimeters (mesh
    units), loops sorted by decreasing perimeter.
    """

    offset: float
    centroids: np.ndarray
    lengths: np.ndarray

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
        self.edges, inverse = np.unique(np.sort(corners, axis=1), axis=0, return_inverse=True)
        self.face_edges = inverse.reshape(-1, 3)

    def section(self, normal, offset):
        """The :class:`Section` of the plane ``x . normal = offset`` (``normal (3,)`` unit)."""
        h = self.V @ np.asarray(normal, dtype=np.float64)
        above = h >= offset
        a, b = self.edges[:, 0], self.edges[:, 1]
        crossing = np.flatnonzero(above[a] != above[b])
        if not len(crossing):
            return Section(float(offset), np.zeros((0, 3)), np.zeros(0))
        ids = np.full(len(self.edges), -1)
        ids[crossing] = np.arange(len(crossing))
        fe = ids[self.face_edges]
        cut = fe[(fe >= 0).sum(axis=1) == 2]
        cut = np.sort(cut, axis=1)[:, 1:]                      # the two crossing edges of each face
        s = (offset - h[a[crossing]]) / (h[b[crossing]] - h[a[crossing]])
        points = self.V[a[crossing]] + s[:, None] * (self.V[b[crossing]] - self.V[a[crossing]])
        k = len(crossing)
        graph = sp.coo_matrix((np.ones(len(cut)), (cut[:, 0], cut[:, 1])), shape=(k, k))
        count, label = connected_components(graph, directed=False)
        seg = np.linalg.norm(points[cut[:, 0]] - points[cut[:, 1]], axis=1)
        loop = label[cut[:, 0]]
        lengths = np.bincount(loop, weights=seg, minlength=count)
        mid = 0.5 * (points[cut[:, 0]] + points[cut[:, 1]])
        sums = np.stack([np.bincount(loop, weights=seg * mid[:, i], minlength=count) for i in range(3)], axis=1)
        keep = lengths > 0
        centroids = sums[keep] / lengths[keep, None]
        order = np.argsort(-lengths[keep])
        return Section(float(offset), centroids[order], lengths[keep][order])

    def sections(self, normal, offsets):
        """One :class:`Section` per offset ``(k,)`` along ``normal``."""
        return [self.section(normal, o) for o in np.asarray(offsets, dtype=np.float64)]
