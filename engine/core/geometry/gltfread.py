"""glTF 2.0 and VRM reading: primitives placed as the spec places them, with their skins.

glTF places a skinned primitive by its joints, never by its own node:
``v_world = sum_j w_j (J_j IBM_j) v`` with ``J_j`` the joint node's world matrix and ``IBM_j``
its inverse bind matrix. That is the *node pose* (``pose="node"``, what viewers show). The
*bind pose* (``pose="bind"``) skins with every joint at its bind matrix ``B_j = IBM_j^-1``,
which leaves the file's positions ``v`` as they are (``J_j IBM_j = I``), and then places them
where the node pose puts the skeleton's root joint (the root with the most joints below it):
``S = J_root IBM_root``; a node pose that is a frame of an animation (most ``J_j IBM_j`` differ
from ``S``: Blender writes the current frame into the bones) places it by the skinned node
instead, when that is of the root's scale and leans less than 45 degrees from it, else where
the file's positions are, when they are; a root that lies (a frame of a crawl) gives way to the
first of the two that is of its scale and stands the skeleton up on +Y
(:func:`engine.core.geometry.skin.root_placement`).
A least-squares fit of the bind joints onto the node-pose joints fails on real files: Blender
and FBX exports often keep the vertices in metres while the inverse bind matrices carry the
armature's 100x scale (RobotExpressive's bind joints span 6 cm, its node joints 3 m). When a
file's node pose is its bind pose every ``J_j IBM_j`` is ``S`` and both poses give the same
mesh. Unskinned primitives keep their node transforms; in the bind pose one below a joint
moves with that joint to its bind matrix (a robot's rigid forearm stays on its skinned hand),
and in the skin its vertices weigh 1 on that joint, as engines carry a mesh parented to a bone
(RobotExpressive's upper arms and thighs are such meshes: unweighted, the rig left 34 of an
upper arm's 42 vertices free, and a retarget stretched them by 90 %).
Morph targets take their default weights (the node's, else the mesh's), as viewers show a file
before it plays; sparse accessors are applied;
Draco-compressed primitives (``KHR_draco_mesh_compression``) are decoded with DracoPy, and
meshopt-compressed buffer views (``EXT_meshopt_compression``, gltf-transform's default) with
meshoptimizer (the optional ``meshopt`` extra: it builds from source).

A ``.vrm`` is a glb whose ``VRMC_vrm`` (1.0) or ``VRM`` (0.x) extension maps humanoid bones
to nodes; the map lands in :attr:`engine.core.geometry.skin.Skin.humanoid`.

The JSON is read as plain dicts: pygltflib's dataclass decoding takes seconds on a file with
animations (4 s for ``Knight.glb``, 73 primitives and 42 animated joints, against 0.1 s here).
"""

import base64
import json
import struct
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from engine.core.geometry.skin import Skin, placed, root_placement, skinned, unit_normals
from engine.errors import MeshError

#: Draco-compressed primitives, decoded with DracoPy.
_DRACO = "KHR_draco_mesh_compression"
#: Meshopt-compressed buffer views, decoded with meshoptimizer.
_MESHOPT = "EXT_meshopt_compression"
#: The byte strides ``EXT_meshopt_compression`` allows per (mode, filter); any other pair is invalid.
_MESHOPT_STRIDES = {("ATTRIBUTES", "NONE"): range(4, 257, 4), ("ATTRIBUTES", "EXPONENTIAL"): range(4, 257, 4),
                    ("ATTRIBUTES", "OCTAHEDRAL"): (4, 8), ("ATTRIBUTES", "QUATERNION"): (8,),
                    ("TRIANGLES", "NONE"): (2, 4), ("INDICES", "NONE"): (2, 4)}
#: The glb chunk types (JSON, binary buffer).
_CHUNK_TYPES = (b"JSON", b"BIN\0")
_DTYPES = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
#: Primitive modes read: triangles, triangle strip, triangle fan.
_TRIANGLE_MODES = (4, 5, 6)


def read(path, pose="bind"):
    """The triangles of a ``.glb``, ``.gltf`` or ``.vrm`` file, placed in ``pose``.

    Parameters
    ----------
    path : str or os.PathLike
    pose : {"bind", "node"}
        Where skinned primitives go (see the module docstring).

    Returns
    -------
    parts : list of tuple
        ``(name, V (k,3), F (m,3), uv (m,3,2) or None, normals (m,3,3) or None)`` per primitive,
        in node order, in the file's units (metres by the spec) and axes (y up).
    skin : Skin or None
        Over the parts' vertices concatenated in order, the joints of every skin merged by node.

    Raises
    ------
    MeshError
        ``mesh_format_unsupported`` for compressed geometry whose decoder is not installed,
        ``mesh_parse_error`` for compressed data that does not decode.
    """
    doc = Document(Path(path))
    gltf = doc.gltf
    world = doc.world_matrices()
    joints = UnionJoints(doc, world)
    parts, rows = [], []
    offset = 0
    for node_id in world:
        node = gltf["nodes"][node_id]
        # a mesh node scaled to nothing shows nothing (animated visibility, as rigless's own
        # chunked morph exports switch their chunks): viewers draw it nowhere, and so do we
        if "mesh" not in node or ("skin" not in node and not np.linalg.det(world[node_id][:3, :3])):
            continue
        mesh = gltf["meshes"][node["mesh"]]
        for k, prim in enumerate(mesh["primitives"]):
            if prim.get("mode", 4) not in _TRIANGLE_MODES:
                continue
            name = node.get("name") or mesh.get("name") or f"node{node_id}"
            if len(mesh["primitives"]) > 1:
                name = f"{name}/{k}"
            V, F, uv, N, skin_rows = doc.primitive(prim, node, joints.placement(node_id, pose), joints, pose)
            parts.append((name, V, F, uv, N))
            carrier = joints.carrier(node_id)
            if skin_rows is None and carrier is not None:    # rides rigidly with its joint
                skin_rows = (np.arange(len(V)), np.full(len(V), carrier), np.ones(len(V)))
            if skin_rows is not None:
                rows.append((skin_rows[0] + offset, skin_rows[1], skin_rows[2]))
            offset += len(V)
    skin = joints.skin(rows, offset, humanoid_bones(gltf), pose) if rows else None
    return parts, skin


def _check_glb_length(data):
    """Raise ``ValueError`` unless the glb ``data`` is as long as its header says."""
    if len(data) < 12:
        raise ValueError(f"the file is cut short: {len(data)} bytes, under a glb header's 12")
    if b"\xef\xbf\xbd" in data[:24]:
        raise ValueError("its header holds text replacement characters: a binary file saved or sent "
                         "as text (git without LFS, a text editor); fetch the original bytes")
    stated = struct.unpack_from("<I", data, 8)[0]
    if stated > len(data):
        raise ValueError(f"the file is cut short: its header says {stated} bytes and it holds {len(data)} "
                         "(download or export it again)")


class Document:
    """The JSON, buffers, accessors, node matrices and primitives of a ``.gltf`` or glb file."""

    def __init__(self, path):
        self.path, self._buffers, self._blob, self._decoded = path, {}, None, {}
        data = path.read_bytes()
        if not data.strip():
            raise ValueError("the file is empty")
        if data[:4] == b"glTF":  # glb: a 12-byte header, then (length, type, bytes) chunks
            _check_glb_length(data)
            chunks, at = {}, 12
            while at + 8 <= len(data):
                length, kind = struct.unpack_from("<I4s", data, at)
                chunks.setdefault(kind, data[at + 8: at + 8 + length])
                at += 8 + length
                # chunks are padded to 4 bytes; some writers leave the padding out (as
                # three.js reads them, step by the stated length where no chunk starts after it)
                if data[at + (-length % 4) + 4: at + (-length % 4) + 8] in _CHUNK_TYPES \
                        or data[at + 4: at + 8] not in _CHUNK_TYPES:
                    at += -length % 4
            if b"JSON" not in chunks:
                raise ValueError("it holds no JSON chunk: the file is damaged")
            data, self._blob = chunks[b"JSON"], chunks.get(b"BIN\0")
        try:
            self.gltf = json.loads(data)
        except json.JSONDecodeError as err:   # an RTF, HTML or other text saved under a glTF name
            raise ValueError(f"the file is not glTF JSON ({err}): it starts with {bytes(data.lstrip()[:12])!r} "
                             "(saved by a word processor or a web page? export the .gltf or .glb again)") from None
        if not isinstance(self.gltf, dict):
            raise ValueError("the glTF JSON is not an object")
        for key in ("nodes", "meshes", "skins", "accessors", "bufferViews", "buffers", "scenes"):
            self.gltf.setdefault(key, [])
        _check_tree(self.gltf["nodes"])

    def buffer(self, i):
        if i not in self._buffers:
            uri = self.gltf["buffers"][i].get("uri")
            if uri is None:
                data = self._blob
                if data is None:   # numpy would read uninitialised memory for a missing buffer
                    raise ValueError(f"buffer {i} has no uri and the file no binary chunk")
            elif uri.startswith("data:"):
                data = base64.b64decode(uri.split(",", 1)[1])
            else:
                data = (self.path.parent / uri).read_bytes()
            self._buffers[i] = data
        return self._buffers[i]

    def accessor(self, i, decoded=None):
        """Accessor ``i`` as ``(count, width) float64``, or int64 for unnormalised integers;
        ``decoded`` its values as a Draco primitive's decoder gave them (the accessor then
        only types them)."""
        acc = self.gltf["accessors"][i]
        dtype, width, count = np.dtype(_DTYPES[acc["componentType"]]), _WIDTHS[acc["type"]], acc["count"]
        if decoded is not None:
            out = np.asarray(decoded).reshape(-1, width).astype(dtype)
        elif "bufferView" in acc:
            out = self._view(acc["bufferView"], acc.get("byteOffset", 0), count, dtype, width).copy()
        else:
            out = np.zeros((count, width), dtype=dtype)
        if acc.get("sparse", {}).get("count"):
            s, ids = acc["sparse"], acc["sparse"]["indices"]
            ids = self._view(ids["bufferView"], ids.get("byteOffset", 0), s["count"],
                             np.dtype(_DTYPES[ids["componentType"]]), 1)[:, 0]
            values = s["values"]
            out[ids.astype(np.int64)] = self._view(values["bufferView"], values.get("byteOffset", 0), s["count"],
                                                   dtype, width)
        if dtype.kind == "f":
            return out.astype(np.float64)
        if acc.get("normalized"):
            return np.maximum(out / float(np.iinfo(dtype).max), -1.0)
        return out.astype(np.int64)

    def _view(self, view_id, offset, count, dtype, width):
        view = self.gltf["bufferViews"][view_id]
        stride = view.get("byteStride") or dtype.itemsize * width
        data, start = self._view_bytes(view_id)
        return np.ndarray((count, width), dtype=dtype, buffer=data, offset=start + offset,
                          strides=(stride, dtype.itemsize))

    def _view_bytes(self, view_id):
        """``(bytes, offset)`` where buffer view ``view_id`` starts: in its buffer, or in its
        meshopt-decoded bytes (decoded once)."""
        view = self.gltf["bufferViews"][view_id]
        ext = view.get("extensions", {}).get(_MESHOPT)
        if ext is None:
            return self.buffer(view["buffer"]), view.get("byteOffset", 0)
        if view_id not in self._decoded:
            start = ext.get("byteOffset", 0)
            self._decoded[view_id] = _meshopt_decoded(self.buffer(ext["buffer"])[start:start + ext["byteLength"]],
                                                      ext, self.path.name, view.get("byteLength"))
        return self._decoded[view_id], 0

    def parents(self):
        """``{node id: parent node id}`` of every node that has a parent."""
        return {c: i for i, node in enumerate(self.gltf["nodes"]) for c in node.get("children", [])}

    def node_name(self, i):
        """Node ``i``'s name, ``node{i}`` when it has none."""
        return self.gltf["nodes"][i].get("name") or f"node{i}"

    def world_matrices(self):
        """``{node id: (4,4) world matrix}`` of the default scene's nodes, parents first."""
        nodes = self.gltf["nodes"]
        if self.gltf["scenes"]:
            roots = self.gltf["scenes"][self.gltf.get("scene", 0)].get("nodes", [])
        else:
            children = {c for n in nodes for c in n.get("children", [])}
            roots = [i for i in range(len(nodes)) if i not in children]
        world, stack = {}, [(i, np.eye(4)) for i in reversed(roots)]
        while stack:
            i, parent = stack.pop()
            world[i] = parent @ local_matrix(nodes[i])
            stack.extend((c, world[i]) for c in reversed(nodes[i].get("children", [])))
        return world

    def primitive(self, prim, node, matrix, joints, pose):
        """``(V, F, uv, normals, skin_rows)`` of one primitive; ``skin_rows`` is ``(rows, cols, weights)``
        of its vertices over the union joints, or ``None``."""
        attrs = prim["attributes"]
        decoded = self._draco(prim)

        def values(name):
            return self.accessor(prim["indices"] if name == "indices" else attrs[name], decoded.get(name))

        V = values("POSITION")
        N = None if "NORMAL" not in attrs else values("NORMAL")
        V, N = self._morphed(prim, node, V, N)
        if decoded:        # a Draco primitive's triangles are its decoder's, indices accessor or not
            F = decoded["indices"].reshape(-1, 3)
        else:
            F = _triangles(values("indices")[:, 0] if "indices" in prim else np.arange(len(V)), prim.get("mode", 4))
        uv = None if "TEXCOORD_0" not in attrs else values("TEXCOORD_0")[F] * (1.0, -1.0) + (0.0, 1.0)
        skin_rows = None
        if "skin" in node and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
            sets = [k for k in ("0", "1") if f"JOINTS_{k}" in attrs and f"WEIGHTS_{k}" in attrs]
            J = np.concatenate([values(f"JOINTS_{k}") for k in sets], axis=1)
            W = _normalised(np.concatenate([values(f"WEIGHTS_{k}") for k in sets], axis=1))
            matrices, columns = joints.of_skin(node["skin"], pose)
            n, c = W.shape
            rows = np.repeat(np.arange(n), c)
            V, N = skinned(V, sp.csr_matrix((W.ravel(), (rows, J.ravel())), shape=(n, len(columns))), matrices, N)
            skin_rows = (rows, columns[J].ravel(), W.ravel())
        else:
            V, N = placed(V, matrix, N)
        if N is not None:
            N = unit_normals(N)[F]
        return V, F, uv, N, skin_rows

    def _morphed(self, prim, node, V, N):
        """Positions ``V (k,3)`` and normals ``N (k,3)`` (or None) of a primitive with its morph
        targets at their default weights (the node's ``weights``, else its mesh's), as viewers
        show it before any animation: ``V + sum_i w_i dV_i``."""
        targets = prim.get("targets") or []
        weights = node.get("weights", self.gltf["meshes"][node["mesh"]].get("weights")) or []
        for target, w in zip(targets, weights):
            if w:
                if "POSITION" in target:
                    V = V + float(w) * self.accessor(target["POSITION"])
                if N is not None and "NORMAL" in target:
                    N = N + float(w) * self.accessor(target["NORMAL"])
        return V, N

    def _draco(self, prim):
        """``{attribute name or "indices": values}`` of a Draco-compressed primitive (the
        ``KHR_draco_mesh_compression`` extension: one buffer view holds the compressed mesh,
        each attribute its unique id), ``{}`` for a plain one."""
        ext = prim.get("extensions", {}).get(_DRACO)
        if ext is None:
            return {}
        try:
            import DracoPy  # I/O stays at the edge
        except ImportError:
            raise MeshError(f"'{self.path.name}' holds Draco-compressed geometry and DracoPy is not installed: "
                            "pip install DracoPy", code="mesh_format_unsupported") from None
        view = self.gltf["bufferViews"][ext["bufferView"]]
        start = view.get("byteOffset", 0)
        try:
            mesh = DracoPy.decode(bytes(self.buffer(view["buffer"])[start:start + view["byteLength"]]))
        except Exception as err:   # DracoPy raises its own failures, not ValueError
            raise MeshError(f"'{self.path.name}': a Draco-compressed primitive does not decode ({err})",
                            code="mesh_parse_error") from None
        out = {"indices": np.asarray(mesh.faces, dtype=np.int64).ravel()}
        count = len(np.asarray(mesh.points))
        for name, unique_id in ext.get("attributes", {}).items():
            attribute = mesh.get_attribute_by_unique_id(unique_id)
            data = None if attribute is None else np.asarray(attribute["data"])
            if data is None or len(data) != count:
                raise MeshError(f"'{self.path.name}': a Draco-compressed primitive has no attribute {unique_id} "
                                f"for its {name} (or not one per point)", code="mesh_parse_error")
            out[name] = data
        if len(out["indices"]) % 3 or (len(out["indices"]) and out["indices"].max() >= count):
            raise MeshError(f"'{self.path.name}': a Draco-compressed primitive's triangles name missing points",
                            code="mesh_parse_error")
        return out


def _meshopt_problem(count, stride, mode, filter_name, view_length):
    """What breaks the ``EXT_meshopt_compression`` rules for one buffer view, or ``None``."""
    strides = _MESHOPT_STRIDES.get((mode, filter_name))
    if strides is None:
        return f"mode {mode!r} with filter {filter_name!r}"
    if stride not in strides:
        return f"byteStride {stride} for {mode} with filter {filter_name}"
    if count < 0 or (mode == "TRIANGLES" and count % 3):
        return f"count {count} for {mode}"
    if view_length != count * stride:
        return f"the view's byteLength {view_length} is not count x byteStride ({count} x {stride})"
    return None


def _meshopt_decoded(data, ext, file_name, view_length):
    """The bytes of a buffer view compressed as ``EXT_meshopt_compression`` describes it
    (``ext``: ``count`` elements of ``byteStride`` bytes, ``mode`` ``ATTRIBUTES``, ``TRIANGLES``
    or ``INDICES``, ``filter`` ``NONE``, ``OCTAHEDRAL``, ``QUATERNION`` or ``EXPONENTIAL``;
    ``view_length`` the view's own ``byteLength``), checked against the extension's rules."""
    try:
        import meshoptimizer  # I/O stays at the edge
    except ImportError:
        raise MeshError(f"'{file_name}' holds meshopt-compressed geometry and meshoptimizer is not installed: "
                        "pip install 'rigless[meshopt]' (it builds with a C++ compiler), or export it again "
                        "without compression (gltf-transform copy)", code="mesh_format_unsupported") from None
    count, stride, mode = int(ext["count"]), int(ext["byteStride"]), ext.get("mode", "ATTRIBUTES")
    filter_name = ext.get("filter", "NONE")
    problem = _meshopt_problem(count, stride, mode, filter_name, view_length)
    if problem:   # the decoders trust these (a wrong stride writes past their output)
        raise MeshError(f"'{file_name}': a meshopt-compressed buffer view is malformed ({problem})",
                        code="mesh_parse_error")
    try:
        if mode == "ATTRIBUTES":
            out = meshoptimizer.decode_vertex_buffer(count, stride, bytes(data)).view(np.uint8).reshape(-1)
            unfilter = {"NONE": None, "OCTAHEDRAL": meshoptimizer.decode_filter_oct, "QUATERNION":
                        meshoptimizer.decode_filter_quat, "EXPONENTIAL": meshoptimizer.decode_filter_exp}[filter_name]
            return (out if unfilter is None else unfilter(out, count, stride)).tobytes()
        decode = {"TRIANGLES": meshoptimizer.decode_index_buffer, "INDICES": meshoptimizer.decode_index_sequence}[mode]
        # decoded as 4-byte indices whatever their width (the encoding does not depend on it;
        # the bindings size their output for 4), then written at the view's width
        return decode(count, 4, bytes(data)).astype(f"<u{stride}").tobytes()
    except (KeyError, ValueError, RuntimeError, TypeError) as err:
        raise MeshError(f"'{file_name}': a meshopt-compressed buffer view does not decode ({err})",
                        code="mesh_parse_error") from None


class UnionJoints:
    """The joints of every skin of a file, merged by node index, and each skin's placement."""

    def __init__(self, doc, world):
        self.doc, self.world = doc, world
        self.nodes = []  # union joint -> node id
        self._column = {}  # node id -> union joint
        self._bind = []  # union joint -> placed bind matrix (4,4), from the first skin naming it
        self._parent = doc.parents()
        self._skins = [self._read_skin(k, skin) for k, skin in enumerate(doc.gltf["skins"])]

    def _read_skin(self, index, skin):
        """``(node-pose matrices (k,4,4), bind-pose matrices (k,4,4), union columns (k,))`` of a skin."""
        ids = skin["joints"]
        IBM = (self.doc.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
               if "inverseBindMatrices" in skin else np.eye(4)[None].repeat(len(ids), 0))
        node = np.stack([self.world.get(j, np.eye(4)) for j in ids])
        inside = {j: k for k, j in enumerate(ids)}
        node, bind, binds = root_placement(node, IBM, [inside.get(self._parent.get(j), -1) for j in ids],
                                           self._skinned_node_place(index))
        columns = np.array([self._add(j, b) for j, b in zip(ids, binds)], dtype=np.int64)
        return node, bind, columns

    def _skinned_node_place(self, index):
        """The world matrix ``(4,4)`` of the mesh nodes using skin ``index``, or None if none does
        or they are placed apart (one skin over two meshes at two places)."""
        users = [self.world[i] for i, node in enumerate(self.doc.gltf["nodes"])
                 if node.get("skin") == index and "mesh" in node and i in self.world]
        if not users or any(np.abs(M - users[0]).max() > 1e-6 * np.abs(users[0]).max() for M in users):
            return None
        return users[0]

    def of_skin(self, skin_id, pose):
        """``(matrices (k,4,4), columns (k,))``: the skinning matrix of each joint of skin
        ``skin_id`` in ``pose`` and the joint's union index."""
        node, bind, columns = self._skins[skin_id]
        return (node if pose == "node" else bind), columns

    def placement(self, node_id, pose):
        """The (4,4) matrix of an unskinned node in ``pose``: its world matrix, moved in the bind
        pose with its nearest joint ancestor (a robot's rigid forearm follows its bone)."""
        joint = self._carrying_node(node_id)
        if pose == "node" or joint is None:
            return self.world[node_id]
        return self._bind[self._column[joint]] @ np.linalg.solve(self.world[joint], self.world[node_id])

    def carrier(self, node_id):
        """The union joint of node ``node_id``'s nearest joint ancestor (itself included), or ``None``."""
        joint = self._carrying_node(node_id)
        return None if joint is None else self._column[joint]

    def _carrying_node(self, node_id):
        joint = node_id
        while joint is not None and joint not in self._column:
            joint = self._parent.get(joint)
        return joint

    def bind_world(self, node_id):
        """The (4,4) world matrix of node ``node_id`` in the bind pose: a joint's placed bind
        matrix, any other node's :meth:`placement`."""
        if node_id in self._column:
            return self._bind[self._column[node_id]]
        return self.placement(node_id, "bind")

    def _add(self, node_id, bind):
        if node_id not in self._column:
            self._column[node_id] = len(self.nodes)
            self.nodes.append(node_id)
            self._bind.append(bind)
        return self._column[node_id]

    def skin(self, rows, n, humanoid, pose):
        """The merged :class:`Skin` over ``n`` vertices from each skinned part's ``(rows, cols, weights)``."""
        r, c, w = (np.concatenate([part[k] for part in rows]) for k in range(3))
        weights = sp.csr_matrix((w, (r, c)), shape=(n, len(self.nodes)))
        weights.eliminate_zeros()
        parents = np.array([self._column.get(self._parent.get(j), -1) for j in self.nodes], dtype=np.int64)
        names = [self.doc.node_name(j) for j in self.nodes]
        by_node = dict(zip(self.nodes, names))
        return Skin(names, parents, np.stack(self._bind), np.stack([self.world.get(j, np.eye(4)) for j in self.nodes]),
                    weights, {bone: by_node[node] for bone, node in humanoid.items() if node in by_node}, pose)


def _check_tree(nodes):
    """Raise ``ValueError`` unless the nodes' ``children`` form a forest (the spec's rule: one
    parent at most, no cycles), so walking up or down the hierarchy always ends."""
    children = [c for node in nodes for c in node.get("children", [])]
    if len(children) != len(set(children)) or any(not 0 <= c < len(nodes) for c in children):
        raise ValueError("a node is the child of two nodes, or a child index is out of range")
    has_parent = set(children)
    reached, stack = 0, [i for i in range(len(nodes)) if i not in has_parent]
    while stack:
        reached += 1
        stack.extend(nodes[stack.pop()].get("children", []))
    if reached != len(nodes):
        raise ValueError("the node hierarchy has a cycle")


def local_matrix(node):
    """A node's (4,4) local matrix from ``matrix`` (column-major) or translation/rotation/scale."""
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T
    M = np.eye(4)
    if "rotation" in node:
        x, y, z, w = node["rotation"]
        M[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    if "scale" in node:
        M[:3, :3] = M[:3, :3] * np.asarray(node["scale"], dtype=np.float64)
    if "translation" in node:
        M[:3, 3] = node["translation"]
    return M


def _triangles(ids, mode):
    """``(m,3) int64`` triangles of an index list in glTF primitive ``mode`` (4, 5 or 6)."""
    ids = np.asarray(ids, dtype=np.int64)
    if mode == 4:
        return ids[: len(ids) // 3 * 3].reshape(-1, 3)
    k = np.arange(len(ids) - 2)
    if mode == 5:  # strip: every other triangle flips to keep the winding
        odd = k % 2 == 1
        return np.stack([ids[k], np.where(odd, ids[k + 2], ids[k + 1]), np.where(odd, ids[k + 1], ids[k + 2])], axis=1)
    return np.stack([np.full(len(k), ids[0]), ids[k + 1], ids[k + 2]], axis=1)


def _normalised(W):
    """Weights ``(n,c)`` with rows scaled to sum 1; an all-zero row goes wholly to its first joint
    (what three.js's loader does)."""
    W = np.clip(W, 0.0, None)
    total = W.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0
    W[empty, 0], total[empty] = 1.0, 1.0
    return W / total


def humanoid_bones(gltf):
    """VRM humanoid bone -> node id, from ``VRMC_vrm`` (1.0) or ``VRM`` (0.x); ``{}`` otherwise."""
    ext = gltf.get("extensions", {})
    if "VRMC_vrm" in ext:
        bones = ext["VRMC_vrm"].get("humanoid", {}).get("humanBones", {})
        return {bone: spec["node"] for bone, spec in bones.items() if isinstance(spec, dict) and "node" in spec}
    if "VRM" in ext:
        bones = ext["VRM"].get("humanoid", {}).get("humanBones", [])
        return {spec["bone"]: spec["node"] for spec in bones if isinstance(spec, dict) and "bone" in spec
                and "node" in spec}
    return {}

