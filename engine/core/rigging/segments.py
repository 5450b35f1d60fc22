"""Legs built of rigid pieces: a low-poly game character's thigh, shin and shoe as three shells.

Such a leg (Kenney's, KayKit-style) is three boxes that overlap where a joint is; the joints
that proportions place (:mod:`engine.core.rigging.joints`) land inside the boxes, and handles
that are bands along the bones hold a vertex or two of a 16-vertex box, which the walk then
bends in its middle. Here, per side, when exactly three shells make up the leg (each with
most of its vertices in that side's thigh, shin and foot parts and :data:`OWN_SHARE` in them
or the pelvis, together :data:`COVER` of those parts, stacked top to bottom, none longer than
:data:`MAX_SPAN`; rivets and buckles on them, shells under :data:`BOLT` of the leg, not
counted), the knee and the ankle move to the middle of the height the pieces overlap over,
each piece goes whole to its part, and that part's handle is the whole piece, rigid: the walk
turns the pieces about the joints between them, as the game animates them. A skin whose names give no humanoid (Kenney's seven joints,
no knee) still says the same of every piece, legs or not, when it weights each piece wholly
to one joint (:func:`skinned_pieces`): the geometry's rig puts such a piece whole into the part
holding most of it and rides it rigidly in that part's handle, as skinning would move it,
instead of splitting it between two handles and tearing it.
"""

import numpy as np

from engine.core.geometry.shells import group_diagonals
from engine.core.rigging.joints import SIDES

#: A shell is a piece of a leg when most of its vertices lie in the side's leg parts and this
#: share in them or the pelvis (a thigh piece's top may lie nearer the bone between the hips) ...
OWN_SHARE = 0.75
#: ... and the leg's three pieces hold this share of those parts' vertices ...
COVER = 0.7
#: ... not counting shells whose bounding-box diagonal is under this share of the leg parts'
#: (a rivet, a buckle, a bolt on a piece: they ride on it).
BOLT = 0.1
#: No piece spans more than this share of the hip's height: a thigh or a shin spans about half,
#: a trouser leg over a sock and a shoe, stacked as well, nearly all of it.
MAX_SPAN = 0.7
#: A vertex is skinned rigidly when one joint carries at least this share of its weight.
RIGID_WEIGHT = 0.99
#: A shell is skinned uniformly when each joint's weight varies over it by at most this much.
BLEND_SPREAD = 0.02
#: The leg's parts, top to bottom, and the joint between each two.
LEG = ("thigh", "shin", "foot")
BETWEEN = ("knee", "ankle")


def skinned_pieces(skin, shells):
    """``(k,)`` labels of the shells the file skins rigidly, each to one joint (every vertex's
    largest weight :data:`RIGID_WEIGHT` or more, on the same joint): a segmented character's
    boxes, a robot's plates. None of them is the body (half the vertices or more); a mesh
    with no skin has none."""
    if skin is None:
        return np.zeros(0, dtype=np.int64)
    joint = skin.dominant()
    rigid = (joint >= 0) & (np.asarray(skin.weights.max(axis=1).todense()).ravel() >= RIGID_WEIGHT)
    counts = np.bincount(shells)
    joints_per_shell = np.bincount(np.unique(np.stack([shells, joint]), axis=1)[0], minlength=len(counts))
    loose = np.bincount(shells, weights=~rigid, minlength=len(counts)) > 0
    return np.flatnonzero((joints_per_shell == 1) & ~loose & (counts < 0.5 * len(shells)))


def blended_pieces(skin, shells):
    """``(k,)`` labels of the shells the file skins uniformly over two or more joints: every
    vertex has the same weights (within :data:`BLEND_SPREAD`), none of them
    :data:`RIGID_WEIGHT` (those are :func:`skinned_pieces`). Skinning moves such a shell by one
    blended transform, whole: a mech's shoulder ball carried half by the clavicle and half by
    the upper arm. None of them is the body (half the vertices or more)."""
    if skin is None:
        return np.zeros(0, dtype=np.int64)
    W = skin.weights.tocoo()
    count, joints = shells.max() + 1, skin.weights.shape[1]
    sizes = np.bincount(shells, minlength=count)
    key, at = np.unique(shells[W.row] * joints + W.col, return_inverse=True)   # each weight's (shell, joint)
    shell = key // joints
    mean = np.bincount(at, weights=W.data) / sizes[shell]
    lo = np.full(len(key), np.inf)
    hi = np.full(len(key), -np.inf)
    np.minimum.at(lo, at, W.data)
    np.maximum.at(hi, at, W.data)
    listed = np.bincount(at, minlength=len(key))            # a weight missing on a vertex is a 0
    lo = np.where(listed < sizes[shell], 0.0, lo)
    even = np.ones(count, dtype=bool)
    np.logical_and.at(even, shell, (hi - lo <= BLEND_SPREAD))
    top = np.zeros(count)
    np.maximum.at(top, shell, mean)
    total = np.bincount(shell, weights=mean, minlength=count)
    return np.flatnonzero(even & (top < RIGID_WEIGHT) & (total > 0.5) & (sizes < 0.5 * len(shells)) & (sizes > 0))


def rigid_leg_pieces(V, joints, parts, shells, up):
    """Find three-piece legs and set their joints and parts to the pieces.

    Parameters
    ----------
    V : (n,3) float array
    joints : dict of str to (3,) array
        Rest joints; knees and ankles of three-piece legs are moved (a new dict is returned).
    parts : dict of str to (k,) int array
        Part -> vertex ids, a partition; pieces move whole into their parts (a new dict).
    shells : (n,) int array
        Each vertex's shell (``mesh.component_labels``).
    up : (3,) unit array

    Returns
    -------
    joints, parts : dict, dict
    pieces : (k,) int array
        The shell labels of the three-piece legs' pieces (see :func:`held_whole`).
    """
    joints, parts, found = dict(joints), dict(parts), []
    counts = np.bincount(shells)
    diagonals = group_diagonals(V, shells)
    h = V @ up
    for side in SIDES:
        names = [f"{side}_{p}" for p in LEG]
        leg = np.concatenate([parts[n] for n in names])
        own = np.bincount(shells[leg], minlength=len(counts))
        hips = own + np.bincount(shells[parts["pelvis"]], minlength=len(counts))
        small = diagonals < BOLT * np.linalg.norm(np.ptp(V[leg], axis=0))
        pieces = np.flatnonzero((own > 0.5 * counts) & (hips >= OWN_SHARE * counts) & ~small)
        if len(pieces) != len(LEG) or own[pieces].sum() < COVER * (~small[shells[leg]]).sum():
            continue
        spans = np.array([[h[shells == p].min(), h[shells == p].max()] for p in pieces])
        order = np.argsort(-spans[:, 1])
        pieces, spans = pieces[order], spans[order]
        leg_height = joints[f"{side}_hip"] @ up - h.min()
        stacked = np.all(np.diff(spans[:, 0]) < 0) and np.all(np.diff(spans[:, 1]) < 0)
        if not stacked or np.ptp(spans, axis=1).max() > MAX_SPAN * leg_height:
            continue                                   # not pieces: a trouser leg over a sock and a shoe
        for joint, upper, lower in zip(BETWEEN, spans[:-1], spans[1:]):
            height = 0.5 * (upper[0] + lower[1])       # the middle of their overlap (or gap)
            name = f"{side}_{joint}"
            joints[name] = joints[name] + (height - joints[name] @ up) * up
        for name, piece in zip(names, pieces):
            parts = {n: v[shells[v] != piece] for n, v in parts.items()}
            parts[name] = np.union1d(parts[name], np.flatnonzero(shells == piece))
        found.extend(pieces)
    return joints, parts, np.array(found, dtype=np.int64)


def held_whole(parts, shells, pieces):
    """``{part: (k,) vertex ids}``: each part's vertices on the shells labelled ``pieces``, which
    its handle holds whole (:func:`engine.core.rigging.humanoid.propose_handles`'s ``rigid``)."""
    held = np.isin(shells, pieces)
    return {name: ids[held[ids]] for name, ids in parts.items() if held[ids].any()}
