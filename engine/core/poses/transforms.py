"""Handle transforms stored as what the user did: a rotation about a centre and a translation.

Keeping the axis, angle and translation (never just a matrix) is what makes fractional
transforms possible: ``T(t)`` rotates by ``t * angle`` about the same axis and centre and
translates by ``t * translation`` (the paper's eq. 4). Angles are degrees at the API and
radians inside.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from engine.core import checks
from engine.errors import PoseError


class Transform:
    """A rotation about ``center`` followed by a translation.

    Parameters
    ----------
    axis : (3,) array_like, optional
        Rotation axis (normalised here); required when ``angle`` is non-zero.
    angle : float
        Rotation angle in degrees, right-handed about ``axis``.
    center : (3,) array_like, optional
        Rotation centre; default the origin. Poses fill in the handle's centre.
    translation : (3,) array_like, optional
        Applied after the rotation; default zero.

    Examples
    --------
    >>> Transform(axis=(0, 0, 1), angle=90).scaled(0.5).angle
    45.0
    """

    def __init__(self, axis=None, angle=0.0, center=None, translation=None):
        self.angle = checks.scalar(angle, "angle", PoseError, "pose_bad_transform")
        self.center = _vector(center, "center")
        self.translation = _vector(translation, "translation")
        if axis is None:
            if self.angle != 0.0:
                raise PoseError("a rotation needs an axis", code="pose_zero_axis")
            self.axis = np.array([0.0, 0.0, 1.0])
        else:
            a = _vector(axis, "axis")
            norm = np.linalg.norm(a)
            if norm < 1e-12:
                raise PoseError("the rotation axis has zero length", code="pose_zero_axis")
            self.axis = a / norm

    def scaled(self, t):
        """The same transform by the fraction ``t``: angle ``t*angle``, translation ``t*translation``."""
        t = checks.scalar(t, "weight", PoseError, "pose_bad_transform")
        return Transform(self.axis, self.angle * t, self.center, self.translation * t)

    def matrix(self):
        """The ``(4,4)`` matrix ``x -> R (x - c) + c + translation``."""
        R = rotation_matrix(self.axis, np.radians(self.angle))
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = self.center - R @ self.center + self.translation
        return M

    def to_dict(self):
        return {"axis": self.axis.tolist(), "angle": self.angle, "center": self.center.tolist(),
                "translation": self.translation.tolist()}

    @classmethod
    def from_dict(cls, data):
        return cls(data.get("axis"), data.get("angle", 0.0), data.get("center"), data.get("translation"))

    def __repr__(self):
        return (f"Transform(axis={self.axis.round(4).tolist()}, angle={self.angle:g}, "
                f"center={self.center.round(4).tolist()}, translation={self.translation.round(4).tolist()})")


def rotation_matrix(axis, angle):
    """Rodrigues' formula: ``(3,3)`` rotation by ``angle`` radians about unit ``axis`` ``(3,)``."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def _vector(value, what):
    """``value`` as a finite 3-vector; ``None`` is the zero vector."""
    return np.zeros(3) if value is None else checks.vector(value, what, PoseError, "pose_bad_transform")


def rotation_between(a, b):
    """``(N,3,3)`` least rotations taking directions ``a (N,3)`` onto ``b (N,3)``."""
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis, axis=1), np.einsum("ni,ni->n", a, b)
    angle = np.arctan2(sin, cos)
    unit = axis / np.maximum(sin, 1e-300)[:, None]
    opposite = (sin < 1e-9) & (cos < 0)       # half a turn about any axis across a
    if opposite.any():
        other = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        across = np.cross(a, other)[opposite]
        unit[opposite] = across / np.linalg.norm(across, axis=1, keepdims=True)
        angle[opposite] = np.pi
    return Rotation.from_rotvec(unit * angle[:, None]).as_matrix()
