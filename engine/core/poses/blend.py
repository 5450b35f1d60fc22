"""A rotation per vertex blended from the handle rotations: a carrier that never collapses.

The paper takes rotations from frames of the smoothed mesh, which collapses free parts to a
thread (frames of a thread are noise: S-wobbles, pinches, flips). Here vertex ``i`` turns by

    q_i = normalise(sum_h W_ih q_h),

the handle rotations ``q_h`` (unit quaternions, shortest arc) blended with the same harmonic
weights the smoothed mesh uses: ``W`` ``(n,H)`` is the ``D = 0`` solve of the handle
indicators, i.e. the last column of each handle's block of the deformer's basis. Its rest
state is the identity everywhere, so rest differential coordinates need no frames at all.
"""

import numpy as np
from numba import njit

from engine.core.poses.rotations import matrix_to_quat, nearest_rotations, quat_to_matrix


class RotationBlend:
    """Precomputed blending weights.

    Parameters
    ----------
    weights : (n,H) float array
        Harmonic weight of each handle at each vertex; rows sum to at most 1 (pinned rows
        to 0, and they keep the identity).
    """

    def __init__(self, weights):
        self.weights = np.ascontiguousarray(weights)
        self.rest = np.ascontiguousarray(1.0 - self.weights.sum(axis=1))  # identity share

    def quaternions(self, stacked):
        """Blended unit quaternions ``(n,4)`` for the ``(4H,3)`` transform stack of a deformer."""
        H = self.weights.shape[1]
        blocks = stacked.reshape(H, 4, 3)[:, :3, :].transpose(0, 2, 1)  # M_h[:3,:3]
        q = self.weights @ matrix_to_quat(nearest_rotations(blocks))   # handles may carry scale or shear
        q[:, 0] += self.rest
        q /= np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-300)
        return q

    def rotate(self, vectors, quats):
        """``R(q_i) x_i`` for ``vectors`` ``(n,3)`` and ``quats`` ``(n,4)``."""
        out = np.empty_like(vectors)
        _rotate(np.ascontiguousarray(vectors), quats, out)
        return out


@njit(cache=True)
def _rotate(x, q, out):
    for i in range(len(x)):
        r = quat_to_matrix(q[i, 0], q[i, 1], q[i, 2], q[i, 3])
        out[i, 0] = r[0] * x[i, 0] + r[1] * x[i, 1] + r[2] * x[i, 2]
        out[i, 1] = r[3] * x[i, 0] + r[4] * x[i, 1] + r[5] * x[i, 2]
        out[i, 2] = r[6] * x[i, 0] + r[7] * x[i, 1] + r[8] * x[i, 2]
