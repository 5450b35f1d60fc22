"""FBX reading: geometry and skin clusters from the binary records, node matrices from ufbx.

ufbx (``pyufbx``) evaluates the node transforms (pivots, pre-rotations) into world matrices.
Its Python binding (0.0.7) hands out a mesh's double-precision arrays typed as float32 and
gives a skin cluster only its name, so the rest is read here from the binary FBX
records: each ``Deformer`` of class ``Cluster`` holds ``Indexes`` (control points),
``Weights`` and ``Transform``, the map from the geometry into the bone's space at bind time
(glTF's inverse bind matrix), connected bone -> cluster -> skin -> geometry. The mesh is then
placed as glTF places one (:mod:`engine.core.gltfread`): ``pose="node"`` skins it by the
bones' node world matrices, ``pose="bind"`` keeps the bind shape, placed by the root joint's
node matrix; an unskinned mesh takes its model's world matrix.

Units and axes stay as the file declares them (no conversion is asked of ufbx): Mixamo's Y Bot
reads in centimetres, y up (``scene.settings.unit_meters`` 0.01, ``axes.up`` +Y). Polygons are
triangulated as fans; UVs and normals are not read; an ASCII FBX is a parse error that says
to save it as binary or export glTF.
"""

import struct
import zlib

import numpy as np
import scipy.sparse as sp

from engine.core.skin import Skin, root_joint, skinned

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
        ``(name, V (k,3), F (m,3), None, None)`` per mesh, in the file's units and axes.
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
        parent = {n.name: (n.parent.name if n.parent is not None and not n.parent.is_root else None)
                  for n in scene.nodes}
    finally:
        scene.close()
    names, columns, binds = [], {}, []
    parts, rows, offset = [], [], 0
    for model, V, F, bones in geometries:
        if bones:
            ibm = np.stack([b[3] for b in bones])
            J = np.stack([world[b[0]] for b in bones])
            inside = {b[0]: k for k, b in enumerate(bones)}
            root = root_joint([inside.get(parent.get(b[0]), -1) for b in bones])
            S = J[root] @ ibm[root]
            W = _weights([b[1:3] for b in bones], len(V), root)
            V = skinned(V, W, J @ ibm if pose == "node" else np.broadcast_to(S, ibm.shape))[0]
            for (bone, *_), bind in zip(bones, S @ np.linalg.inv(ibm)):
                if bone not in columns:  # a bone of several meshes: its first mesh's bind matrix
                    columns[bone] = len(names)
                    names.append(bone)
                    binds.append(bind)
            cols = np.array([columns[b[0]] for b in bones], dtype=np.int64)
            W = W.tocoo()
            rows.append((W.row + offset, cols[W.col], W.data))
        else:
            M = world.get(model, np.eye(4))
            V = V @ M[:3, :3].T + M[:3, 3]
        parts.append((model, V, F, None, None))
        offset += len(V)
    skin = None
    if rows:
        r, c, w = (np.concatenate([part[k] for part in rows]) for k in range(3))
        parents = np.array([columns.get(parent.get(name), -1) for name in names], dtype=np.int64)
        skin = Skin(names, parents, np.stack(binds), np.stack([world[name] for name in names]),
                    sp.csr_matrix((w, (r, c)), shape=(offset, len(names))), pose=pose)
    return parts, skin


def _fans(corners):
    """``(m,3)`` triangles of FBX's ``PolygonVertexIndex`` ``(c,)`` (a polygon's last corner
    stored as ``-id-1``), each polygon a fan from its first corner."""
    last = corners < 0
    ids = np.where(last, ~corners, corners)
    ends = np.flatnonzero(last)
    starts = np.concatenate([[0], ends[:-1] + 1])
    counts = np.maximum(ends - starts - 1, 0)
    first = np.repeat(starts, counts)
    step = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return ids[np.stack([first, first + step + 1, first + step + 2], axis=1)]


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
    """``[(model name, V (n,3), F (m,3), bones)]`` per mesh geometry of a binary FBX, with
    ``bones`` a list of ``(bone name, indexes (c,), weights (c,), Transform (4,4))``."""
    objects, up, down = _graph(path)

    def linked(ids, kind):
        return [objects[i] for i in ids if i in objects and objects[i][0] == kind]

    bones = {}
    for cid, (kind, props, fields) in objects.items():
        if kind == b"Deformer" and props[2] == b"Cluster" and b"Indexes" in fields:
            bone = linked(down.get(cid, []), b"Model")
            geometry = [g for skin in up.get(cid, []) for g in up.get(skin, []) if g in objects]
            if bone and geometry:
                bones.setdefault(geometry[0], []).append(
                    (_name(bone[0][1][1]), fields[b"Indexes"][0].astype(np.int64),
                     fields[b"Weights"][0].astype(np.float64), fields[b"Transform"][0].reshape(4, 4).T))
    out = []
    for gid, (kind, props, fields) in objects.items():
        if kind == b"Geometry" and b"Vertices" in fields and b"PolygonVertexIndex" in fields:
            model = linked(up.get(gid, []), b"Model")
            V = np.asarray(fields[b"Vertices"][0], dtype=np.float64).reshape(-1, 3)
            F = _fans(np.asarray(fields[b"PolygonVertexIndex"][0], dtype=np.int64))
            out.append((_name(model[0][1][1]) if model else _name(props[1]), V, F, bones.get(gid, [])))
    return out


def _graph(path):
    """``(objects, up, down)`` of a binary FBX: ``{id: (kind, properties, {field: values})}`` and
    the object-object connections child -> parents and parent -> children."""
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(_MAGIC):
        raise ValueError("not a binary FBX (ASCII FBX is not read): save it as binary FBX, or export glTF")
    version = struct.unpack_from("<I", data, 23)[0]
    top = {name: children for name, _, children in _records(data, 27, len(data), version,
                                                            {b"Objects", b"Connections"})}
    objects = {props[0]: (name, props, {n: v for n, v, _ in children})
               for name, props, children in top.get(b"Objects", [])}
    up, down = {}, {}
    for _, props, _ in top.get(b"Connections", []):
        if props[0] == b"OO":
            up.setdefault(props[1], []).append(props[2])
            down.setdefault(props[2], []).append(props[1])
    return objects, up, down


def _name(raw):
    """An object's name from FBX's ``name\\x00\\x01Class`` string."""
    return raw.split(b"\x00\x01")[0].decode("utf-8", "replace")


def _records(data, at, end, version, only=None):
    """``[(name, properties, children)]`` of the node records in ``data[at:end]``; with ``only``
    (a set of names) only those records' children are parsed (and everything below them)."""
    wide = version >= 7500
    head = struct.Struct("<QQQB" if wide else "<IIIB")
    out = []
    while at + head.size <= end:
        stop, count, length, name_length = head.unpack_from(data, at)
        if stop == 0:
            break
        name = data[at + head.size: at + head.size + name_length]
        at = at + head.size + name_length
        props, children_at = _properties(data, at, count), at + length
        wanted = only is None or name in only
        children = _records(data, children_at, stop, version) if wanted and children_at < stop else []
        out.append((name, props, children))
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
