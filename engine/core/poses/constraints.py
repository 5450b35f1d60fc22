"""Handle constraints of one layout: painted weights, rigid vertices and per-vertex targets.

A vertex may belong to several handles; its constraint rows are the paper's
``w_hi v_i = w_hi M_h v_i`` for each of them. Everything here maps the ``(4H,3)`` transform
stack of :meth:`engine.core.deformation.deformer.Deformer.stack` linearly, so per frame only products remain.
"""

import numpy as np
import scipy.sparse as sp

#: Paint weights at or above this are rigid (their calibrated weight would be infinite).
RIGID = 1.0 - 1e-9


class Constraints:
    """Painted weights of ``handles`` over ``n`` vertices.

    Attributes
    ----------
    weight2 : (n,) float array
        Sum over handles of the squared paint weights (the paper's diagonal ``S^T W^2 S``).
    paint : (n,) float array
        Largest paint weight of each vertex (0 when in no handle).
    rigid : (n,) bool array
        Vertices painted fully rigid by some handle.
    """

    def __init__(self, handles, vertices):
        self.handles = handles
        self.vertices = vertices
        n = len(vertices)
        self.weight2 = np.zeros(n)
        self.paint = np.zeros(n)
        for h in handles:
            self.weight2[h.vertices] += h.weights ** 2
            np.maximum.at(self.paint, h.vertices, h.weights)
        self.rigid = self.paint >= RIGID

    def rhs(self, weight2):
        """``S^T W^2`` times each handle's homogeneous rest positions, ``(n,4H)``.

        A vertex's total ``weight2`` (``(n,)``, the painted one or a calibrated one) is shared
        among its handles in proportion to their squared paint weights."""
        V1 = np.hstack([self.vertices, np.ones((len(self.vertices), 1))])
        scale = np.where(self.weight2 > 0, weight2 / np.where(self.weight2 > 0, self.weight2, 1.0), 0.0)
        out = np.zeros((len(self.vertices), 4 * len(self.handles)))
        for k, h in enumerate(self.handles):
            out[h.vertices, 4 * k:4 * k + 4] = (scale[h.vertices] * h.weights ** 2)[:, None] * V1[h.vertices]
        return out

    def targets(self):
        """Sparse ``(n,4H)`` map from the transform stack to every constrained vertex's target,
        the least-squares blend of its handles' targets (zero rows elsewhere)."""
        rhs = self.rhs(self.weight2)
        total = rhs[:, 3::4].sum(axis=1)
        return sp.csr_matrix(np.where(total > 0, 1.0 / np.where(total > 0, total, 1.0), 0.0)[:, None] * rhs)
