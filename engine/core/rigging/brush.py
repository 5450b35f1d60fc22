"""Painting handles: rigidity brush strokes over geodesic distance, and rotation centres.

A stroke touches the vertices within ``radius`` of its centre measured *along the surface*,
so a brush on one finger never reaches the finger next to it. Its falloff ``f`` ``(k,)``
runs from 1 at the centre to 0 at the radius and blends the handle's rigidity weights:

- ``set``:   ``w <- (1 - f) w + f value``
- ``scale``: ``w <- w (1 - f + f value)``
- ``add``:   ``w <- w + f value``

results clipped to [0, 1]; a vertex outside the handle weighs 0 before the stroke. Touched
vertices that end at 0 leave the handle and touched vertices above 0 join it.
"""

import logging

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from engine.errors import SelectionError
from engine.core.rigging.handles import Handle
from engine.core.rigging.selection import as_ids, checked_point, checked_radius, pick, select

log = logging.getLogger(__name__)

#: Brush profiles of the normalised distance ``t = d / radius`` in [0, 1].
FALLOFFS = {
    "constant": lambda t: np.ones_like(t),
    "linear": lambda t: 1.0 - t,
    "smooth": lambda t: 1.0 - t * t * (3.0 - 2.0 * t),
}
MODES = ("set", "scale", "add")


class Geodesics:
    """Surface distances from a vertex; build once per mesh, query per stroke.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
    method : {"heat", "dijkstra"}
        ``heat`` is the heat method of potpourri3d (smooth, close to exact geodesics; one
        factorisation here, one cheap solve per query); without potpourri3d it falls back
        to ``dijkstra``: shortest paths along edges, which overestimate by a few percent.
    """

    def __init__(self, mesh, method="heat"):
        if method not in ("heat", "dijkstra"):
            raise SelectionError(f"unknown geodesic method {method!r}; use 'heat' or 'dijkstra'",
                                 code="paint_bad_method")
        self.mesh = mesh
        self._heat = None
        if method == "heat":
            try:
                import potpourri3d
            except ImportError:
                log.info("potpourri3d is not installed: geodesics by Dijkstra on edges")
                method = "dijkstra"
            else:
                self._referenced = np.unique(mesh.faces)
                compact = np.searchsorted(self._referenced, mesh.faces)
                self._heat = potpourri3d.MeshHeatMethodDistanceSolver(
                    mesh.vertices[self._referenced], compact)
        self.method = method
        if method == "dijkstra":
            e = mesh.edges
            length = np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1)
            n = mesh.n_vertices
            self._graph = sp.csr_matrix((length, (e[:, 0], e[:, 1])), shape=(n, n))

    def from_vertex(self, v, limit=np.inf):
        """Distances ``(n,)`` in mesh units from vertex ``v``; ``inf`` where unreachable.

        Vertices farther than ``limit`` may come back as ``inf`` (Dijkstra stops there).
        """
        if self._heat is None:
            return dijkstra(self._graph, directed=False, indices=int(v), limit=limit)
        d = np.full(self.mesh.n_vertices, np.inf)
        k = int(np.searchsorted(self._referenced, v))
        if k < len(self._referenced) and self._referenced[k] == v:
            d[self._referenced] = self._heat.compute_distance(k)
            # the heat method returns finite junk on components the source is not on
            labels = self.mesh.component_labels
            d[labels != labels[v]] = np.inf
        d[v] = 0.0
        return d


def snap(mesh, point):
    """Id of the vertex nearest to ``point`` ``(3,)`` (Euclidean)."""
    p = checked_point(point)
    return int(np.argmin(((mesh.vertices - p) ** 2).sum(axis=1)))


def footprint(mesh, at, radius, falloff="smooth", geodesics=None):
    """Vertices a stroke touches and their falloff.

    Parameters
    ----------
    at : int or (3,) array_like
        Brush centre: a vertex id, or a point snapped to its nearest vertex.
    radius : float
        Geodesic radius in mesh units, > 0.
    falloff : {"constant", "linear", "smooth"}
    geodesics : Geodesics, optional
        Reuse across strokes on the same mesh; default a new heat-method solver.

    Returns
    -------
    ids : (k,) int64
        Touched vertices (geodesic distance <= radius), sorted.
    f : (k,) float64
        Falloff in [0, 1] at each of them.
    """
    profile = FALLOFFS.get(falloff)
    if profile is None:
        raise SelectionError(f"unknown falloff {falloff!r}; use one of {sorted(FALLOFFS)}",
                             code="paint_bad_falloff")
    r = checked_radius(radius)
    v = _centre_vertex(mesh, at)
    geo = geodesics if geodesics is not None else Geodesics(mesh)
    d = geo.from_vertex(v, limit=r)
    ids = np.flatnonzero(d <= r).astype(np.int64)
    return ids, np.clip(profile(d[ids] / r), 0.0, 1.0)


def paint(mesh, handle, at, radius, value=1.0, falloff="smooth", mode="set", geodesics=None):
    """One brush stroke on a handle's rigidity weights; returns a new :class:`Handle`.

    Parameters
    ----------
    handle : engine.core.rigging.handles.Handle or str
        The handle to paint, or the name of a new one (which starts with no vertices).
    at, radius, falloff, geodesics
        As in :func:`footprint`.
    value : float
        Target weight for ``set`` (in [0, 1]), factor for ``scale`` (>= 0), amount for
        ``add`` (any sign).
    mode : {"set", "scale", "add"}

    Raises
    ------
    SelectionError
        ``paint_bad_mode``, ``paint_bad_value``, ``paint_empty_handle`` when the stroke
        leaves no vertex in the handle, or any code of :func:`footprint`.
    """
    if mode not in MODES:
        raise SelectionError(f"unknown paint mode {mode!r}; use one of {list(MODES)}",
                             code="paint_bad_mode")
    value = _value(value, mode)
    ids, f = footprint(mesh, at, radius, falloff, geodesics)
    name = handle if isinstance(handle, str) else handle.name
    w = np.zeros(mesh.n_vertices)
    member = np.zeros(mesh.n_vertices, dtype=bool)
    if not isinstance(handle, str):
        handle.check_against(mesh.n_vertices)
        w[handle.vertices], member[handle.vertices] = handle.weights, True
    old = w[ids]
    if mode == "set":
        new = (1.0 - f) * old + f * value
    elif mode == "scale":
        new = old * (1.0 - f + f * value)
    else:
        new = old + f * value
    w[ids] = np.clip(new, 0.0, 1.0)
    member[ids] = w[ids] > 0
    keep = np.flatnonzero(member)
    if not len(keep):
        raise SelectionError(f"the stroke leaves handle '{name}' without vertices",
                             code="paint_empty_handle")
    return Handle(name, keep, w[keep], *((None, None) if isinstance(handle, str) else (handle.center, handle.parent)))


# -- rotation centres -----------------------------------------------------------------------


def centroid(mesh, ids):
    """Mean position ``(3,)`` of vertices ``ids`` ``(k,)``."""
    return mesh.vertices[_nonempty(mesh, ids)].mean(axis=0)


def weighted_centroid(mesh, handle):
    """Rigidity-weighted mean position ``(3,)`` of a handle's vertices."""
    w = handle.weights
    if w.sum() <= 0:
        raise SelectionError(f"handle '{handle.name}' has zero total weight",
                             code="selection_empty")
    handle.check_against(mesh.n_vertices)
    return (w[:, None] * mesh.vertices[handle.vertices]).sum(axis=0) / w.sum()


def joint_ring(mesh, a, b):
    """Vertices of set ``a`` that share an edge with set ``b``: the seam where two parts meet."""
    a, b = _nonempty(mesh, a), _nonempty(mesh, b)
    in_b = np.zeros(mesh.n_vertices)
    in_b[b] = 1.0
    touches = (mesh.adjacency @ in_b)[a] > 0
    return a[touches & ~np.isin(a, b)]


def ring_center(mesh, ids, fit="circle"):
    """Centre ``(3,)`` of a ring of vertices, e.g. a :func:`joint_ring`.

    ``fit="centroid"`` averages the positions; ``"circle"`` fits a plane and then a circle
    in it by least squares (Kasa's algebraic fit), which stays on the joint's axis even when
    the ring's vertices are unevenly spaced.

    Raises
    ------
    SelectionError
        ``selection_degenerate_ring`` for fewer than 3 or collinear vertices (circle fit).
    """
    ids = _nonempty(mesh, ids)
    P = mesh.vertices[ids]
    if fit == "centroid":
        return P.mean(axis=0)
    if fit != "circle":
        raise SelectionError(f"unknown ring fit {fit!r}; use 'circle' or 'centroid'",
                             code="selection_bad_rule")
    c0 = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c0, full_matrices=False)
    if len(ids) < 3 or s[1] <= 1e-9 * max(s[0], 1e-300):
        raise SelectionError(f"a circle needs 3 or more non-collinear vertices, got {len(ids)}",
                             code="selection_degenerate_ring")
    xy = (P - c0) @ Vt[:2].T
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    (cx, cy, _), *_ = np.linalg.lstsq(A, (xy ** 2).sum(axis=1), rcond=None)
    return c0 + cx * Vt[0] + cy * Vt[1]


def center(mesh, spec):
    """Evaluate a rotation-centre rule to a point ``(3,)``.

    Rules: ``{"point": (3,)}``, ``{"vertex": id}``, ``{"centroid": rule}``,
    ``{"pick": {"camera", "pixel"}}``, ``{"ring": rule, "fit"?}`` and
    ``{"joint": [rule_a, rule_b], "fit"?}`` (the seam between two vertex sets), where
    ``rule`` is a selection rule of :mod:`engine.core.rigging.selection`.
    """
    if not isinstance(spec, dict):
        raise SelectionError("a centre rule is a dict", code="selection_bad_rule")
    kinds = set(spec) - {"fit"}
    if len(kinds) != 1:
        raise SelectionError(f"a centre rule names one kind, got {sorted(map(str, spec))}",
                             code="selection_bad_rule")
    kind = kinds.pop()
    arg = spec[kind]
    if kind == "point":
        return checked_point(arg)
    if kind == "vertex":
        return mesh.vertices[_centre_vertex(mesh, arg)].copy()
    if kind == "centroid":
        return centroid(mesh, select(mesh, arg))
    if kind == "pick":
        if not isinstance(arg, dict) or set(arg) != {"camera", "pixel"}:
            raise SelectionError("'pick' needs exactly 'camera' and 'pixel'", code="selection_bad_rule")
        return pick(mesh, arg["camera"], arg["pixel"])
    if kind == "ring":
        return ring_center(mesh, select(mesh, arg), spec.get("fit", "circle"))
    if kind == "joint":
        if not isinstance(arg, list) or len(arg) != 2:
            raise SelectionError("'joint' needs a list of two selection rules", code="selection_bad_rule")
        ring = joint_ring(mesh, select(mesh, arg[0]), select(mesh, arg[1]))
        return ring_center(mesh, ring, spec.get("fit", "circle"))
    raise SelectionError(f"unknown centre rule {kind!r}; use one of "
                         "['centroid', 'joint', 'pick', 'point', 'ring', 'vertex']",
                         code="selection_unknown_op")


def _nonempty(mesh, ids):
    ids = as_ids(mesh, ids)
    if not len(ids):
        raise SelectionError("the selection is empty", code="selection_empty")
    return ids


def _centre_vertex(mesh, at):
    if isinstance(at, (int, np.integer)) and not isinstance(at, bool):
        return int(as_ids(mesh, [at])[0])
    return snap(mesh, at)


def _value(value, mode):
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise SelectionError(f"paint value must be a number, got {value!r}",
                             code="paint_bad_value") from exc
    if not np.isfinite(v) or (mode == "set" and not 0 <= v <= 1) or (mode == "scale" and v < 0):
        raise SelectionError(f"paint value {v} is out of range for mode '{mode}' "
                             "(set: [0, 1], scale: >= 0, add: any finite)", code="paint_bad_value")
    return v
