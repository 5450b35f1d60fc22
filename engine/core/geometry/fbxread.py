"""FBX reading: geometry and skin clusters from the binary records, node matrices from ufbx.

ufbx (``pyufbx``) evaluates the node transforms (pivots, pre-rotations) into world matrices.
Its Python binding (0.0.7) hands out a mesh's double-precision arrays typed as float32 and
gives a skin cluster only its name, so the rest is read here from the binary FBX
records: each ``Deformer`` of class ``Cluster`` holds ``Indexes`` (control points),
``Weights`` and ``Transform``, the map from the geometry into the bone's space at bind time
(glTF's inverse bind matrix), connected bone -> cluster -> skin -> geometry. The mesh is then
placed as glTF places one (:mod:`engine.core.geometry.gltfread`): ``pose="node"`` skins it by the
bones' node world matrices, ``pose="bind"`` keeps the bind shape, placed by the root joint's
node matrix; an unskinned mesh takes its model's world matrix.

Units and axes stay as the file declares them (no conversion is asked of ufbx): Mixamo's Y Bot
reads in centimetres, y up (``scene.settings.unit_meters`` 0.01, ``axes.up`` +Y). Polygons are
triangulated as fans. The first UV and normal layers are read when they are per polygon
corner or per vertex (``ByPolygonVertex``, ``ByVertice``; ``Direct`` or ``IndexToDirect``).
An ASCII FBX is a parse error that says to save it as binary or export glTF.
"""

import struct
import zlib
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from engine.core.geometry.skin import Skin, placed, root_joint, root_placement, skinned, unit_normals

_SCALARS = {b"Y": "<i2", b"C": "<u1", b"I": "<i4", b"F": "<f4", b"D": "<f8", b"L": "<i8"}
_ARRAYS = {b"f": "<f4", b"d": "<f8", b"l": "<i8", b"i": "<i4", b"b": "<u1"}
_MAGIC = b"Kaydara FBX Binary  \x00"


def read(path, pose="bind"):
    """The meshes of a binary FBX file, placed in ``pose``.

    Parameters
    ----------
    path : str or os.PathLike
    pose : {"bind", "node"}

    Returns
    -------
    parts : list of tuple
        ``(name, V (k,3), F (m,3), uv (m,3,2) or None, normals (m,3,3) or None)`` per mesh, in
        the file's units and axes.
    skin : Skin or None
        Over the parts' vertices concatenated in order; joints merged by bone name.

    Raises
    ------
    ValueError
        For a file that is not a binary FBX (ASCII FBX included).
    """
    import ufbx  # I/O stays at the edge

    geometries = _geometries(path)
    scene = ufbx.load_file(str(path))
    try:
        world = {n.name: np.asarray(n.node_to_world, dtype=np.float64).T for n in scene.nodes}
        geometric = {n.name: _geometric(n.geometry_transform) for n in scene.nodes}
        parent = {n.name: (n.parent.name if n.parent is not None and not n.parent.is_root else None)
                  for n in scene.nodes}
    finally:
        scene.close()
    names, columns, binds = [], {}, []
    parts, rows, offset = [], [], 0
    for model, V, F, uv, N, bones in geometries:
        V, N = placed(V, geometric.get(model, np.eye(4)), N)     # the model's geometric offset
        if bones:
            V, N, W, bind_matrices = _placed_skin(V, F, N, bones, world, parent, pose)
            for (bone, *_), bind in zip(bones, bind_matrices):
                if bone not in columns:  # a bone of several meshes: its first mesh's bind matrix
                    columns[bone] = len(names)
                    names.append(bone)
                    binds.append(bind)
            cols = np.array([columns[b[0]] for b in bones], dtype=np.int64)
            W = W.tocoo()
            rows.append((W.row + offset, cols[W.col], W.data))
        else:
            V, N = placed(V, world.get(model, np.eye(4)), N)
        if N is not None:
            N = unit_normals(N)
        parts.append((model, V, F, uv, N))
        offset += len(V)
    skin = None
    if rows:
        r, c, w = (np.concatenate([part[k] for part in rows]) for k in range(3))
        parents = np.array([columns.get(parent.get(name), -1) for name in names], dtype=np.int64)
        skin = Skin(names, parents, np.stack(binds), np.stack([world[name] for name in names]),
                    sp.csr_matrix((w, (r, c)), shape=(offset, len(names))), pose=pose)
    return parts, skin


def _geometric(transform):
    """``(4,4)`` a node's geometric transform (FBX's GeometricTranslation, Rotation and Scaling,
    which move its geometry only, before skinning or the node's own matrix): translation x
    rotation x scale from ufbx's parts (its ``to_matrix`` gives the identity in pyufbx 0.0.7)."""
    t, q, k = transform.translation, transform.rotation, transform.scale
    M = np.eye(4)
    M[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix() * np.array([k.x, k.y, k.z])
    M[:3, 3] = [t.x, t.y, t.z]
    return M


def _placed_skin(V, F, N, bones, world, parent, pose):
    """One skinned geometry placed in ``pose``: ``(V (n,3), normals (m,3,3) or None, weights
    (n,k) CSR, bind matrices (k,4,4))``, placed by the root joint as :mod:`gltfread` does."""
    ibm = np.stack([b[3] for b in bones])
    J = np.stack([world[b[0]] for b in bones])
    inside = {b[0]: k for k, b in enumerate(bones)}
    parents = [inside.get(parent.get(b[0]), -1) for b in bones]
    node, bind, binds = root_placement(J, ibm, parents)
    W = _weights([b[1:3] for b in bones], len(V), root_joint(parents))
    matrices = node if pose == "node" else bind
    if N is not None:  # per corner, moved by its vertex's blend
        N = skinned(V[F.ravel()], W[F.ravel()], matrices, N.reshape(-1, 3))[1].reshape(-1, 3, 3)
    return skinned(V, W, matrices)[0], N, W, binds


def _fans(corners):
    """``(m,3)`` corner ids of the triangles of FBX's ``PolygonVertexIndex`` ``(c,)`` (a
    polygon's last corner stored as ``-id-1``), each polygon a fan from its first corner."""
    ends = np.flatnonzero(corners < 0)
    starts = np.concatenate([[0], ends[:-1] + 1])
    counts = np.maximum(ends - starts - 1, 0)
    first = np.repeat(starts, counts)
    step = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.stack([first, first + step + 1, first + step + 2], axis=1)


def _per_corner(layer, values, index, vertex_of_corner):
    """A ``LayerElement*``'s ``values`` ``(e,d)`` for each polygon corner ``(c,d)``, or ``None``
    when the layer maps them otherwise (per polygon, per edge, all the same)."""
    if layer.value(b"ReferenceInformationType") == b"IndexToDirect":
        values = values[np.clip(layer.value(index), 0, len(values) - 1)]
    mapping = layer.value(b"MappingInformationType")
    if mapping == b"ByPolygonVertex" and len(values) == len(vertex_of_corner):
        return values
    if mapping in (b"ByVertice", b"ByVertex") and len(values) > vertex_of_corner.max(initial=-1):
        return values[vertex_of_corner]
    return None


def _weights(influences, n, root):
    """``(n,k)`` CSR weights, rows scaled to sum 1, from each bone's ``(indexes, weights)``; a
    control point no cluster weighs goes wholly to the ``root`` joint (rather than to the origin)."""
    r = np.concatenate([ids for ids, _ in influences]).astype(np.int64)
    c = np.concatenate([np.full(len(ids), k) for k, (ids, _) in enumerate(influences)])
    w = np.concatenate([values for _, values in influences])
    total = np.bincount(r, weights=w, minlength=n)[:n]
    free = np.flatnonzero(total <= 0)
    r, c = np.concatenate([r, free]), np.concatenate([c, np.full(len(free), root)])
    W = sp.csr_matrix((np.concatenate([w, np.ones(len(free))]), (r, c)), shape=(n, len(influences)))
    total = np.asarray(W.sum(axis=1)).ravel()
    return (sp.diags(1.0 / total) @ W).tocsr()


def _geometries(path):
    """``[(model name, V (n,3), F (m,3), uv (m,3,2) or None, normals (m,3,3) or None, bones)]``
    per mesh geometry of a binary FBX, with ``bones`` a list of
    ``(bone name, indexes (c,), weights (c,), Transform (4,4))``."""
    objects, up, down = _graph(path)

    def linked(ids, kind):
        return [objects[i] for i in ids if i in objects and objects[i].name == kind]

    bones = {}
    for cid, cluster in objects.items():
        if cluster.name == b"Deformer" and cluster.props[2] == b"Cluster" and cluster.child(b"Indexes"):
            bone = linked(down.get(cid, []), b"Model")
            geometry = [g for skin in up.get(cid, []) for g in up.get(skin, []) if g in objects]
            if bone and geometry:
                bones.setdefault(geometry[0], []).append(
                    (_name(bone[0].props[1]), cluster.value(b"Indexes").astype(np.int64),
                     cluster.value(b"Weights").astype(np.float64), cluster.value(b"Transform").reshape(4, 4).T))
    out = []
    for gid, geometry in objects.items():
        if geometry.name == b"Geometry" and geometry.child(b"Vertices") and geometry.child(b"PolygonVertexIndex"):
            model = linked(up.get(gid, []), b"Model")
            V = np.asarray(geometry.value(b"Vertices"), dtype=np.float64).reshape(-1, 3)
            corners = np.asarray(geometry.value(b"PolygonVertexIndex"), dtype=np.int64)
            vertex_of_corner = np.where(corners < 0, ~corners, corners)
            triangles = _fans(corners)
            uv, N = (_layer(geometry.child(layer), key, index, width, vertex_of_corner, triangles)
                     for layer, key, index, width in ((b"LayerElementUV", b"UV", b"UVIndex", 2),
                                                      (b"LayerElementNormal", b"Normals", b"NormalsIndex", 3)))
            out.append((_name(model[0].props[1]) if model else _name(geometry.props[1]), V,
                        vertex_of_corner[triangles], uv, N, bones.get(gid, [])))
    return out


def _layer(layer, key, index, width, vertex_of_corner, triangles):
    """``(m,3,width)`` per triangle corner of a geometry's layer (UVs, normals), or ``None``."""
    if layer is None or layer.child(key) is None:
        return None
    values = np.asarray(layer.value(key), dtype=np.float64).reshape(-1, width)
    corner = _per_corner(layer, values, index, vertex_of_corner)
    return None if corner is None else corner[triangles]


class _Record(NamedTuple):
    """One FBX node record: its name, properties and child records."""

    name: bytes
    props: list
    children: list

    def child(self, name):
        """The first child record called ``name``, or ``None``."""
        return next((c for c in self.children if c.name == name), None)

    def value(self, name):
        """The first property of the child record ``name``, or ``None``."""
        c = self.child(name)
        return c.props[0] if c is not None and c.props else None


def _graph(path):
    """``(objects, up, down)`` of a binary FBX: ``{id: _Record}`` and the object-object
    connections child -> parents and parent -> children."""
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(_MAGIC):
        raise ValueError("not a binary FBX (ASCII FBX is not read): save it as binary FBX, or export glTF")
    version = struct.unpack_from("<I", data, 23)[0]
    top = {r.name: r for r in _records(data, 27, len(data), version, {b"Objects", b"Connections"})}
    objects = {r.props[0]: r for r in top[b"Objects"].children} if b"Objects" in top else {}
    up, down = {}, {}
    for c in top[b"Connections"].children if b"Connections" in top else []:
        if c.props[0] == b"OO":
            up.setdefault(c.props[1], []).append(c.props[2])
            down.setdefault(c.props[2], []).append(c.props[1])
    return objects, up, down


def _name(raw):
    """An object's name from FBX's ``name\\x00\\x01Class`` string."""
    return raw.split(b"\x00\x01")[0].decode("utf-8", "replace")


def _records(data, at, end, version, only=None):
    """The :class:`_Record` list of ``data[at:end]``; with ``only`` (a set of names) only those
    records' children are parsed (and everything below them)."""
    wide = version >= 7500
    head = struct.Struct("<QQQB" if wide else "<IIIB")
    out = []
    while at + head.size <= end:
        stop, count, length, name_length = head.unpack_from(data, at)
        if stop == 0:
            break
        if not at < stop <= end:  # a record must end after it starts, inside its parent
            raise ValueError(f"corrupt FBX record at byte {at}")
        name = data[at + head.size: at + head.size + name_length]
        at = at + head.size + name_length
        props, children_at = _properties(data, at, count), at + length
        wanted = only is None or name in only
        children = _records(data, children_at, stop, version) if wanted and children_at < stop else []
        out.append(_Record(name, props, children))
        at = stop
    return out


def _properties(data, at, count):
    """The ``count`` properties at ``data[at:]``: numbers, bytes strings and numpy arrays."""
    props = []
    for _ in range(count):
        code = data[at:at + 1]
        at += 1
        if code in _SCALARS:
            dtype = np.dtype(_SCALARS[code])
            props.append(np.frombuffer(data, dtype, 1, at)[0].item())
            at += dtype.itemsize
        elif code in _ARRAYS:
            n, encoding, size = struct.unpack_from("<III", data, at)
            raw = data[at + 12: at + 12 + size]
            props.append(np.frombuffer(zlib.decompress(raw) if encoding == 1 else raw, _ARRAYS[code], n))
            at += 12 + size
        else:  # S (string) or R (raw bytes)
            size = struct.unpack_from("<I", data, at)[0]
            props.append(data[at + 4: at + 4 + size])
            at += 4 + size
    return props
