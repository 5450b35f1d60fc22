"""``make demo``: bend a generated tube with two handles and write the result to ``out/``."""

import time
from pathlib import Path

import numpy as np

from engine.deformer import Deformer
from engine.handles import Handle
from engine.mesh import Mesh
from engine.transforms import Transform


def tube(radius=0.1, height=1.0, resolution=32, split=24):
    """A closed cylinder along z (Open3D's primitive), as a :class:`Mesh`."""
    import open3d as o3d

    cyl = o3d.geometry.TriangleMesh.create_cylinder(radius, height, resolution, split)
    return Mesh(np.asarray(cyl.vertices), np.asarray(cyl.triangles), name="tube")


def main(out_dir="out"):
    out = Path(out_dir)
    out.mkdir(exist_ok=True)
    mesh = tube()
    z = mesh.vertices[:, 2]
    base = Handle("base", np.flatnonzero(z < z.min() + 0.1))
    tip = Handle("tip", np.flatnonzero(z > z.max() - 0.1))
    start = time.perf_counter()
    deformer = Deformer(mesh, [base, tip])
    precompute = time.perf_counter() - start
    bend = Transform(axis=(0, 1, 0), angle=90.0, center=deformer.centers["tip"] - (0, 0, 0.4),
                     translation=(0.0, 0.0, 0.0))
    start = time.perf_counter()
    P = deformer.deform({"tip": bend.matrix()})
    frame = time.perf_counter() - start
    path = out / "demo_bend.ply"
    mesh.save(path, P)
    print(f"rigless demo: tube with {mesh.n_vertices} vertices, {len(mesh.faces)} faces")
    print(f"  handles: base ({len(base.vertices)} vertices, fixed), tip ({len(tip.vertices)} vertices, "
          "rotated 90 degrees about y)")
    print(f"  precompute {precompute * 1e3:.1f} ms ({deformer.backend}), deform {frame * 1e3:.1f} ms")
    print(f"  wrote {path}")


if __name__ == "__main__":
    main()
