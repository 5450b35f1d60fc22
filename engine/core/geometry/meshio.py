"""Mesh files: reading OBJ, PLY, OFF, STL, glTF/VRM and FBX with their UVs, normals, parts and
skins; writing OBJ and PLY.

glTF and VRM go through :mod:`engine.core.geometry.gltfread` and FBX through :mod:`engine.core.geometry.fbxread`,
which place skinned meshes by their joints (in the bind or the node pose); the other formats
go through trimesh. Readers split a vertex wherever a corner's UV or normal differs (UV
seams, hard edges, STL's triangle soup, glTF's per-vertex attributes). The attributes are
taken per face corner, ``(m,3,k)``, before the positions are welded back (bit-identical
positions become one vertex, keeping the first one's skin weights), so seams keep their UVs
and the solver sees one connected surface. The writers are the ones the exporters use for
mesh sequences.
"""

import io
import os
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from engine.core.geometry import fbxread, gltfread
from engine.core.geometry.rows import unique_rows
from engine.core.geometry.skin import Skin, placed, unit_normals
from engine.errors import ArgumentError, MeshError

#: File formats :func:`read` reads, by lower-case extension.
FORMATS = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf", ".vrm", ".fbx")
#: Formats whose readers split a vertex per face corner; a PLY file is welded too when it
#: carries UVs or normals (its vertices were split for them when it was written).
_WELDED_FORMATS = (".obj", ".stl", ".glb", ".gltf", ".vrm")
#: Vertices of those formats closer than this fraction of the largest coordinate (a few float32
#: roundings) are welded too: Paladin's skinned seam left one pair 1e-8 apart, an edge whose
#: length is rounding noise, stretched 6.7 times by any bend.
NEAR_WELD = 1e-6
#: The up axis a format's specification declares, by extension: glTF 2.0 (and VRM, a glb) is
#: +Y up. OBJ, PLY, OFF and STL declare none; FBX's own axes are read into its coordinates.
DECLARED_UP = dict.fromkeys((".glb", ".gltf", ".vrm"), (0.0, 1.0, 0.0))
#: Where a skinned mesh is placed: its bind pose or the file's node pose.
POSES = ("bind", "node")


class MeshFile(NamedTuple):
    """What :func:`read` found: welded positions, faces, per-corner attributes, parts and skin."""

    vertices: np.ndarray  #: (n,3) float64
    faces: np.ndarray  #: (m,3) int64
    uv: np.ndarray | None  #: (m,3,2) float64 texture coordinates, origin bottom-left
    corner_normals: np.ndarray | None  #: (m,3,3) float64 unit normals from the file
    welded: int  #: how many vertices welding merged
    parts: dict  #: part name -> (k,) int64 vertex ids; {} for a file of one unnamed part
    skin: Skin | None  #: joints and (n,k) weights of a skinned file
    up: tuple | None = None  #: (3,) the up axis the format declares (glTF's +Y), None where it declares none


def read(path, pose="bind"):
    """Read a mesh file; the extension picks the reader.

    Parameters
    ----------
    path : str or os.PathLike
    pose : {"bind", "node"}
        Where a skinned glTF/VRM/FBX mesh is placed: skinned with every joint at its bind
        matrix and placed where the node pose puts the skeleton (``bind``), or as the file's
        node pose skins it (``node``, what glTF viewers show). Other meshes ignore it.

    Returns
    -------
    MeshFile
        ``uv`` and ``corner_normals`` are ``None`` unless every part of the file has them.
        UVs follow the OBJ/USD convention (``v`` up from the bottom; glTF's are flipped on
        reading). Normals are scaled to unit length. Units and axes are the file's; ``up`` the
        axis its format declares up (:data:`DECLARED_UP`).

    Raises
    ------
    MeshError
        ``mesh_format_unsupported``, ``mesh_file_not_found``, ``mesh_parse_error``, or
        ``mesh_empty`` for a glTF/VRM/FBX scene with no mesh (an animation-only file).
    ArgumentError
        ``bad_argument`` for an unknown ``pose``.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise MeshError(f"cannot read '{path}': supported formats are {', '.join(FORMATS)}",
                        code="mesh_format_unsupported")
    if pose not in POSES:
        raise ArgumentError(f"pose must be one of {list(POSES)}, got {pose!r}")
    if not os.path.isfile(path):
        raise MeshError(f"no mesh file at '{path}'", code="mesh_file_not_found")
    reader = _reader(ext)
    try:
        parts, skin = reader(path, pose)
        vertices, faces, uv, normals = _joined([p[1:] for p in parts])
    except MeshError:
        raise
    except Exception as exc:  # any other reader failure is a parse error for the user
        raise MeshError(f"cannot parse '{path}' as {ext[1:].upper()}: {exc}",
                        code="mesh_parse_error") from exc
    if not len(vertices) and ext in (".glb", ".gltf", ".vrm", ".fbx"):
        raise MeshError(f"'{path}' holds no mesh to load, only a scene without geometry (an animation-only "
                        "export: a skeleton and its motion); load the character it animates instead, and play "
                        "this motion with `retarget` (glTF directly; an FBX converted to glb in Blender: "
                        "File > Import > FBX, then File > Export > glTF)", code="mesh_empty")
    names = _part_ids(parts) if len(parts) > 1 or (parts and parts[0][0]) else {}
    welded = 0
    if len(vertices) and (ext in _WELDED_FORMATS or uv is not None or normals is not None):
        vertices, faces, keep, new_id = _weld(vertices, faces)
        welded = len(new_id) - len(keep)
        if welded:
            skin = None if skin is None else skin.taken(keep)
            names = {name: np.unique(new_id[ids]) for name, ids in names.items()}
    return MeshFile(vertices, faces, uv, normals, welded, names, skin, DECLARED_UP.get(ext))


def _reader(ext):
    """``read(path, pose) -> (parts, skin)`` for a file extension (see :func:`gltfread.read`)."""
    if ext in (".glb", ".gltf", ".vrm"):
        return gltfread.read
    if ext == ".fbx":
        try:
            import ufbx  # noqa: F401  (pyufbx: FBX node transforms)
        except ImportError as exc:
            raise MeshError("reading FBX needs the fbx extra (.venv/bin/pip install pyufbx, a minute to build); or convert the "
                            "file in Blender: File > Import > FBX, then File > Export > glTF",
                            code="mesh_format_unsupported") from exc
        return fbxread.read
    return _trimesh_parts


def _trimesh_parts(path, pose):
    """``(parts, None)`` of a file trimesh reads: ``(name, V, F, uv, normals)`` per placed mesh."""
    import trimesh  # I/O stays at the edge: the solver never needs it

    # OBJ materials would load texture images
    loaded = trimesh.load(path, process=False, skip_materials=path.lower().endswith(".obj"))
    return [(name,) + _part(g, matrix) for name, g, matrix in _placed(loaded)], None


def _part_ids(parts):
    """``{name: (k,) int64 vertex ids}`` of parts concatenated in order; repeated names get ``#2``, ..."""
    out, start = {}, 0
    for name, V, *_ in parts:
        key, k = name or "part", 1
        while key in out:
            k += 1
            key = f"{name or 'part'}#{k}"
        out[key] = np.arange(start, start + len(V), dtype=np.int64)
        start += len(V)
    return out


def obj_points(V, normals=None):
    """The ``v`` lines of a Wavefront OBJ, and ``vn`` lines of per-vertex ``normals`` ``(n,3)``.

    Numbers round-trip exactly: 9 significant digits for float32 arrays, 17 for others.
    """
    return _exact_text("v", V) + ("" if normals is None else _exact_text("vn", normals))


def obj_corners(F, uv=None, normals=None, vertex_normals=False):
    """The ``vt`` (and ``vn``) lines and the ``f v/vt/vn`` faces of a Wavefront OBJ.

    Parameters
    ----------
    F : (m,3) array_like of int
    uv : (m,3,2) array_like of float, optional
        Texture coordinates per face corner; each distinct one is written once.
    normals : (m,3,3) array_like of float, optional
        Normals per face corner; each distinct one is written once.
    vertex_normals : bool
        Instead of ``normals``: each corner's normal is its vertex's, written by
        :func:`obj_points` (``vn`` number = ``v`` number).

    Returns
    -------
    str
        To follow :func:`obj_points`; faces are ``f v/vt/vn``, ``f v//vn``, ``f v/vt`` or ``f v``.
    """
    F = np.asarray(F, dtype=np.int64)
    columns, blocks = [F + 1], []
    for keyword, values in (("vt", uv), ("vn", normals)):
        if values is not None:
            values = np.asarray(values)
            distinct, ids = np.unique(values.reshape(-1, values.shape[-1]), axis=0, return_inverse=True)
            blocks.append(_exact_text(keyword, distinct))
            columns.append(ids.reshape(F.shape) + 1)
    if vertex_normals:
        columns.append(F + 1)
    with_normals = vertex_normals or normals is not None
    corner = "%d//%d" if with_normals and uv is None else "/".join(["%d"] * len(columns))
    return "".join(blocks) + _text(np.stack(columns, axis=2).reshape(len(F), -1), "f " + " ".join([corner] * 3))


def ply_bytes(V, F, normals=None, comment=""):
    """A binary little-endian PLY: float32 ``x y z`` (and ``nx ny nz``) per vertex, int32 faces.

    Parameters
    ----------
    V : (n,3) array_like of float
    F : (m,3) array_like of int
    normals : (n,3) array_like of float, optional
        Per-vertex normals (PLY has no per-corner attributes).
    comment : str
        A header comment line.
    """
    columns = [np.asarray(V, dtype="<f4")] + ([] if normals is None else [np.asarray(normals, dtype="<f4")])
    vertex_block = np.ascontiguousarray(np.concatenate(columns, axis=1))
    names = ["x", "y", "z"] + ([] if normals is None else ["nx", "ny", "nz"])
    face_block = np.empty(len(F), dtype=[("n", "u1"), ("ids", "<i4", (3,))])
    face_block["n"] = 3
    face_block["ids"] = F
    header = ("ply\nformat binary_little_endian 1.0\n" + (f"comment {comment}\n" if comment else "")
              + f"element vertex {len(vertex_block)}\n" + "".join(f"property float {p}\n" for p in names)
              + f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
    return header.encode("ascii") + vertex_block.tobytes() + face_block.tobytes()


def _placed(loaded):
    """``[(name, trimesh.Trimesh, (4,4) matrix)]``: a mesh as it is (no name), or a scene's
    meshes by node name with their node transforms."""
    if not hasattr(loaded, "graph"):
        return [("", loaded, np.eye(4))]
    placed = [(node,) + tuple(loaded.graph[node]) for node in loaded.graph.nodes_geometry]
    return [(node, loaded.geometry[name], matrix) for node, matrix, name in placed
            if hasattr(loaded.geometry[name], "faces")]


def _part(geometry, matrix):
    """``(V (k,3), F (m,3), uv (m,3,2) or None, normals (m,3,3) or None)`` of one placed mesh."""
    # trimesh keeps normals read from the file in its cache; asking for them would compute some
    normals = geometry._cache["vertex_normals"] if "vertex_normals" in geometry._cache else None
    V, normals = placed(np.asarray(geometry.vertices, dtype=np.float64), matrix,
                        None if normals is None else np.asarray(normals, dtype=np.float64))
    F = np.asarray(geometry.faces, dtype=np.int64).reshape(-1, 3)
    uv = getattr(geometry.visual, "uv", None)
    uv = None if uv is None or len(uv) != len(V) else np.asarray(uv, dtype=np.float64)[F]
    return V, F, uv, None if normals is None else unit_normals(normals)[F]


def _joined(parts):
    """One ``(V, F, uv, normals)`` of several parts; an attribute survives if every part has it."""
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), None, None
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    V = np.concatenate([p[0] for p in parts])
    F = np.concatenate([p[1] + offset for p, offset in zip(parts, offsets)])
    uv, normals = (None if any(p[k] is None for p in parts) else np.concatenate([p[k] for p in parts])
                   for k in (2, 3))
    return V, F, uv, normals


def _weld(vertices, faces):
    """Merge vertices with identical positions, then those within :data:`NEAR_WELD` of the
    largest coordinate of each other (each cluster into its first vertex).

    Returns
    -------
    V : (n',3), F : (m,3)
    keep : (n',) int64
        The input vertex each output vertex is (the first of its position).
    new_id : (n,) int64
        Each input vertex's output id.
    """
    first, inverse, _ = unique_rows(vertices)
    # keep the surviving vertices in their original order so ids stay predictable
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_id = rank[inverse]
    keep = first[order]
    V = vertices[keep]
    finite = np.isfinite(V).all()   # else the mesh's own check refuses it
    near = cKDTree(V).query_pairs(NEAR_WELD * float(np.abs(V).max()), output_type="ndarray") if finite else []
    if len(near):
        graph = sp.csr_matrix((np.ones(len(near)), (near[:, 0], near[:, 1])), shape=(len(V), len(V)))
        cluster = connected_components(graph, directed=False)[1]
        representative = np.full(cluster.max() + 1, len(V))
        np.minimum.at(representative, cluster, np.arange(len(V)))    # each cluster's first vertex
        survivors = np.unique(representative)
        rank = np.searchsorted(survivors, representative[cluster])  # order kept
        keep, new_id, V = keep[survivors], rank[new_id], V[survivors]
    return V, new_id[faces], keep, new_id


def _exact_text(keyword, rows):
    """``rows`` ``(k,d)`` as ``keyword x y ...`` lines with the digits that round-trip their dtype."""
    rows = np.asarray(rows)
    digits = 9 if rows.dtype == np.float32 else 17
    return _text(rows, " ".join([keyword] + [f"%.{digits}g"] * rows.shape[1]))


def _text(rows, fmt):
    buffer = io.StringIO()
    np.savetxt(buffer, rows, fmt=fmt)
    return buffer.getvalue()
