"""The exporters' shared test animation."""

import numpy as np
import pytest
import trimesh


@pytest.fixture(scope="module")
def wobbling_ball():
    """A closed icosphere: ``(m,3)`` faces and ``(5,n,3)`` frames of a wobbling, drifting ball."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    t = np.arange(5)[:, None, None]
    return F, V * (1.0 + 0.1 * np.sin(t + 3.0 * V[:, 1:2])) + t * np.array([0.0, 0.05, 0.1])
