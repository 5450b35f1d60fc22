"""Skinning by a file's weights: linear blend and dual quaternion, the baselines rigless is measured against.

Both move each vertex of the rest shape by its joints' skinning matrices ``M_j = W_j(t) B_j^-1``
(``W_j(t)`` the joint's world matrix at time ``t``, ``B_j`` its bind matrix), weighted by the
skin's per-vertex weights ``w_j``:

- linear blend skinning (LBS) averages the matrices, ``v' = (sum_j w_j M_j) v``; an average of
  rotations is no rotation, so a joint twisted by ``theta`` between two 50/50 joints shrinks its
  cross-section by about ``|cos(theta / 2)|`` (the candy wrapper: a point at 180 degrees);
- dual quaternion skinning (DQS, Kavan et al. 2008, "Geometric skinning with approximate dual
  quaternion blending") writes each rigid ``M_j`` as a unit dual quaternion ``q_j = q0 + eps qe``,
  averages those (each turned to the same hemisphere as the vertex's heaviest joint's, since
  ``q`` and ``-q`` are one transform), normalises the average and applies it: the blend is rigid
  and keeps the section, at the price of a bulge at bent joints.

The per-frame matrices of a character's own clip come from :func:`clip_matrices`. Everything is
vectorised over vertices; frames are a loop (one sparse product each).
"""

import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from engine.core.geometry.skin import skinned


def linear_blend(V, weights, matrices):
    """Linear blend skinning of rest positions.

    Parameters
    ----------
    V : (n,3) float array
        Rest positions, in the space the matrices map from (the bind pose).
    weights : scipy.sparse matrix
        ``(n,k)`` weights, rows summing to 1; a vertex with no weight (an unskinned part) stays put.
    matrices : (k,4,4) or (N,k,4,4) float array
        Skinning matrices (joint world matrix times inverse bind), one set or one per frame.

    Returns
    -------
    (n,3) or (N,n,3) float64 array
    """
    M = np.asarray(matrices, dtype=np.float64)
    W = sp.csr_matrix(weights)
    stay = (1.0 - np.asarray(W.sum(axis=1)).ravel())[:, None] * V   # the unweighted share stays put
    frames = [skinned(V, W, m)[0] + stay for m in (M if M.ndim == 4 else M[None])]
    return np.stack(frames) if M.ndim == 4 else frames[0]


def dual_quaternions(matrices):
    """``(k,8)`` unit dual quaternions ``(q0 | qe)``, scalar first, of rigid ``matrices (k,4,4)``.

    The rotation is the nearest one to each matrix's linear part (its polar factor), so a matrix
    with a uniform scale (a file's 0.01 armature) still gives its rotation; ``qe = t q0 / 2``
    for the translation ``t``.
    """
    M = np.asarray(matrices, dtype=np.float64)
    U, _, Vt = np.linalg.svd(M[:, :3, :3])
    R = U @ Vt
    R[np.linalg.det(R) < 0] *= -1.0
    x, y, z, w = Rotation.from_matrix(R).as_quat().T
    t = M[:, :3, 3]
    tx, ty, tz = t.T
    # qe = 1/2 (0, t) (w, x, y, z)
    qe = 0.5 * np.stack([-tx * x - ty * y - tz * z,
                         tx * w + ty * z - tz * y,
                         -tx * z + ty * w + tz * x,
                         tx * y - ty * x + tz * w], axis=1)
    return np.concatenate([np.stack([w, x, y, z], axis=1), qe], axis=1)


def dual_quaternion(V, weights, matrices):
    """Dual quaternion skinning of rest positions (Kavan et al. 2008).

    Parameters
    ----------
    V : (n,3) float array
        Rest positions, in the space the matrices map from (the bind pose).
    weights : scipy.sparse matrix
        ``(n,k)`` non-negative weights, rows summing to 1; a vertex with no weight stays put.
    matrices : (k,4,4) or (N,k,4,4) float array
        Rigid skinning matrices (joint world matrix times inverse bind; a uniform scale common
        to a joint's world and bind matrices cancels), one set or one per frame.

    Returns
    -------
    (n,3) or (N,n,3) float64 array
    """
    M = np.asarray(matrices, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    W = sp.csr_matrix(weights, dtype=np.float64)
    W.sum_duplicates()
    rows = np.repeat(np.arange(W.shape[0]), np.diff(W.indptr))          # (e,) row of each weight
    heaviest = np.zeros(W.shape[0], dtype=np.int64)
    order = np.lexsort((W.data, rows))                                   # by row, then weight
    last = np.flatnonzero(np.diff(np.append(rows[order], -1)))           # each row's largest
    heaviest[rows[order[last]]] = W.indices[order[last]]
    if M.ndim == 4:
        return np.stack([_dual_quaternion(V, W, rows, heaviest, m) for m in M])
    return _dual_quaternion(V, W, rows, heaviest, M)


def _dual_quaternion(V, W, rows, heaviest, M):
    """One frame of :func:`dual_quaternion`: ``heaviest (n,)`` each vertex's reference joint."""
    Q = dual_quaternions(M)                                                # (k,8)
    signs = np.where(np.einsum("ei,ei->e", Q[W.indices, :4], Q[heaviest[rows], :4]) < 0, -1.0, 1.0)
    aligned = sp.csr_matrix((W.data * signs, W.indices, W.indptr), shape=W.shape)
    B = np.asarray(aligned @ Q)                                            # (n,8) blended
    norm = np.linalg.norm(B[:, :4], axis=1)
    B[norm == 0] = (1, 0, 0, 0, 0, 0, 0, 0)                                # unweighted: identity
    B /= np.where(norm == 0, 1.0, norm)[:, None]
    w0, v0, we, ve = B[:, 0], B[:, 1:4], B[:, 4], B[:, 5:8]
    rotated = V + 2.0 * np.cross(v0, np.cross(v0, V) + w0[:, None] * V)
    t = 2.0 * (w0[:, None] * ve - we[:, None] * v0 + np.cross(v0, ve))
    return rotated + t


def clip_matrices(skin, clip):
    """``(N,k,4,4)`` skinning matrices of ``skin``'s joints for the frames of a clip of the same file.

    A skin joint follows the clip joint of its name; its motion relative to the clip's rest
    (the file's bind pose, :mod:`engine.core.motion.clips`), ``D_j(t)``, moves the mesh from
    the bind pose: ``M_j(t) = D_j(t) B_j R_j^-1``, with ``R_j`` the skin's
    :attr:`~engine.core.geometry.skin.Skin.rest` (``B_j`` for a mesh loaded in its bind pose, the
    node pose's matrix for one loaded in it). A skin joint the clip lacks moves with its nearest
    ancestor that it has (rigidly; at rest when none).

    Parameters
    ----------
    skin : engine.core.geometry.skin.Skin
        Its ``joint_names``, ``parents``, ``bind`` and ``rest`` matrices, in the clip's space.
    clip : engine.core.motion.clips.Clip
        ``N`` frames of world rotations and positions per named joint.
    """
    k, N = len(skin.joint_names), clip.frames
    index = {name: i for i, name in enumerate(clip.names)}
    source = np.full(k, -1, dtype=np.int64)
    for j, name in enumerate(skin.joint_names):   # k is tens of joints; parents may come later
        p = j
        while p >= 0 and skin.joint_names[p] not in index:
            p = skin.parents[p]
        source[j] = index[skin.joint_names[p]] if p >= 0 else -1
    delta = np.tile(np.eye(4), (N, k, 1, 1))
    has = np.flatnonzero(source >= 0)
    ids = source[has]
    R = clip.rotations[:, ids] @ np.swapaxes(clip.rest_rotations[ids], 1, 2)[None]   # (N,h,3,3)
    delta[:, has, :3, :3] = R
    translation = delta[:, :, :3, 3]                                                  # a view
    translation[:, has] = clip.positions[:, ids] - np.einsum("nkij,kj->nki", R, clip.rest_positions[ids])
    return delta @ (skin.bind @ np.linalg.inv(skin.rest))[None]
