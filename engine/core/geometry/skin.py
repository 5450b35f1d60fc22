"""A file's skin: the joints a character was skinned to and each vertex's weights.

Skinned glTF/VRM (and FBX) characters carry a skeleton: named joints in a hierarchy, each
with a world matrix at bind time (the pose the mesh was skinned in, a T or A pose) and in
the file's node pose, and per-vertex weights over those joints. rigless never deforms by
the skin; it reads it to place the mesh as viewers do and to rig a humanoid by the
artist's own joints (:mod:`engine.core.rigging.skinrig`).
"""

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp


@dataclass
class Skin:
    """Joints and weights of one skinned mesh, in the mesh's own units and axes.

    Attributes
    ----------
    joint_names : list of str
        ``(k,)`` names as the file gives them (``mixamorig:LeftUpLeg``, ``LeftArm``, ...).
    parents : (k,) int64 array
        Index of each joint's parent joint, ``-1`` for a root (a joint whose parent node is
        not a joint of the skin).
    bind : (k,4,4) float64 array
        Joint world matrices in the bind pose, in the space of
        :attr:`engine.core.geometry.mesh.Mesh.vertices` (placed where the node pose puts the skeleton).
    node : (k,4,4) float64 array
        Joint world matrices in the file's node pose, same space.
    weights : scipy.sparse.csr_matrix
        ``(n,k)`` non-negative weights per vertex of the mesh, rows summing to 1 (a row is
        empty for a vertex of an unskinned part).
    humanoid : dict of str to str
        VRM humanoid bone name (``hips``, ``leftUpperLeg``, ...) -> joint name, when the file
        declares one (``VRMC_vrm`` or ``VRM``); empty otherwise.
    pose : {"bind", "node"}
        Which of the two the mesh's vertices are in (how the file was loaded).
    """

    joint_names: list
    parents: np.ndarray
    bind: np.ndarray
    node: np.ndarray
    weights: sp.csr_matrix
    humanoid: dict = field(default_factory=dict)
    pose: str = "bind"

    @property
    def rest(self):
        """``(k,4,4)`` joint world matrices in the pose the mesh's vertices are in."""
        return self.bind if self.pose == "bind" else self.node

    @property
    def joints(self):
        """``(k,3)`` joint positions in the bind pose, mesh units."""
        return self.bind[:, :3, 3]

    def index(self, name):
        """The joint index of ``name`` (exact), or ``None``."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            return None

    def dominant(self):
        """``(n,)`` int64: each vertex's joint of largest weight, ``-1`` where it has none."""
        W = self.weights.tocsr(copy=True)
        W.sum_duplicates()
        counts = np.diff(W.indptr)
        # each row's entries by value, largest first (ties: lowest joint), the rows in order:
        # a row's first is then at its own start (scipy's argmax loops over the rows in Python,
        # 0.18 s for the Y Bot's 28k vertices)
        order = np.lexsort((W.indices, -W.data, np.repeat(np.arange(W.shape[0]), counts)))
        out = np.full(W.shape[0], -1, dtype=np.int64)
        rows = counts > 0
        out[rows] = W.indices[order[W.indptr[:-1][rows]]]
        return out

    def to_dict(self):
        """The skin as plain data and arrays (weights as CSR ``indptr``, ``indices``, ``values``)."""
        W = self.weights.tocsr()
        return {"joint_names": list(self.joint_names), "parents": np.asarray(self.parents), "bind": self.bind,
                "node": self.node, "shape": list(W.shape), "indptr": W.indptr, "indices": W.indices,
                "values": W.data, "humanoid": dict(self.humanoid), "pose": self.pose}

    @classmethod
    def from_dict(cls, data):
        """The skin :meth:`to_dict` described."""
        weights = sp.csr_matrix((np.asarray(data["values"], dtype=np.float64), np.asarray(data["indices"]),
                                 np.asarray(data["indptr"])), shape=tuple(data["shape"]))
        return cls(list(data["joint_names"]), np.asarray(data["parents"], dtype=np.int64),
                   np.asarray(data["bind"], dtype=np.float64).reshape(-1, 4, 4),
                   np.asarray(data["node"], dtype=np.float64).reshape(-1, 4, 4), weights,
                   dict(data.get("humanoid", {})), data.get("pose", "bind"))

    def taken(self, ids):
        """The skin of the vertices ``ids`` ``(n',)`` only (after a mesh drops or reorders vertices)."""
        return Skin(list(self.joint_names), self.parents, self.bind, self.node,
                    self.weights.tocsr()[np.asarray(ids, dtype=np.int64)], dict(self.humanoid), self.pose)


def skinned(V, weights, matrices, normals=None):
    """Linear blend skinning: ``sum_j w_j M_j v`` per vertex.

    Parameters
    ----------
    V : (n,3) float array
        Positions in the space the matrices map from.
    weights : scipy.sparse matrix
        ``(n,k)`` weights, rows summing to 1.
    matrices : (k,4,4) float array
        Each joint's skinning matrix (joint world matrix times its inverse bind matrix).
    normals : (n,3) float array, optional
        Moved as the inverse transpose of each vertex's blended matrix moves them (the
        direction only: not normalised).

    Returns
    -------
    V : (n,3) float64
    normals : (n,3) float64 or None
    """
    A = np.asarray(sp.csr_matrix(weights) @ np.asarray(matrices).reshape(len(matrices), 16)).reshape(-1, 4, 4)
    out = np.einsum("nij,nj->ni", A[:, :3, :3], V) + A[:, :3, 3]
    if normals is None:
        return out, None
    # inverse transpose = cofactor matrix / determinant; the cofactor's columns are the cross
    # products of the matrix's columns, and only the determinant's sign matters for a direction
    a = A[:, :3, :3]
    cof = np.stack([np.cross(a[:, :, 1], a[:, :, 2]), np.cross(a[:, :, 2], a[:, :, 0]),
                    np.cross(a[:, :, 0], a[:, :, 1])], axis=2)
    det = np.einsum("ni,ni->n", a[:, :, 0], cof[:, :, 0])
    return out, np.sign(det)[:, None] * np.einsum("nij,nj->ni", cof, normals)


def placed(V, matrix, normals=None):
    """Positions and normals moved rigidly by one node's matrix (an unskinned part).

    Parameters
    ----------
    V : (n,3) float array
    matrix : (4,4) float array
    normals : (...,3) float array, optional
        Moved by the inverse transpose of the matrix's linear part (not normalised).

    Returns
    -------
    V : (n,3) float64
    normals : float64 like ``normals``, or None
    """
    V = V @ matrix[:3, :3].T + matrix[:3, 3]
    return V, None if normals is None else normals @ np.linalg.inv(matrix[:3, :3])


def unit_normals(N):
    """Normals ``N (...,3)`` scaled to unit length along the last axis; a zero normal stays zero."""
    length = np.linalg.norm(N, axis=-1, keepdims=True)
    return N / np.where(length > 0, length, 1.0)


def root_placement(joints, inverse_binds, parents, node_place=None):
    """How a skin is placed, as the glTF spec places it (by its joints, the root joint where the
    node pose puts it, or the joint with most below it of those whose ``J IBM`` scale as most
    do, :data:`SCALE_AGREEMENT`): ``(node (k,4,4), bind (k,4,4), binds (k,4,4))`` the skinning matrices of
    the node pose and of the bind pose, and each joint's placed bind matrix.

    A node pose that is a frame of an animation (fewer than :data:`BIND_AGREEMENT` of the joints'
    ``J IBM`` equal the root's: Blender writes the current frame into the bones) would place the
    bind pose by the root's animated turn, lean and drop (six Mixamo characters exported from
    Blender stood 5-24 degrees off upright, 5-9 % of their height below the floor); the bind
    pose then goes where ``node_place`` puts it, when given and near (:func:`_near`): the
    skinned node's world matrix, where three.js's ``skeleton.pose()`` and Blender show it; else,
    if they are near, at the file's own positions (a Blender export whose skinned node carries the
    armature's 0.01 and whose vertices are already in metres, upright). Where neither is near
    because the root lies (its joints' mean lies more than :data:`LEAN_DEG` off glTF's +Y above it,
    :func:`_upright`: a Mixamo zombie exported in a frame of its crawl stood its T-pose on its
    back), the first of them of the root's scale that stands the skeleton up places it (a Rigify
    mesh node lying 90 degrees from an upright root still does not).

    Parameters
    ----------
    joints : (k,4,4) float array
        The joints' world matrices in the node pose.
    inverse_binds : (k,4,4) float array
    parents : (k,) int array
        Each joint's parent joint, ``-1`` for a root (:func:`root_joint`).
    node_place : (4,4) float array, optional
        The skinned node's world matrix.
    """
    skinning = joints @ inverse_binds
    scale = np.cbrt(np.abs(np.linalg.det(skinning[:, :3, :3])))
    agrees = np.abs(scale / np.median(scale) - 1.0) < SCALE_AGREEMENT
    root = root_joint(parents)
    if not agrees[root]:    # a helper root whose inverse bind matrix skips the armature's scale
        below = joints_below(parents)
        root = int(np.flatnonzero(agrees)[np.argmax(below[agrees])])
    S = skinning[root]
    binds = np.linalg.inv(inverse_binds)
    if node_place is not None and _posed(skinning, S):
        near = [M for M in (node_place, np.eye(4)) if _near(M, S)]
        standing = np.cos(np.radians(LEAN_DEG))
        if near and not _same(near[0], S):
            S = near[0]
        elif not near and _upright(S, binds, root) < standing:
            up = [M for M in (node_place, np.eye(4)) if _scaled_as(M, S) and _upright(M, binds, root) >= standing]
            S = up[0] if up else S
    return skinning, np.broadcast_to(S, inverse_binds.shape), S @ binds


def _same(A, B):
    """Whether the ``(4,4)`` matrices agree to 1e-5 of ``B``'s largest entry (a file's rounding)."""
    return bool(np.abs(A - B).max() <= 1e-5 * np.abs(B).max())


def _posed(skinning, S):
    """Whether fewer than :data:`BIND_AGREEMENT` of the skinning matrices ``(k,4,4)`` equal ``S``
    (:func:`_same`): a node pose that is not the bind pose."""
    return np.mean([_same(M, S) for M in skinning]) < BIND_AGREEMENT


def _scaled_as(M, S):
    """Whether the placement ``M (4,4)`` scales as ``S (4,4)`` does, within :data:`SCALE_AGREEMENT`."""
    scales = [np.cbrt(abs(np.linalg.det(A[:3, :3]))) for A in (M, S)]
    return abs(scales[0] / scales[1] - 1.0) < SCALE_AGREEMENT


def _upright(M, binds, root):
    """The cosine between glTF's up (+Y) and the mean of the bind-pose joints ``binds (k,4,4)``
    (the inverse bind matrices' inverses), placed by ``M (4,4)``, less the ``root`` joint's (a
    humanoid's spine, arms and head rise above its hips)."""
    P = (M @ binds)[:, :3, 3]
    rise = P.mean(axis=0) - P[root]
    return float(rise[1] / max(np.linalg.norm(rise), 1e-300))


def _near(node_place, S):
    """Whether the placement ``node_place (4,4)`` scales as ``S (4,4)`` does (:func:`_scaled_as`)
    and stands the mesh up within :data:`LEAN_DEG` of it: a root's animated lean, not a node
    carrying another axis convention (a Rigify export's mesh node lies 90 degrees from its
    armature)."""
    if not _scaled_as(node_place, S):
        return False
    ups = [np.linalg.solve(M[:3, :3], [0.0, 1.0, 0.0]) for M in (node_place, S)]   # mesh-space up of each
    cosine = ups[0] @ ups[1] / (np.linalg.norm(ups[0]) * np.linalg.norm(ups[1]))
    return cosine > np.cos(np.radians(LEAN_DEG))


#: A node pose is the bind pose when this share of the joints' skinning matrices equal the root's.
BIND_AGREEMENT = 0.5
#: The most an animated root leans a bind pose placed by it off the skinned node's placement, degrees.
LEAN_DEG = 45.0


#: Joints whose skinning matrices ``J IBM`` scale alike within this share place a skin alike: a
#: pose moves joints rigidly, so one that scales otherwise is a helper (Sketchfab's
#: ``_rootJoint`` over a Mixamo armature: 0.015 against the bones' 1.5, the mesh 100x small).
SCALE_AGREEMENT = 0.01


def joints_below(parents):
    """``(k,)`` how many joints hang below each joint of ``parents (k,)`` (``-1`` for a root)."""
    parents = np.asarray(parents, dtype=np.int64)
    below = np.zeros(len(parents), dtype=np.int64)
    for j in range(len(parents)):  # walk each joint up its chain (k is tens of joints)
        p = parents[j]
        while p >= 0:
            below[p] += 1
            p = parents[p]
    return below


def root_joint(parents):
    """The root joint (parent ``-1``) with the most joints below it: the hips, not an IK pole.

    Parameters
    ----------
    parents : (k,) int array
        Each joint's parent joint, ``-1`` for a root.
    """
    parents = np.asarray(parents, dtype=np.int64)
    roots = np.flatnonzero(parents < 0)
    return int(roots[np.argmax(joints_below(parents)[roots])])
