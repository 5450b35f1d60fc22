"""Small generated meshes for demos, scenes and tests, built with numpy alone.

Examples
--------
>>> m = tube(radius=0.1, height=1.0, resolution=8, split=4)
>>> m.n_vertices, len(m.faces)
(42, 80)
"""

import numpy as np

from engine.core.geometry.mesh import Mesh


def tube(radius=0.1, height=1.0, resolution=32, split=24):
    """A closed cylinder along z, centred at the origin, with fan caps.

    Parameters
    ----------
    radius, height : float
        Mesh units; the tube spans ``z`` in ``[-height/2, height/2]``.
    resolution : int
        Vertices around each ring (>= 3).
    split : int
        Segments along the axis (>= 1), so ``split + 1`` rings.

    Returns
    -------
    engine.core.geometry.mesh.Mesh
        ``2 + resolution * (split + 1)`` vertices: the two cap centres (top first), then the
        rings from top to bottom. Faces are outward-facing.
    """
    angle = 2 * np.pi * np.arange(resolution) / resolution
    z = height / 2 - height * np.arange(split + 1) / split
    rings = np.stack([np.tile(radius * np.cos(angle), split + 1), np.tile(radius * np.sin(angle), split + 1),
                      np.repeat(z, resolution)], axis=1)
    V = np.vstack([[0.0, 0.0, height / 2], [0.0, 0.0, -height / 2], rings])
    k = np.arange(resolution)
    nxt = (k + 1) % resolution
    ring = lambda r, i: 2 + r * resolution + i  # noqa: E731 - vertex id of ring r, position i
    r = np.arange(split)[:, None]
    a, b, c, d = ring(r, k), ring(r, nxt), ring(r + 1, k), ring(r + 1, nxt)
    side = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    top = np.stack([np.zeros(resolution, int), ring(0, k), ring(0, nxt)], axis=1)
    bottom = np.stack([np.ones(resolution, int), ring(split, nxt), ring(split, k)], axis=1)
    return Mesh(V, np.concatenate([top, side, bottom]), name="tube")
