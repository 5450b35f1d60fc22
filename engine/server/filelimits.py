"""Files checked before they are read: kind, size, holes and the counts their headers declare.

A command that reads a workspace file (``mesh.load``, ``scene.load``, ``batch``) first calls
:func:`checked_file`, so no file can take the engine down or hold it for long: a folder or
device where a file is expected is ``path_not_a_file``; a file over ``--max-file-bytes`` is
``file_too_large``; a sparse file (more than half of it holes: a 20 GB file of a few
blocks) is ``file_sparse``, refused at once without reading it. :func:`checked_mesh_file`
also reads the start of a mesh file for the counts it declares (OFF and PLY headers, binary
STL's triangle count) and counts an OBJ's ``v`` and ``f`` lines, refusing more vertices than
``--max-vertices`` or far more faces than vertices (:data:`FACES_PER_VERTEX`) with
``file_too_large`` before the parser builds anything, and a file that declares no vertex or
no face (an OBJ of a gigabyte of zeros) with ``mesh_empty``. A glTF file (``.gltf``, ``.glb``,
``.vrm``) declares its counts in its accessors; a ``.gltf``'s external buffers are files too,
each resolved (inside the workspace) and checked like the file itself, with their total
within ``--max-file-bytes`` (a buffer pointing at ``/dev/zero`` would be read for ever).
Readers that resolve and read files themselves (scene files and the meshes they name) get a
:class:`CheckedReads` in place of the workspace, whose ``resolve`` checks what it resolves.
"""

import json
import os
import re
import stat
import struct
from pathlib import Path
from urllib.parse import unquote

from engine.core.geometry.meshio import FORMATS as MESH_FORMATS
from engine.errors import MeshError, RiglessError

#: Bytes of a mesh file read for its header, and at a time when counting an OBJ's records.
HEADER_BYTES, CHUNK_BYTES = 1 << 16, 16 << 20
#: Most faces a mesh file may declare per vertex (a closed triangle mesh has about 2), plus
#: :data:`FACES_SLACK` for tiny meshes.
FACES_PER_VERTEX, FACES_SLACK = 8, 1024
#: Extensions of glTF files (``.vrm`` is a glb with a humanoid extension).
GLTF = (".gltf", ".glb", ".vrm")
#: Files at most this large are never taken for sparse (small files may live inline in the inode).
SPARSE_FLOOR = 1 << 20


def checked_file(path, max_bytes):
    """``path`` if it is a regular, non-sparse file of at most ``max_bytes`` bytes.

    A path that does not exist is returned as it is, so the caller's reader gives its own
    not-found code.

    Raises
    ------
    RiglessError
        ``path_not_a_file``, ``file_too_large`` or ``file_sparse``.
    """
    try:
        info = os.stat(path)
    except FileNotFoundError:
        return path
    name = os.path.basename(path)
    if not stat.S_ISREG(info.st_mode):
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file"
        raise RiglessError(f"'{name}' is {kind}: give the path of a file", code="path_not_a_file")
    if info.st_size > SPARSE_FLOOR and info.st_blocks * 512 < info.st_size // 2:
        raise RiglessError(f"'{name}' is a sparse file ({info.st_size} bytes, {info.st_blocks * 512} stored): "
                           "mostly holes, refused unread", code="file_sparse")
    if info.st_size > max_bytes:
        raise RiglessError(f"'{name}' is {info.st_size} bytes; the limit is {max_bytes} (see --max-file-bytes)",
                           code="file_too_large", bytes=info.st_size, limit=max_bytes)
    return path


def checked_mesh_file(path, max_bytes, max_vertices, resolve):
    """:func:`checked_file`, then the mesh file's declared vertex and face counts against
    ``max_vertices`` and the files it refers to (see the module docstring); returns ``path``.

    Parameters
    ----------
    path : pathlib.Path
        The mesh file, resolved inside the workspace.
    max_bytes, max_vertices : int
    resolve : callable(str) -> pathlib.Path
        Resolves a path a file refers to inside the workspace (``Workspace.resolve``), or raises.
    """
    checked_file(path, max_bytes)
    if not os.path.isfile(path) or os.path.getsize(path) == 0:
        return path
    ext = os.path.splitext(path)[1].lower()
    with open(path, "rb") as f:
        if ext in GLTF:
            counts = _gltf(path, f, max_bytes, resolve)
        else:
            counts = _declared(ext, f)
    if counts is not None:
        _check_counts(os.path.basename(path), *counts, max_vertices)
    return path


def _declared(ext, f):
    """``(vertices, faces)`` the mesh file ``f`` (open, binary) of extension ``ext`` declares, or
    None; ``mesh_empty`` for a file that declares no vertex or no face."""
    head = f.read(HEADER_BYTES)
    if ext == ".stl" and not head.lstrip().startswith(b"solid") and len(head) >= 84:
        return None, int.from_bytes(head[80:84], "little")  # a triangle soup: welding decides the vertices
    if ext == ".obj":
        f.seek(0)
        counts, anywhere = _records(f)
    elif ext == ".off" and (numbers := re.match(rb"\s*[A-Z]*OFF\s+(?:#[^\n]*\s+)*(\d+)\s+(\d+)", head)):
        counts = anywhere = int(numbers[1]), int(numbers[2])
    elif ext == ".ply" and len(found := dict(re.findall(rb"element\s+(vertex|face)\s+(\d+)", head))) == 2:
        counts = anywhere = int(found[b"vertex"]), int(found[b"face"])
    else:
        return None
    if 0 in anywhere:
        raise MeshError(f"'{os.path.basename(f.name)}' holds no {'vertex' if anywhere[0] == 0 else 'face'}: "
                        "nothing to load", code="mesh_empty")
    return counts


class CheckedReads:
    """A :class:`~engine.core.files.Workspace` for a reader: ``resolve`` also checks the file
    it resolves (:func:`checked_mesh_file` for mesh formats, else :func:`checked_file`); every
    other attribute is the workspace's.

    Parameters
    ----------
    workspace : engine.core.files.Workspace
    limits : engine.server.context.Limits
        ``max_file_bytes`` and ``max_vertices``.
    """

    def __init__(self, workspace, limits):
        self.workspace, self.limits = workspace, limits

    def resolve(self, path):
        resolved = self.workspace.resolve(path)
        if resolved.suffix.lower() in MESH_FORMATS:
            return checked_mesh_file(resolved, self.limits.max_file_bytes, self.limits.max_vertices,
                                     self.workspace.resolve)
        return checked_file(resolved, self.limits.max_file_bytes)

    def __getattr__(self, name):
        return getattr(self.workspace, name)


def _gltf(path, f, max_bytes, resolve):
    """``(vertices, faces)`` a glTF file ``f`` declares, after checking its external buffers."""
    data = f.read(20)
    if data[:4] == b"glTF":  # glb: a 12-byte header, then the JSON chunk (length, type, bytes)
        length, kind = struct.unpack_from("<I4s", data, 12) if len(data) == 20 else (0, b"")
        data = f.read(length) if kind == b"JSON" else b""
    else:
        data += f.read()
    try:
        gltf = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None  # the reader says what is wrong with it
    if not isinstance(gltf, dict):
        return None
    total = 0
    for buffer in _listed(gltf, "buffers"):
        uri = buffer.get("uri")
        if isinstance(uri, str) and not uri.startswith("data:"):
            referred = resolve(str(Path(path).parent / unquote(uri)))
            checked_file(referred, max_bytes)
            total += os.path.getsize(referred) if os.path.isfile(referred) else 0
    if total > max_bytes:
        raise RiglessError(f"the buffers of '{Path(path).name}' hold {total} bytes; the limit is {max_bytes} "
                           "(see --max-file-bytes)", code="file_too_large", bytes=total, limit=max_bytes)
    accessors = _listed(gltf, "accessors")

    def count(index):
        ok = isinstance(index, int) and 0 <= index < len(accessors)
        return accessors[index].get("count") if ok and isinstance(accessors[index].get("count"), int) else 0

    primitives = [p for m in _listed(gltf, "meshes") for p in _listed(m, "primitives")]
    vertices = sum(count(p.get("attributes", {}).get("POSITION")) for p in primitives
                   if isinstance(p.get("attributes"), dict))
    return vertices, sum(count(p.get("indices")) for p in primitives) // 3


def _listed(spec, key):
    """The maps listed under ``key`` of the JSON map ``spec`` (anything else left out)."""
    items = spec.get(key, []) if isinstance(spec, dict) else []
    return [item for item in items if isinstance(item, dict)] if isinstance(items, list) else []


def _records(f):
    """``((v, f), (v anywhere, f anywhere))`` of the OBJ file ``f``, read in chunks: how many
    lines start with a vertex and a face record (a lower bound, for the limits), and how often
    the keywords appear anywhere (an upper bound, for emptiness: records may be indented)."""
    lines, anywhere = {b"v": 0, b"f": 0}, {b"v": 0, b"f": 0}
    tail = b"\n"  # a file's first line counts like any other
    while chunk := f.read(CHUNK_BYTES):
        text = tail + chunk
        for keyword in lines:
            for record in (keyword + b" ", keyword + b"\t"):
                lines[keyword] += text.count(b"\n" + record)
                anywhere[keyword] += text.count(record)
        tail = text[-2:]  # a record split by the chunk is found in the next text, and only there
    return (lines[b"v"], lines[b"f"]), (anywhere[b"v"], anywhere[b"f"])


def _check_counts(name, vertices, faces, max_vertices):
    if vertices is None:
        vertices = max_vertices
    elif vertices > max_vertices:
        raise RiglessError(f"'{name}' declares {vertices} vertices; the limit is {max_vertices} (see --max-vertices)",
                           code="file_too_large", vertices=vertices, limit=max_vertices)
    if faces > FACES_PER_VERTEX * vertices + FACES_SLACK:
        raise RiglessError(f"'{name}' declares {faces} faces for {vertices} vertices (at most "
                           f"{FACES_PER_VERTEX} a vertex): not a surface, refused unread",
                           code="file_too_large", faces=faces, vertices=vertices)
