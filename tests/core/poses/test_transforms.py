"""Stored handle transforms: axis-angle about a centre plus a translation, scaled by a weight."""

import numpy as np

from engine.core.poses.transforms import Transform
from tests.helpers import apply


def test_transform_scaled_scales_angle_and_translation():
    T = Transform(axis=(0, 0, 2), angle=90, center=(1, 0, 0), translation=(0, 0, 4))
    half = T.scaled(0.5)
    assert half.angle == 45 and np.allclose(half.translation, (0, 0, 2)) and np.allclose(half.axis, (0, 0, 1))
    M = T.matrix()
    assert np.allclose(apply(M, np.array([[1.0, 0, 0]])), [[1, 0, 4]])  # the centre only translates
    assert np.allclose(apply(M, np.array([[2.0, 0, 0]])), [[1, 1, 4]])
