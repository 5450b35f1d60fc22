"""Generated shapes: the tube is a closed, outward-facing cylinder of the asked size."""

import numpy as np
import pytest

from engine.core.geometry.shapes import tube


@pytest.mark.parametrize("resolution, split", [(8, 1), (32, 24), (64, 100)])
def test_the_tube_is_closed_outward_and_of_the_given_size(resolution, split):
    mesh = tube(radius=0.1, height=1.0, resolution=resolution, split=split)
    V, F = mesh.vertices, mesh.faces
    assert mesh.n_vertices == 2 + resolution * (split + 1) and len(F) == 2 * resolution * (split + 1)
    assert mesh.report.boundary_edges == 0 and mesh.report.components == 1
    e = V[F]
    volume = np.einsum("ij,ij->i", e[:, 0], np.cross(e[:, 1], e[:, 2])).sum() / 6
    polygon = 0.5 * resolution * 0.1 ** 2 * np.sin(2 * np.pi / resolution)
    assert volume == pytest.approx(polygon * 1.0, rel=1e-9)
    assert np.ptp(V[:, 2]) == pytest.approx(1.0) and np.abs(V[:, :2]).max() == pytest.approx(0.1)
