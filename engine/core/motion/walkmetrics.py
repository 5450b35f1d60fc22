"""How plausible a deformed clip is: edge strain, folded faces and knee flexion, from vertices alone.

Every measure reads only rest and deformed positions, so it judges what the surface really
does whatever drove it (direct or pose mode, any handles); handles only say which vertices
mark a leg's segments.
"""

import numpy as np
from numba import njit

from engine.core.deformation.quality import EdgeLengths
from engine.core.poses.rotations import nearest_rotations

#: A clip whose largest relative edge-length change exceeds this is flagged.
STRAIN_LIMIT = 0.3
#: Vertices nearest a joint that carry it from frame to frame.
JOINT_RING = 24
#: A segment's markers fix its turn when their second spread is at least this share of the first.
SPAN = 0.05


def edge_strain(mesh, frames, percentile=100.0):
    """``(N,)`` per frame of ``frames (N,n,3)``, the ``percentile`` (default the largest) of
    its edges' relative length changes ``|l / l_rest - 1|`` from ``mesh``'s rest shape."""
    edges = EdgeLengths(mesh)
    return np.array([np.percentile(edges.strains(P), percentile) for P in frames])


def folded_faces(mesh, frames):
    """``(N,)`` number of faces per frame of ``frames (N,n,3)`` folded by the deformation.

    A face is folded when its normal points against the mean of its three vertices' normals
    (each the area-weighted mean of its faces' normals): turned inside out. Faces already
    folded so at rest (creases, tiny slivers of a scan) are not counted.
    """
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    at_rest = _folded(np.ascontiguousarray(mesh.vertices, dtype=np.float64), F, mesh.n_vertices)
    return np.array([int((_folded(np.ascontiguousarray(P), F, mesh.n_vertices) & ~at_rest).sum()) for P in frames],
                    dtype=np.int64)


@njit(cache=True)
def _folded(P, F, n):
    """``(m,)`` bool: faces ``F (m,3)`` of ``P (n,3)`` (any float type) whose normal points
    against the sum of their corners' area-weighted vertex normals; one pass for the face
    normals, one for the vertices', one for the test (ten times numpy's gathers and products)."""
    m = len(F)
    N = np.empty((m, 3))
    V = np.zeros((n, 3))
    for f in range(m):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        ux, uy, uz = float(P[b, 0]) - P[a, 0], float(P[b, 1]) - P[a, 1], float(P[b, 2]) - P[a, 2]
        vx, vy, vz = float(P[c, 0]) - P[a, 0], float(P[c, 1]) - P[a, 1], float(P[c, 2]) - P[a, 2]
        N[f, 0], N[f, 1], N[f, 2] = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        for v in (a, b, c):
            V[v, 0] += N[f, 0]
            V[v, 1] += N[f, 1]
            V[v, 2] += N[f, 2]
    out = np.empty(m, dtype=np.bool_)
    for f in range(m):
        sx = sy = sz = 0.0
        for k in range(3):
            v = F[f, k]
            sx += V[v, 0]
            sy += V[v, 1]
            sz += V[v, 2]
        out[f] = N[f, 0] * sx + N[f, 1] * sy + N[f, 2] * sz < 0.0
    return out


def rigid_fits(rest, frames, ids):
    """``(N,3,3)`` rotations and ``(N,3)`` centroids: per frame of ``frames (N,n,3)``, the rigid
    map that best takes the rest vertices ``ids (k,)`` to their deformed positions (Kabsch),
    as ``x -> R (x - rest centroid) + centroid``."""
    X = rest[ids] - rest[ids].mean(axis=0)
    moved = frames[:, ids]
    centroids = moved.mean(axis=1)
    covariance = np.einsum("ri,nrj->nji", X, moved - centroids[:, None])     # moved x rest^T
    return nearest_rotations(covariance), centroids


def carried_points(rest, frames, points, ring=JOINT_RING):
    """``(N,k,3)``: rest ``points (k,3)`` carried by the best rigid fit of their nearest vertices.

    Each point follows the ``ring`` rest vertices nearest it: per frame the rigid map that
    best takes those vertices to their deformed positions (:func:`rigid_fits`) moves the point.
    """
    points = np.atleast_2d(points)
    near = np.argsort(np.linalg.norm(rest[None] - points[:, None], axis=2), axis=1)[:, :ring]
    out = np.empty((len(frames), len(points), 3))
    for k, ids in enumerate(near):
        R, centroids = rigid_fits(rest, frames, ids)
        out[:, k] = centroids + R @ (points[k] - rest[ids].mean(axis=0))
    return out


def bone_markers(rest, a, b, ring=JOINT_RING):
    """``(ring,)`` ids of the rest vertices nearest the middle of the bone from ``a`` to ``b`` ``(3,)``:
    the markers that carry the bone when no rig names its segment's vertices."""
    return np.argsort(np.linalg.norm(rest - 0.5 * (np.asarray(a) + np.asarray(b)), axis=1))[:ring]


def knee_angles(rest, frames, hip, knee, ankle, thigh=None, shin=None):
    """``(N,)`` knee flexion in degrees relative to rest, from the segments' turns.

    The thigh's bone (``hip -> knee``, rest points ``(3,)``) turns with the best rigid fit of
    its markers ``thigh (k,)`` (vertex ids: a rig's thigh handle; default
    :func:`bone_markers`), the shin's (``knee -> ankle``) with ``shin``'s; the flexion is the
    angle between the two turned bones, as joint angles are read from segment frames in
    motion capture. Markers on the segments, not at the joints, read the bend the limbs show:
    rings at the joints straddle both segments and under-read it (Saxon's low-poly legs 22
    degrees where the thigh and shin turn 32 apart). 0 for a leg as straight as at rest.
    """
    hip, knee, ankle = (np.asarray(p, dtype=np.float64) for p in (hip, knee, ankle))
    thigh = bone_markers(rest, hip, knee) if thigh is None else np.asarray(thigh)
    shin = bone_markers(rest, knee, ankle) if shin is None else np.asarray(shin)
    upper = rigid_fits(rest, frames, thigh)[0] @ (knee - hip)
    lower = rigid_fits(rest, frames, shin)[0] @ (ankle - knee)
    return flexion(-upper, 0.0, lower) - flexion(hip, knee, ankle)


def flexion(hip, knee, ankle):
    """``(...)`` how far the legs ``hip, knee, ankle (...,3)`` bend at the knee, degrees: 0 straight."""
    a, b = hip - knee, ankle - knee
    # atan2 of the sine and cosine keeps the digits a near-straight leg's arccos would lose
    angle = np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))
    return 180.0 - np.degrees(angle)


def mid_swing_frames(planted):
    """Per foot, the middle frame of each swing (run of unplanted frames) in ``planted (N,)``."""
    swinging = ~np.asarray(planted, dtype=bool)
    edges = np.diff(np.r_[0, swinging.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return (starts + ends - 1) // 2


def leg_knee_angles(rest, frames, joints, side, handles=()):
    """``(N,)`` :func:`knee_angles` of the ``side`` ("left"/"right") leg: its joints are
    ``joints["<side>_{hip,knee,ankle}"]``, its markers the vertices of the handles named
    ``<side>_thigh`` and ``<side>_shin`` among ``handles`` (a humanoid rig's), where they fix a
    rigid fit (else :func:`bone_markers`)."""
    named = {h.name: np.asarray(h.vertices) for h in handles}
    thigh, shin = (named.get(f"{side}_{part}") for part in ("thigh", "shin"))
    return knee_angles(rest, frames, *(joints[f"{side}_{j}"] for j in ("hip", "knee", "ankle")),
                       thigh=thigh if _spans(rest, thigh) else None, shin=shin if _spans(rest, shin) else None)


def _spans(rest, ids):
    """Whether the rest vertices ``ids`` fix a rigid fit: spread over a plane, not along a line
    (a low-poly limb's handle may hold one or two vertices: a turn about their line is free)."""
    if ids is None or len(ids) < 3:
        return False
    spread = np.linalg.svd(rest[ids] - rest[ids].mean(axis=0), compute_uv=False)
    return bool(spread[1] >= SPAN * spread[0])


def knee_flexion_at_mid_swing(rest, frames, joints, stance, handles=()):
    """``(s,)`` knee flexion (degrees) of the swinging leg at the middle of each swing ``s``.

    Parameters
    ----------
    rest : (n,3) float array
    frames : (N,n,3) float array
    joints : dict
        With ``{left,right}_{hip,knee,ankle}`` rest points.
    stance : (N,2) bool array
        Planted flags of the (left, right) feet.
    handles : sequence of Handle
        The segments' markers (:func:`leg_knee_angles`).
    """
    out = []
    for foot, side in enumerate(("left", "right")):
        mids = mid_swing_frames(stance[:, foot])
        if len(mids):
            out.extend(leg_knee_angles(rest, frames[mids], joints, side, handles).tolist())
    return np.array(out)


def shell_travel(mesh, frames):
    """``(c,)`` how far each shell's centroid travels from the first frame of ``frames (N,n,3)``
    to the last, over the median vertex travel: about 1 for a shell that goes with the body,
    near 0 for one left behind. Shells are ``mesh.component_labels`` (isolated vertices count
    as their own); a clip in which nothing travels gives ones."""
    labels = mesh.component_labels
    moved = frames[-1] - frames[0]
    count = np.bincount(labels)
    centroid_move = np.stack([np.bincount(labels, weights=moved[:, k]) for k in range(3)], axis=1) / count[:, None]
    typical = float(np.median(np.linalg.norm(moved, axis=1)))
    if typical <= 0:
        return np.ones(len(count))
    return np.linalg.norm(centroid_move, axis=1) / typical


def contact_pairs(mesh, tolerance):
    """``(p,2)`` vertex pairs on different shells within ``tolerance`` (mesh units) of each
    other at rest: each such vertex with its nearest vertex on another shell."""
    from scipy.spatial import cKDTree

    V, labels = mesh.vertices, mesh.component_labels
    pairs = cKDTree(V).query_pairs(tolerance, output_type="ndarray")
    pairs = pairs[labels[pairs[:, 0]] != labels[pairs[:, 1]]]
    if not len(pairs):
        return pairs.reshape(0, 2)
    d = np.linalg.norm(V[pairs[:, 0]] - V[pairs[:, 1]], axis=1)
    order = np.lexsort((d, pairs[:, 0]))      # nearest partner first, per vertex
    pairs = pairs[order]
    first = np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]
    return pairs[first]


def contact_gap(mesh, frames, pairs):
    """Largest growth over ``frames (N,n,3)`` of the distance between ``pairs (p,2)`` (from
    :func:`contact_pairs`) beyond their rest distance, mesh units; 0 without pairs."""
    if not len(pairs):
        return 0.0
    a, b = (np.ascontiguousarray(ends) for ends in pairs.T)
    rest = np.linalg.norm(mesh.vertices[a] - mesh.vertices[b], axis=1)
    return float(max((np.linalg.norm(P[a] - P[b], axis=1) - rest).max() for P in frames))
