"""Triangle meshes: validation, per-corner attributes and the connectivity facts the solver needs.

A :class:`Mesh` holds ``vertices`` ``(n,3) float64`` and ``faces`` ``(m,3) int64``, both
C-contiguous, and optionally ``uv`` ``(m,3,2)`` and ``corner_normals`` ``(m,3,3)`` per face
corner (positions stay welded; a UV seam is two corners of one vertex with different UVs).
Construction validates and cleans: non-finite values and out-of-range indices are errors;
degenerate and duplicate faces are dropped with a warning (with their corners); unreferenced
vertices, open boundaries and connected components are reported in :attr:`Mesh.report`.
Reading and writing files is :mod:`engine.core.meshio`.
"""

import logging
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from engine.core import checks, meshio
from engine.core.rows import unique_rows
from engine.errors import MeshError

log = logging.getLogger(__name__)


@dataclass
class MeshReport:
    """What validation found and did; every count refers to the input as given."""

    degenerate_faces_dropped: int = 0
    duplicate_faces_dropped: int = 0
    vertices_welded: int = 0
    unreferenced_vertices: list = field(default_factory=list)
    boundary_edges: int = 0
    components: int = 0

    def to_dict(self):
        """The report as a plain dict (unreferenced vertices as a count and a sample)."""
        return {
            "degenerate_faces_dropped": self.degenerate_faces_dropped,
            "duplicate_faces_dropped": self.duplicate_faces_dropped,
            "vertices_welded": self.vertices_welded,
            "unreferenced_vertices": len(self.unreferenced_vertices),
            "boundary_edges": self.boundary_edges,
            "components": self.components,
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

    Attributes
    ----------
    uv, corner_normals : numpy.ndarray of float64 or None
        The corner attributes of the kept faces, row for row with ``faces``.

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

    def __init__(self, vertices, faces, name=None, report=None, uv=None, corner_normals=None):
        self.name = name
        self.report = report or MeshReport()
        self.vertices = _checked_vertices(vertices)
        F = _checked_faces(faces, len(self.vertices))
        corners = [_checked_corners(values, len(F), width, what)
                   for values, width, what in ((uv, 2, "uv"), (corner_normals, 3, "corner_normals"))]
        kept = self._kept_faces(F)
        self.faces = np.ascontiguousarray(F[kept])
        self.uv, self.corner_normals = (None if c is None else np.ascontiguousarray(c[kept]) for c in corners)
        self._report_topology()

    @classmethod
    def load(cls, path, name=None):
        """Read an OBJ, PLY, OFF, STL or glTF file, with its UVs and normals (:func:`meshio.read`).

        Parameters
        ----------
        path : str or os.PathLike
            The file; its extension picks the reader.
        name : str, optional
            Defaults to the file's stem.

        Raises
        ------
        MeshError
            ``mesh_file_not_found``, ``mesh_format_unsupported``, ``mesh_parse_error``,
            or any code of the constructor.
        """
        found = meshio.read(path)
        stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
        return cls(found.vertices, found.faces, name=name or stem, report=MeshReport(vertices_welded=found.welded),
                   uv=found.uv, corner_normals=found.corner_normals)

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

    def _report_topology(self):
        referenced = np.zeros(self.n_vertices, dtype=bool)
        referenced[self.faces.ravel()] = True
        self.report.unreferenced_vertices = np.flatnonzero(~referenced).tolist()
        if self.report.unreferenced_vertices:
            log.warning("%s: %d unreferenced vertex(es), e.g. %d", self.name or "mesh",
                        len(self.report.unreferenced_vertices), self.report.unreferenced_vertices[0])
        self.report.boundary_edges = int((self._edge_uses[1] == 1).sum())
        self.report.components = self.n_components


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


def edge_uses(F):
    """``(edges (e,2) int64, faces using each edge (e,))`` of triangles ``F (m,3)``; each edge
    has its smaller id first, edges in sorted order."""
    half = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    first, _, counts = unique_rows(half)
    return half[first], counts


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
