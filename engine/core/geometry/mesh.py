"""Triangle meshes: validation, per-corner attributes and the connectivity facts the solver needs.

A :class:`Mesh` holds ``vertices`` ``(n,3) float64`` and ``faces`` ``(m,3) int64``, both
C-contiguous, and optionally ``uv`` ``(m,3,2)`` and ``corner_normals`` ``(m,3,3)`` per face
corner (positions stay welded; a UV seam is two corners of one vertex with different UVs).
A mesh read from a file also carries its :class:`~engine.core.geometry.skin.Skin` (joints and per-vertex
weights) and its named ``parts`` (primitives, objects) as vertex ids.
Construction validates and cleans: non-finite values and out-of-range indices are errors;
degenerate and duplicate faces are dropped with a warning (with their corners); unreferenced
vertices, open boundaries, edges of more than two faces and connected components are reported
in :attr:`Mesh.report`. A file's unreferenced vertices are dropped (skin and parts follow); an
array mesh keeps them (the deformer pins them). Reading and writing files is
:mod:`engine.core.geometry.meshio`.
"""

import logging
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from engine.core import checks
from engine.core.geometry import meshio
from engine.core.geometry.rows import unique_rows
from engine.errors import MeshError

log = logging.getLogger(__name__)


@dataclass
class MeshReport:
    """What validation found and did; every count refers to the input as given."""

    degenerate_faces_dropped: int = 0
    duplicate_faces_dropped: int = 0
    faces_turned: int = 0
    vertices_welded: int = 0
    unreferenced_vertices: list = field(default_factory=list)
    unreferenced_vertices_dropped: int = 0
    boundary_edges: int = 0
    non_manifold_edges: int = 0
    components: int = 0
    skin_joints: int = 0
    parts: int = 0

    def to_dict(self):
        """The report as a plain dict (unreferenced vertices as a count).

        ``components`` counts connected shells; ``non_manifold_edges`` edges with more than
        two faces; ``faces_turned`` faces wound against their neighbours, turned over to
        match; ``skin_joints`` the joints of the file's skin (0 without one).
        """
        return {
            "degenerate_faces_dropped": self.degenerate_faces_dropped,
            "duplicate_faces_dropped": self.duplicate_faces_dropped,
            "faces_turned": self.faces_turned,
            "vertices_welded": self.vertices_welded,
            "unreferenced_vertices": len(self.unreferenced_vertices),
            "unreferenced_vertices_dropped": self.unreferenced_vertices_dropped,
            "boundary_edges": self.boundary_edges,
            "non_manifold_edges": self.non_manifold_edges,
            "components": self.components,
            "skin_joints": self.skin_joints,
            "parts": self.parts,
        }


class Mesh:
    """A validated triangle mesh.

    Parameters
    ----------
    vertices : (n,3) array_like of float
        Vertex positions; must be finite.
    faces : (m,3) array_like of int
        Triangles as vertex indices in ``[0, n)``.
    name : str, optional
        A label for messages, scene files and exported prims.
    report : MeshReport, optional
        What reading the file did (welding); validation adds to it.
    uv : (m,3,2) array_like of float, optional
        Texture coordinates per face corner (OBJ/USD convention: ``v`` up from the bottom).
    corner_normals : (m,3,3) array_like of float, optional
        Normals per face corner, as read from a file (rest pose).
    skin : engine.core.geometry.skin.Skin, optional
        The file's joints and ``(n,k)`` weights, row for row with ``vertices``.
    parts : dict of str to (k,) array_like of int, optional
        Named parts of the file (primitives, objects) as vertex ids.
    drop_unreferenced : bool
        Drop vertices no kept face uses (skin and parts follow); the report keeps their ids.
    file_up : (3,) array_like of float, optional
        The up axis the mesh's file format declares (glTF's +Y); ``None`` where none is known.

    Attributes
    ----------
    uv, corner_normals : numpy.ndarray of float64 or None
        The corner attributes of the kept faces, row for row with ``faces``.
    skin : engine.core.geometry.skin.Skin or None
    parts : dict of str to (k,) int64 array
        ``{}`` without parts.
    file_up : (3,) float64 array or None

    Raises
    ------
    MeshError
        ``mesh_empty``, ``mesh_bad_shape``, ``mesh_non_finite`` or
        ``mesh_index_out_of_range``.

    Examples
    --------
    >>> m = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> m.vertices.shape, m.faces.shape
    ((3, 3), (1, 3))
    """

    def __init__(self, vertices, faces, name=None, report=None, uv=None, corner_normals=None, skin=None,
                 parts=None, drop_unreferenced=False, file_up=None):
        self.name = name
        self.file_up = None if file_up is None else np.asarray(file_up, dtype=np.float64)
        self.report = report or MeshReport()
        self.vertices = _checked_vertices(vertices)
        F = _checked_faces(faces, len(self.vertices))
        corners = [_checked_corners(values, len(F), width, what)
                   for values, width, what in ((uv, 2, "uv"), (corner_normals, 3, "corner_normals"))]
        self.skin = _checked_skin(skin, len(self.vertices))
        self.parts = _checked_parts(parts, len(self.vertices))
        kept = self._kept_faces(F)
        turned = faces_to_turn(F[kept])
        self.faces, self.uv, self.corner_normals = (None if c is None else _turned_corners(c[kept], turned)
                                                    for c in (F, *corners))
        self.report.faces_turned = int(turned.sum())
        if turned.any():
            log.warning("%s: turned %d face(s) over to the winding of their neighbours, e.g. face %d",
                        self.name or "mesh", int(turned.sum()), int(kept[np.flatnonzero(turned)[0]]))
        self._find_unreferenced(drop_unreferenced)
        self._report_topology()

    @classmethod
    def load(cls, path, name=None, pose="bind"):
        """Read an OBJ, PLY, OFF, STL, glTF/VRM or FBX file with its UVs, normals, parts and skin
        (:func:`meshio.read`); unreferenced vertices are dropped.

        Parameters
        ----------
        path : str or os.PathLike
            The file; its extension picks the reader.
        name : str, optional
            Defaults to the file's stem.
        pose : {"bind", "node"}
            Where a skinned file's mesh is placed (see :func:`meshio.read`).

        Raises
        ------
        MeshError
            ``mesh_file_not_found``, ``mesh_format_unsupported``, ``mesh_parse_error``,
            or any code of the constructor.
        ArgumentError
            ``bad_argument`` for an unknown ``pose``.
        """
        found = meshio.read(path, pose)
        stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
        return cls(found.vertices, found.faces, name=name or stem, report=MeshReport(vertices_welded=found.welded),
                   uv=found.uv, corner_normals=found.corner_normals, skin=found.skin, parts=found.parts,
                   drop_unreferenced=True, file_up=found.up)

    def save(self, path, vertices=None):
        """Write the mesh (or the same faces with other ``vertices`` ``(n,3)``) to ``path``.

        An OBJ keeps the UVs, and the corner normals when it holds the rest positions (for
        other positions they would be stale); other formats hold positions and faces.
        """
        positions = self.vertices if vertices is None else np.asarray(vertices)
        if Path(path).suffix.lower() == ".obj":
            normals = self.corner_normals if vertices is None else None
            Path(path).write_text("# rigless mesh\n" + meshio.obj_points(positions)
                                  + meshio.obj_corners(self.faces, self.uv, normals))
            return
        import trimesh

        trimesh.Trimesh(positions, self.faces, process=False).export(os.fspath(path))

    # -- connectivity -------------------------------------------------------------------

    @property
    def n_vertices(self):
        return len(self.vertices)

    @property
    def edges(self):
        """Unique undirected edges, ``(e,2) int64`` with ``edges[:,0] < edges[:,1]``, sorted."""
        return self._edge_uses[0]

    @cached_property
    def _edge_uses(self):
        return edge_uses(self.faces)

    @cached_property
    def adjacency(self):
        """Symmetric vertex adjacency, ``(n,n)`` CSR matrix of ones."""
        n = self.n_vertices
        i, j = self.edges[:, 0], self.edges[:, 1]
        data = np.ones(2 * len(i))
        return sp.csr_matrix((data, (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))

    @cached_property
    def component_labels(self):
        """Connected component of each vertex, ``(n,) int``; isolated vertices get their own."""
        return connected_components(self.adjacency, directed=False)[1]

    @cached_property
    def touching(self):
        """Glue edges ``(g,2)`` between the shells that touch at rest, computed once
        (:func:`engine.core.geometry.shells.touching_pairs` over the vertices faces use)."""
        from engine.core.geometry.shells import touching_pairs   # shells builds on meshes
        referenced = np.zeros(self.n_vertices, dtype=bool)
        referenced[self.faces.ravel()] = True
        return touching_pairs(self, referenced)

    @property
    def n_components(self):
        return int(self.component_labels.max()) + 1 if self.n_vertices else 0

    @cached_property
    def bbox_diagonal(self):
        """Length of the bounding-box diagonal, in mesh units."""
        return float(np.linalg.norm(self.vertices.max(axis=0) - self.vertices.min(axis=0)))

    def face_areas(self, vertices=None):
        """Triangle areas ``(m,)`` for the rest positions or for ``vertices`` ``(n,3)``."""
        return triangle_areas(self.vertices if vertices is None else vertices, self.faces)

    def surface_area(self, vertices=None):
        return float(self.face_areas(vertices).sum())

    # -- validation ---------------------------------------------------------------------

    def _kept_faces(self, faces):
        """Ids of the faces to keep: degenerate ones dropped, the first of each duplicate set kept."""
        repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
        areas = triangle_areas(self.vertices, faces)
        scale = float(np.ptp(self.vertices, axis=0).max()) or 1.0
        degenerate = repeated | (areas <= 1e-14 * scale * scale)
        if degenerate.any():
            log.warning("%s: dropped %d degenerate face(s), e.g. face %d",
                        self.name or "mesh", int(degenerate.sum()), int(np.flatnonzero(degenerate)[0]))
        kept = np.flatnonzero(~degenerate)
        first = unique_rows(np.sort(faces[kept], axis=1))[0]
        duplicates = len(kept) - len(first)
        if duplicates:
            log.warning("%s: dropped %d duplicate face(s)", self.name or "mesh", duplicates)
        kept = kept[np.sort(first)]
        if not len(kept):
            raise MeshError("the mesh has no usable (non-degenerate) triangle", code="mesh_empty")
        self.report.degenerate_faces_dropped = int(degenerate.sum())
        self.report.duplicate_faces_dropped = duplicates
        return kept

    def _find_unreferenced(self, drop):
        """Report the vertices no face uses and, with ``drop``, remove them (skin and parts follow)."""
        referenced = np.zeros(self.n_vertices, dtype=bool)
        referenced[self.faces.ravel()] = True
        unused = np.flatnonzero(~referenced)
        self.report.unreferenced_vertices = unused.tolist()
        if not len(unused):
            return
        log.warning("%s: %d unreferenced vertex(es)%s, e.g. %d", self.name or "mesh", len(unused),
                    " dropped" if drop else "", int(unused[0]))
        if drop:
            keep = np.flatnonzero(referenced)
            new_id = np.cumsum(referenced) - 1
            self.vertices = np.ascontiguousarray(self.vertices[keep])
            self.faces = np.ascontiguousarray(new_id[self.faces])
            self.skin = None if self.skin is None else self.skin.taken(keep)
            self.parts = {name: new_id[ids[referenced[ids]]] for name, ids in self.parts.items()
                          if referenced[ids].any()}
            self.report.unreferenced_vertices_dropped = len(unused)

    def _report_topology(self):
        uses = self._edge_uses[1]
        self.report.boundary_edges = int((uses == 1).sum())
        self.report.non_manifold_edges = int((uses > 2).sum())
        self.report.components = self.n_components
        self.report.skin_joints = 0 if self.skin is None else len(self.skin.joint_names)
        self.report.parts = len(self.parts)


def triangle_areas(V, F):
    """Areas ``(m,)`` of triangles ``F`` ``(m,3)`` over positions ``V`` ``(n,3)``."""
    a, b, c = (V[np.ascontiguousarray(F[:, k])] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _checked_vertices(vertices):
    try:
        V = np.ascontiguousarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"vertices are not numbers: {exc}", code="mesh_bad_shape") from exc
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"vertices must have shape (n,3), got {V.shape}", code="mesh_bad_shape")
    if not len(V):
        raise MeshError("the mesh has no vertices", code="mesh_empty")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise MeshError(f"{int(bad.sum())} vertex(es) have NaN or infinite coordinates, "
                        f"e.g. vertex {int(np.flatnonzero(bad)[0])}",
                        code="mesh_non_finite", count=int(bad.sum()))
    return V


def _checked_faces(faces, n):
    try:
        F = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"faces are not integers: {exc}", code="mesh_bad_shape") from exc
    if F.size == 0:
        raise MeshError("the mesh has no faces", code="mesh_empty")
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"faces must have shape (m,3) (triangles only), got {F.shape}",
                        code="mesh_bad_shape")
    if not np.issubdtype(F.dtype, np.integer):
        if not (np.isfinite(F).all() and (F == np.round(F)).all()):
            raise MeshError("face indices must be integers", code="mesh_bad_shape")
    F = np.ascontiguousarray(F, dtype=np.int64)
    bad = (F < 0) | (F >= n)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise MeshError(f"face {row} refers to vertex {int(F[row][bad[row]][0])}, "
                        f"but the mesh has {n} vertices", code="mesh_index_out_of_range")
    return F


def within_rings(adjacency, seeds, rings):
    """``(n,)`` bool: the vertices ``seeds (k,)`` and every one within ``rings`` edges of them on
    the graph ``adjacency (n,n)``, by one breadth-first search from all seeds at once, cut off
    at ``rings``."""
    if not len(seeds):
        return np.zeros(adjacency.shape[0], dtype=bool)
    hops = dijkstra(adjacency, unweighted=True, indices=seeds, min_only=True, limit=float(rings))
    return np.isfinite(hops)


def edge_uses(F):
    """``(edges (e,2) int64, faces using each edge (e,))`` of triangles ``F (m,3)``; each edge
    has its smaller id first, edges in sorted order."""
    half = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    first, _, counts = unique_rows(half)
    return half[first], counts


def faces_to_turn(F):
    """``(m,) bool``: the faces of ``F (m,3)`` to turn over so that the two faces of every edge
    they share with no other run it in opposite directions, each connected piece keeping the
    winding of its first face (an upload's flipped triangles); a piece that cannot be so wound
    (a Moebius strip) is left as it is.

    Solved on the double cover of the faces' graph: node ``f`` is face ``f`` as given, node
    ``m + f`` it turned over; two faces that agree join as given to as given (and turned to
    turned), two that disagree as given to turned. A face is turned when its turned node is
    connected to its piece's first face as given."""
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, edge, counts = unique_rows(np.sort(half, axis=1))
    pairs = np.flatnonzero(counts[edge] == 2)
    pairs = pairs[np.argsort(edge[pairs], kind="stable")].reshape(-1, 2)      # an edge's two half-edges
    same = half[pairs[:, 0], 0] == half[pairs[:, 1], 0]                        # run alike: one must turn
    if not same.any():
        return np.zeros(m, dtype=bool)
    a, b = pairs[:, 0] % m, pairs[:, 1] % m
    piece = connected_components(sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m)), directed=False)[1]
    cover = sp.coo_matrix((np.ones(2 * len(a)), (np.concatenate([a, a + m]), np.concatenate([b + m * same, b + m * ~same]))),
                          shape=(2 * m, 2 * m))
    label = connected_components(cover, directed=False)[1]
    first = np.unique(piece, return_index=True)[1][piece]                     # each face's piece's first face
    return (label[m + np.arange(m)] == label[first]) & (label[np.arange(m)] != label[first])


def _turned_corners(values, turned):
    """Per-corner ``values (m,3,...)`` with the corners of the faces flagged ``turned (m,)``
    reversed, contiguous."""
    flag = turned.reshape(-1, *[1] * (values.ndim - 1))
    return np.ascontiguousarray(np.where(flag, values[:, ::-1], values))


def _checked_skin(skin, n):
    """``skin`` if its weights have a row per vertex (or ``None``), else ``mesh_bad_shape``."""
    if skin is not None and skin.weights.shape[0] != n:
        raise MeshError(f"the skin weighs {skin.weights.shape[0]} vertices, the mesh has {n}",
                        code="mesh_bad_shape")
    return skin


def _checked_parts(parts, n):
    """``{name: (k,) int64 ids}`` of ``parts`` (``{}`` for ``None``), ids checked against ``n``."""
    out = {}
    for name, ids in (parts or {}).items():
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if len(ids) and (ids.min() < 0 or ids.max() >= n):
            raise MeshError(f"part '{name}' refers to a vertex outside [0, {n})", code="mesh_index_out_of_range")
        out[str(name)] = ids
    return out


def _checked_corners(values, m, width, what):
    """``values`` as ``(m,3,width) float64`` (or ``None``), or a coded :class:`MeshError`."""
    if values is None:
        return None
    try:
        A = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{what} are not numbers: {exc}", code="mesh_bad_shape") from exc
    checks.shaped(A, what, (m, 3, width), MeshError, "mesh_bad_shape")
    if not np.isfinite(A).all():
        raise MeshError(f"{what} contain NaN or infinite values", code="mesh_non_finite")
    return A
