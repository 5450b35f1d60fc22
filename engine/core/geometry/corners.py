"""Per-corner surface attributes: normals of any frame, and vertices split where corners differ.

Positions stay welded (one vertex per point of the surface, which the solver needs), while UVs
and file normals live on face corners, ``(m,3,k)``. Formats with per-vertex attributes only
(glTF, a PLY with UVs) need a vertex per distinct (position, attributes) corner:
:func:`split_corners` makes them.
"""

import numpy as np
import scipy.sparse as sp

#: The normal a vertex gets when no face of non-zero area touches it (the up axis, Y).
FALLBACK_NORMAL = (0.0, 1.0, 0.0)


def vertex_normals(V, F):
    """Area-weighted unit vertex normals of one frame.

    Parameters
    ----------
    V : (n,3) array_like of float
        Positions.
    F : (m,3) array_like of int
        Triangles.

    Returns
    -------
    (n,3) numpy.ndarray of float64
        Unit normals, the sum of the adjacent faces' normals weighted by their areas. A vertex
        without such a face (unreferenced, or only degenerate faces) gets
        :data:`FALLBACK_NORMAL`, so every normal has unit length.

    Examples
    --------
    >>> vertex_normals([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    a, b, c = (V[F[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)  # length twice the area
    incidence = sp.csr_matrix((np.ones(F.size), (F.ravel(), np.repeat(np.arange(len(F)), 3))),
                              shape=(len(V), len(F)))
    summed = incidence @ face
    length = np.linalg.norm(summed, axis=1, keepdims=True)
    return np.where(length > 0, summed / np.where(length > 0, length, 1.0), FALLBACK_NORMAL)


def split_corners(F, *corner_attributes):
    """One vertex per distinct (vertex, attributes) face corner.

    Parameters
    ----------
    F : (m,3) array_like of int
        Triangles over welded vertices.
    *corner_attributes : (m,3,d) array_like of float
        Values per face corner (UVs ``d=2``, normals ``d=3``, ...).

    Returns
    -------
    ids : (k,) numpy.ndarray of int64
        The welded vertex each split vertex comes from, ascending.
    faces : (m,3) numpy.ndarray of int64
        The triangles over the ``k`` split vertices.
    attributes : list of (k,d) numpy.ndarray of float64
        Each attribute per split vertex.

    Examples
    --------
    >>> uv = [[[0, 0], [1, 0], [0, 1]], [[1, 0], [1, 1], [0.5, 1]]]
    >>> ids, faces, (st,) = split_corners([[0, 1, 2], [1, 3, 2]], uv)
    >>> ids.tolist(), faces.tolist()
    ([0, 1, 2, 2, 3], [[0, 1, 2], [1, 4, 3]])
    """
    F = np.asarray(F, dtype=np.int64)
    widths = [np.shape(a)[-1] for a in corner_attributes]
    rows = np.column_stack([F.reshape(-1, 1)] + [np.reshape(a, (F.size, w)) for a, w in zip(corner_attributes, widths)])
    unique, inverse = np.unique(rows.astype(np.float64), axis=0, return_inverse=True)
    attributes = np.split(unique[:, 1:], np.cumsum(widths)[:-1], axis=1) if widths else []
    return unique[:, 0].astype(np.int64), inverse.reshape(F.shape), attributes
