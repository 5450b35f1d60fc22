"""Handles: rigid, painted vertex sets with per-vertex rigidity and a rotation centre."""

import numpy as np

from engine.core import checks
from engine.errors import HandleError


class Handle:
    """A named set of vertices that moves rigidly with one transform.

    Parameters
    ----------
    name : str
        Unique within a deformer; transforms and poses refer to it by name.
    vertices : (k,) array_like of int
        Vertex ids, any order, not necessarily connected; no repeats.
    weights : (k,) array_like of float in [0, 1], optional
        Rigidity of each vertex, used as its constraint weight (the paper's Fig. 2 paints
        1, 2/3, 1/3, 0 across a handle). 0 leaves a vertex free. Default all 1.
    center : (3,) array_like of float, optional
        Rotation centre in rest space; default the centroid of the handle's vertices.
    parent : str, optional
        The handle this one hangs from (a shin's thigh). Handles named in such a chain are
        one body's parts: a shell that one of them holds alone is glued only to shells held
        by its parent or its children, so two segments that merely touch at rest (a segmented
        character's feet side by side, its knees) do not pull each other apart as they move
        (:class:`engine.core.geometry.shells.Shells`). Default none: glued to whatever touches.

    Examples
    --------
    >>> foot = Handle("left_foot", vertices=[4, 5, 9])
    >>> foot.weights
    array([1., 1., 1.])
    """

    def __init__(self, name, vertices, weights=None, center=None, parent=None):
        if not isinstance(name, str) or not name:
            raise HandleError("a handle needs a non-empty string name", code="handle_bad_name")
        if parent is not None and (not isinstance(parent, str) or not parent or parent == name):
            raise HandleError(f"handle '{name}': parent must be another handle's name", code="handle_bad_parent")
        self.name, self.parent = name, parent
        self.vertices = _checked_ids(name, vertices)
        self.weights = _checked_weights(name, weights, len(self.vertices))
        self.center = None if center is None else checks.vector(center, f"handle '{name}': center", HandleError, "handle_bad_center")

    def check_against(self, n_vertices):
        """Raise ``handle_vertex_out_of_range`` unless every id is below ``n_vertices``."""
        bad = self.vertices >= n_vertices
        if bad.any():
            raise HandleError(f"handle '{self.name}' uses vertex {int(self.vertices[bad][0])}, "
                              f"but the mesh has {n_vertices} vertices",
                              code="handle_vertex_out_of_range")

    def center_in(self, V):
        """Rotation centre ``(3,)``: the given one, else the centroid of ``V[vertices]``."""
        return self.center if self.center is not None else V[self.vertices].mean(axis=0)

    def to_dict(self):
        """Plain-data form for scene files and the protocol."""
        out = {"name": self.name, "vertices": self.vertices.tolist(), "weights": self.weights.tolist()}
        if self.center is not None:
            out["center"] = self.center.tolist()
        if self.parent is not None:
            out["parent"] = self.parent
        return out

    @classmethod
    def from_dict(cls, data):
        return cls(data["name"], data["vertices"], data.get("weights"), data.get("center"), data.get("parent"))

    def __repr__(self):
        return f"Handle({self.name!r}, {len(self.vertices)} vertices)"


def _checked_ids(name, vertices):
    ids = np.asarray(vertices)
    if ids.size == 0:
        raise HandleError(f"handle '{name}' has no vertices", code="handle_empty")
    if ids.ndim != 1 or not (np.issubdtype(ids.dtype, np.integer)
                             or (np.issubdtype(ids.dtype, np.floating) and np.isfinite(ids).all()
                                 and (ids == np.round(ids)).all())):
        raise HandleError(f"handle '{name}': vertices must be a flat list of integer ids",
                          code="handle_bad_vertices")
    ids = ids.astype(np.int64)
    if (ids < 0).any():
        raise HandleError(f"handle '{name}' has a negative vertex id {int(ids[ids < 0][0])}",
                          code="handle_vertex_out_of_range")
    if len(np.unique(ids)) != len(ids):
        raise HandleError(f"handle '{name}' lists a vertex more than once",
                          code="handle_duplicate_vertices")
    return ids


def _checked_weights(name, weights, k):
    if weights is None:
        return np.ones(k)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (k,):
        raise HandleError(f"handle '{name}': {k} vertices but weights of shape {w.shape}",
                          code="handle_bad_weights")
    if not np.isfinite(w).all() or (w < 0).any() or (w > 1).any():
        raise HandleError(f"handle '{name}': rigidity weights must be finite and in [0, 1]",
                          code="handle_bad_weights")
    return w
