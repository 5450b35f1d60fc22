"""Vertex selections for building handles: shapes, screen boxes, topology, and rules as data.

Every selection returns sorted unique vertex ids ``(k,) int64`` and may be empty; only
:func:`select` (the entry point for rules) insists on a non-empty result, because that is
what becomes a handle. A *rule* is the plain-data form of a selection, so scene files can
store how a handle was picked rather than only the ids it resolved to::

    {"op": "union", "of": [{"sphere": {"center": [0, 1, 0], "radius": 0.1}},
                           {"grow": 2, "of": {"component": 17}}]}

Leaf rules: ``{"vertices": ids}``, ``{"sphere": {center, radius}}``, ``{"box": {min, max}}``,
``{"oriented_box": {center, half_extents, axes?}}``, ``{"screen_box": {camera, rect,
visible_only?}}``, ``{"component": seed}`` or ``{"component": {seed, within?}}``,
``{"weights": {values, threshold?}}``. Compound rules: ``{"grow": k, "of": rule}``,
``{"shrink": k, "of": rule}`` and ``{"op": "union" | "intersect" | "subtract", "of": [rules]}``
(``subtract`` removes every later set from the first).
"""

import inspect

import numpy as np
from scipy.sparse.csgraph import connected_components

from engine.core import checks
from engine.core.geometry.mesh import within_rings
from engine.errors import SelectionError

# -- set algebra ----------------------------------------------------------------------------


def union(*sets):
    """Vertices in any of ``sets`` (each ``(k_i,)`` ids); sorted unique ``(k,) int64``."""
    return _ids(np.concatenate([np.asarray(s, dtype=np.int64).ravel() for s in sets] or [[]]))


def intersect(*sets):
    """Vertices in every one of ``sets``; no sets gives the empty selection."""
    if not sets:
        return _ids([])
    out = _ids(sets[0])
    for s in sets[1:]:
        out = np.intersect1d(out, _ids(s), assume_unique=True)
    return out


def subtract(first, *others):
    """Vertices of ``first`` in none of ``others``."""
    return np.setdiff1d(_ids(first), union(*others), assume_unique=True)


def as_ids(mesh, ids):
    """Checked vertex ids of ``mesh``: sorted unique ``(k,) int64``.

    Raises
    ------
    SelectionError
        ``selection_bad_vertex`` for non-integer or out-of-range ids.
    """
    try:
        a = np.asarray(ids)
    except (TypeError, ValueError) as exc:
        raise SelectionError(f"vertex ids must be a list of integers: {exc}", code="selection_bad_vertex") from exc
    if a.size and not (np.issubdtype(a.dtype, np.integer)
                       or (np.issubdtype(a.dtype, np.floating) and np.isfinite(a).all()
                           and (a == np.round(a)).all() and (np.abs(a) < 2.0 ** 62).all())):
        raise SelectionError("vertex ids must be integers", code="selection_bad_vertex")
    a = _ids(a)
    bad = (a < 0) | (a >= mesh.n_vertices)
    if bad.any():
        raise SelectionError(f"vertex id {int(a[bad][0])} is out of range: the mesh has "
                             f"{mesh.n_vertices} vertices", code="selection_bad_vertex")
    return a


# -- shapes ---------------------------------------------------------------------------------


def sphere(mesh, center, radius):
    """Vertices within Euclidean ``radius`` (mesh units, > 0) of ``center`` ``(3,)``."""
    c = checked_point(center, "center")
    r = checked_radius(radius)
    return _where(((mesh.vertices - c) ** 2).sum(axis=1) <= r * r)


def box(mesh, min, max):  # noqa: A002 - the protocol names the corners min and max
    """Vertices inside the axis-aligned box with corners ``min`` ``(3,)`` and ``max`` ``(3,)``."""
    lo, hi = checked_point(min, "min"), checked_point(max, "max")
    if (lo > hi).any():
        raise SelectionError(f"box min {lo.tolist()} exceeds max {hi.tolist()}",
                             code="selection_bad_box")
    V = mesh.vertices
    return _where(((V >= lo) & (V <= hi)).all(axis=1))


def oriented_box(mesh, center, half_extents, axes=None):
    """Vertices inside an oriented box.

    Parameters
    ----------
    center : (3,) array_like
        Box centre, mesh units.
    half_extents : (3,) array_like of float >= 0
        Half the box's size along each of its axes.
    axes : (3,3) array_like, optional
        Rows are the box's orthonormal axes in mesh space; default the identity.
    """
    c = checked_point(center, "center")
    half = checked_point(half_extents, "half_extents")
    R = np.eye(3) if axes is None else checks.array(axes, "axes", (3, 3), SelectionError, "selection_bad_box")
    if (half < 0).any():
        raise SelectionError("half_extents must be >= 0", code="selection_bad_box")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise SelectionError("axes must be a 3x3 matrix with orthonormal rows",
                             code="selection_bad_box")
    local = (mesh.vertices - c) @ R.T
    return _where((np.abs(local) <= half).all(axis=1))


def screen_box(mesh, camera, rect, visible_only=False):
    """Vertices whose projection falls in a pixel rectangle, optionally only unoccluded ones.

    Parameters
    ----------
    camera : Camera or dict
        The view; a dict holds :class:`Camera`'s arguments.
    rect : (4,) array_like
        ``[x0, y0, x1, y1]`` in pixels, origin top-left, y down, bounds inclusive.
    visible_only : bool
        Keep only vertices not hidden by the surface (one ray per candidate vertex).
    """
    cam = camera if isinstance(camera, Camera) else _camera(camera)
    try:
        r = np.asarray(rect, dtype=np.float64)
    except (TypeError, ValueError):
        r = np.zeros(0)
    if r.shape != (4,) or not np.isfinite(r).all() or r[0] > r[2] or r[1] > r[3]:
        raise SelectionError("rect must be [x0, y0, x1, y1] in pixels with x0 <= x1, y0 <= y1",
                             code="selection_bad_rect")
    pixels, depth = cam.project(mesh.vertices)
    inside = (depth > 0) & (pixels[:, 0] >= r[0]) & (pixels[:, 0] <= r[2]) \
        & (pixels[:, 1] >= r[1]) & (pixels[:, 1] <= r[3])
    ids = _where(inside)
    if not isinstance(visible_only, bool):
        raise SelectionError(f"visible_only must be true or false, got {visible_only!r:.40}",
                             code="selection_bad_rule")
    if visible_only and len(ids):
        ids = ids[visible(mesh, cam.position, ids)]
    return ids


# -- camera and occlusion -------------------------------------------------------------------


class Camera:
    """A pinhole camera: the view a screen-space selection or a pick is made in.

    Parameters
    ----------
    position : (3,) array_like
        Eye position, mesh units.
    target : (3,) array_like
        A point the camera looks at; must differ from ``position``.
    up : (3,) array_like
        Approximate up direction; must not be parallel to the view direction.
    fov : float
        Vertical field of view in degrees, in (0, 180).
    width, height : int
        Image size in pixels; pixel ``(0, 0)`` is the top-left corner, y grows down.

    Examples
    --------
    >>> cam = Camera(position=(0, 0, 3), target=(0, 0, 0), fov=60, width=640, height=480)
    >>> cam.project([[0.0, 0.0, 0.0]])[0]
    array([[320., 240.]])
    """

    def __init__(self, position, target, up=(0.0, 1.0, 0.0), fov=60.0, width=640, height=480):
        self.position = _camera_vector(position, "position")
        self.target = _camera_vector(target, "target")
        view = self.target - self.position
        if np.linalg.norm(view) < 1e-12:
            raise SelectionError("the camera looks nowhere: position and target coincide",
                                 code="selection_bad_camera")
        self.forward = view / np.linalg.norm(view)
        right = np.cross(self.forward, _camera_vector(up, "up"))
        if np.linalg.norm(right) < 1e-9:
            raise SelectionError("the camera's up vector is zero or parallel to its view direction",
                                 code="selection_bad_camera")
        self.right = right / np.linalg.norm(right)
        self.up = np.cross(self.right, self.forward)
        try:
            self.fov = float(fov)
        except (TypeError, ValueError) as exc:
            raise SelectionError(f"camera fov must be a number, got {fov!r}",
                                 code="selection_bad_camera") from exc
        if not 0 < self.fov < 180:
            raise SelectionError(f"camera fov must be in (0, 180) degrees, got {self.fov}",
                                 code="selection_bad_camera")
        if any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0
               for v in (width, height)):
            raise SelectionError(f"camera image size must be positive integers, got "
                                 f"{width!r} x {height!r}", code="selection_bad_camera")
        self.width, self.height = int(width), int(height)
        self.focal = 0.5 * self.height / np.tan(np.radians(self.fov) / 2)  # pixels

    def project(self, points):
        """Pixel coordinates ``(k,2)`` and depth along the view ``(k,)`` of ``points`` ``(k,3)``.

        Points at depth <= 0 are behind the camera; their pixels are meaningless.
        """
        d = np.asarray(points, dtype=np.float64) - self.position
        depth = d @ self.forward
        z = np.where(np.abs(depth) > 1e-12, depth, 1e-12)
        px = 0.5 * self.width + self.focal * (d @ self.right) / z
        py = 0.5 * self.height - self.focal * (d @ self.up) / z
        return np.column_stack([px, py]), depth

    def ray(self, pixel):
        """Unit direction ``(3,)`` of the ray from the eye through ``pixel`` ``(2,)``."""
        x, y = np.asarray(pixel, dtype=np.float64)
        d = self.focal * self.forward + (x - 0.5 * self.width) * self.right \
            - (y - 0.5 * self.height) * self.up
        return d / np.linalg.norm(d)

    def to_dict(self):
        """Plain-data form; ``Camera(**camera.to_dict())`` rebuilds it."""
        return {"position": self.position.tolist(), "target": self.target.tolist(),
                "up": self.up.tolist(), "fov": self.fov, "width": self.width, "height": self.height}


def visible(mesh, eye, ids, tolerance=1e-4):
    """Which of vertices ``ids`` ``(k,)`` the surface does not hide from ``eye`` ``(3,)``.

    One ray per vertex, all in one Open3D ``cast_rays`` call: a vertex is visible when the
    first hit along its ray is the vertex itself, within ``tolerance`` times the mesh's
    bounding-box diagonal (float32 rays land on a triangle touching the vertex, not on it).

    Returns
    -------
    (k,) bool array
    """
    import open3d as o3d

    scene = _scene(mesh)
    eye = np.asarray(eye, dtype=np.float64)
    direction = mesh.vertices[ids] - eye
    rays = np.hstack([np.broadcast_to(eye, direction.shape), direction]).astype(np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    length = np.linalg.norm(direction, axis=1)
    # t is in units of the ray's length, so the vertex itself sits at t = 1
    return t_hit * length >= length - tolerance * mesh.bbox_diagonal


def pick(mesh, camera, pixel):
    """The surface point ``(3,)`` under ``pixel`` ``(2,)`` (first hit of the camera's ray).

    Raises
    ------
    SelectionError
        ``selection_pick_missed`` when the ray hits nothing.
    """
    import open3d as o3d

    cam = camera if isinstance(camera, Camera) else _camera(camera)
    scene = _scene(mesh)
    d = cam.ray(pixel)
    ray = np.concatenate([cam.position, d]).astype(np.float32)[None]
    t = float(scene.cast_rays(o3d.core.Tensor(ray))["t_hit"].numpy()[0])
    if not np.isfinite(t):
        raise SelectionError(f"nothing on the mesh under pixel {list(pixel)}",
                             code="selection_pick_missed")
    return cam.position + t * d


def _scene(mesh):
    import open3d as o3d  # raycasting stays at the edge; the rest works on numpy alone

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene


# -- topology -------------------------------------------------------------------------------


def component(mesh, seed, within=None):
    """The connected component holding vertex ``seed``.

    With ``within`` ``(k,)`` ids, connectivity runs only through those vertices (the
    paper's "only one connected component" of a box selection); ``seed`` must be among them.
    """
    s = _vertex(mesh, seed)
    if within is None:
        labels = mesh.component_labels
        return _where(labels == labels[s])
    keep = as_ids(mesh, within)
    if not np.isin(s, keep):
        raise SelectionError(f"seed vertex {s} is not inside the selection it must grow within",
                             code="selection_bad_vertex")
    sub = mesh.adjacency[keep][:, keep]
    labels = connected_components(sub, directed=False)[1]
    return keep[labels == labels[np.searchsorted(keep, s)]]


def grow(mesh, ids, rings=1):
    """``ids`` plus every vertex within ``rings`` (int >= 0) edges of them.

    One breadth-first search from all of ``ids`` at once, cut off at ``rings`` edges: the work
    is at most ``O(E log n)`` for any ``rings``, however large.
    """
    seeds = as_ids(mesh, ids)
    rings = _rings(rings)
    if not len(seeds) or rings == 0:
        return seeds
    return _where(within_rings(mesh.adjacency, seeds, rings))


def shrink(mesh, ids, rings=1):
    """``ids`` minus every vertex within ``rings`` edges of an unselected vertex."""
    outside = subtract(np.arange(mesh.n_vertices), as_ids(mesh, ids))
    return subtract(as_ids(mesh, ids), grow(mesh, outside, rings))


def by_weights(mesh, values, threshold=0.0):
    """Vertices whose weight exceeds ``threshold``, as from a vertex group.

    Parameters
    ----------
    values : (n,) array_like of float, or dict of int to float
        A weight per vertex, or weights of some vertices (missing ones weigh 0), as a
        Blender vertex group exports them; dict keys may be strings of ints (JSON).
    threshold : float
        Strict lower bound on the selected weights.
    """
    w = weight_array(mesh, values)
    t = checks.scalar(threshold, "threshold", SelectionError, "selection_bad_weights")
    return _where(w > t)


def weight_array(mesh, values):
    """Per-vertex weights ``(n,) float64`` from an array ``(n,)`` or a ``{id: weight}`` dict."""
    if not isinstance(values, dict):
        return checks.array(values, "weights", (mesh.n_vertices,), SelectionError, "selection_bad_weights")
    try:
        ids = np.array([int(k) for k in values], dtype=np.int64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise SelectionError(f"weights must map vertex ids to numbers: {exc}",
                             code="selection_bad_weights") from exc
    w = checks.array(list(values.values()), "weights", (len(ids),), SelectionError, "selection_bad_weights")
    as_ids(mesh, ids)  # range check; dict keys are unique already
    out = np.zeros(mesh.n_vertices)
    out[ids] = w
    return out


# -- rules ----------------------------------------------------------------------------------


def select(mesh, rule):
    """Evaluate a selection rule (see the module docstring) to non-empty ids ``(k,) int64``.

    Raises
    ------
    SelectionError
        ``selection_empty`` when nothing is selected, ``selection_unknown_op`` for an
        unknown rule or operation, ``selection_bad_rule`` for a malformed one, or any code
        of the selection it names.
    """
    size = _size(rule)
    if size > MAX_RULES:
        raise SelectionError(f"a selection rule may combine at most {MAX_RULES} rules, this one has {size}",
                             code="selection_bad_rule")
    ids = evaluate(mesh, rule)
    if not len(ids):
        raise SelectionError(f"the selection is empty: {_short(rule)}", code="selection_empty")
    return ids


def evaluate(mesh, rule):
    """Evaluate a rule to ids ``(k,) int64``, which may be empty."""
    if not isinstance(rule, dict):
        raise SelectionError(f"a selection rule is a dict, got {type(rule).__name__}",
                             code="selection_bad_rule")
    if "op" in rule:
        op = _SET_OPS.get(rule["op"]) if isinstance(rule["op"], str) else None
        if op is None:
            raise SelectionError(f"unknown selection op {rule['op']!r}; use one of "
                                 f"{sorted(_SET_OPS)}", code="selection_unknown_op")
        parts = rule.get("of")
        if not isinstance(parts, list) or not parts or set(rule) != {"op", "of"}:
            raise SelectionError(f"op '{rule['op']}' needs exactly 'of': a non-empty list of rules",
                                 code="selection_bad_rule")
        return op(*(evaluate(mesh, r) for r in parts))
    kinds = [k for k in rule if k != "of"]
    if len(kinds) != 1:
        raise SelectionError(f"a selection rule names one kind, got {sorted(map(str, rule))}",
                             code="selection_bad_rule")
    kind = kinds[0]
    if kind in ("grow", "shrink"):
        if set(rule) != {kind, "of"}:
            raise SelectionError(f"'{kind}' needs 'of': the rule to {kind}", code="selection_bad_rule")
        return _RING_OPS[kind](mesh, evaluate(mesh, rule["of"]), rule[kind])
    if "of" in rule or kind not in _LEAVES:
        raise SelectionError(f"unknown selection rule {kind!r}; use one of "
                             f"{sorted(_LEAVES) + ['grow', 'shrink', 'op']}",
                             code="selection_unknown_op")
    return _leaf(mesh, kind, rule[kind])


def _leaf(mesh, kind, args):
    fn = _LEAVES[kind]
    if kind == "vertices":
        return as_ids(mesh, args)
    if kind == "component" and not isinstance(args, dict):
        args = {"seed": args}
    if not isinstance(args, dict):
        raise SelectionError(f"'{kind}' takes a dict of arguments", code="selection_bad_rule")
    if "within" in args:
        args = {**args, "within": evaluate(mesh, args["within"])}
    try:
        inspect.signature(fn).bind(mesh, **args)
    except TypeError as exc:
        raise SelectionError(f"'{kind}': {exc}", code="selection_bad_rule") from exc
    return fn(mesh, **args)


_SET_OPS = {"union": union, "intersect": intersect, "subtract": subtract}
_RING_OPS = {"grow": grow, "shrink": shrink}
_LEAVES = {"vertices": as_ids, "sphere": sphere, "box": box, "oriented_box": oriented_box,
           "screen_box": screen_box, "component": component, "weights": by_weights}
#: Every key a rule's top level may have (the protocol picks these out of a request).
RULE_KEYS = frozenset(_LEAVES) | {"grow", "shrink", "op", "of"}
#: Most rules one selection may combine (each costs up to one pass over the mesh).
MAX_RULES = 64


# -- checks ---------------------------------------------------------------------------------


def _size(rule):
    """How many rules ``rule`` combines (itself, its ``of`` and ``within`` rules), without evaluating it."""
    count, stack = 0, [rule]
    while stack and count <= MAX_RULES:
        item = stack.pop()
        count += 1
        if isinstance(item, dict):
            nested = item.get("of")
            stack += nested if isinstance(nested, list) else [nested] if isinstance(nested, dict) else []
            leaf = item.get("component")
            if isinstance(leaf, dict) and isinstance(leaf.get("within"), dict):
                stack.append(leaf["within"])
    return count


def _ids(a):
    return np.unique(np.asarray(a, dtype=np.int64).ravel())


def _where(mask):
    return np.flatnonzero(mask).astype(np.int64)


def _vertex(mesh, v):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise SelectionError(f"a vertex id must be an integer, got {v!r}", code="selection_bad_vertex")
    return int(as_ids(mesh, [v])[0])


def checked_point(p, name="point"):
    """``p`` as a finite ``(3,) float64`` point, or ``selection_bad_point``."""
    return checks.vector(p, name, SelectionError, "selection_bad_point")


def checked_radius(r):
    """``r`` as a finite float > 0, or ``selection_bad_radius``."""
    return checks.scalar(r, "radius", SelectionError, "selection_bad_radius", positive=True)


def _rings(k):
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise SelectionError(f"rings must be an integer >= 0, got {k!r}", code="selection_bad_rings")
    return int(k)


def _camera(spec):
    if not isinstance(spec, dict):
        raise SelectionError("camera must be a Camera or a dict of its arguments",
                             code="selection_bad_camera")
    try:
        return Camera(**spec)
    except TypeError as exc:
        raise SelectionError(f"camera: {exc}", code="selection_bad_camera") from exc


def _camera_vector(v, name):
    return checks.vector(v, f"camera {name}", SelectionError, "selection_bad_camera")


def _short(rule, limit=120):
    text = repr(rule)
    return text if len(text) <= limit else text[:limit] + "..."
