"""Small generated meshes for demos and tests (Open3D's primitives, as validated meshes)."""

import numpy as np

from engine.mesh import Mesh


def tube(radius=0.1, height=1.0, resolution=32, split=24):
    """A closed cylinder along z (Open3D's primitive), as a :class:`Mesh`."""
    import open3d as o3d

    cyl = o3d.geometry.TriangleMesh.create_cylinder(radius, height, resolution, split)
    return Mesh(np.asarray(cyl.vertices), np.asarray(cyl.triangles), name="tube")
