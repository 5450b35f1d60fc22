#!/usr/bin/env python3
"""Regenerate the ready scene files in ``scenes/`` (deterministic; the meshes are generated here).

- ``biped.obj`` + ``biped_walk.json``: the generated biped rigged by ``rig_humanoid`` (handles
  with centres at the joints, the walk poses) and a pose-mode walk
  (``settings.walk``) along a straight route.
- ``tube.obj`` + ``tube_fig2.json``: a tube whose top handle carries the paper's Fig. 2
  semi-rigid bands (rigidity 1, 2/3, 1/3, 0) and a 90 degree ``bend`` pose.
- ``tube_bend.json``: the same tube with rigid end caps and ``bend``/``twist`` poses, for
  deformation-quality checks.

Usage: ``.venv/bin/python scripts/make_scenes.py [--out scenes]``
"""

import argparse
from pathlib import Path

import numpy as np

from engine import Handle, PoseLibrary, biped, rig_humanoid
from engine.core.files import Workspace
from engine.core.geometry.mesh import Mesh
from engine.core.export.scenefile import SceneMesh, read_scene, write_scene
from engine.core.geometry.shapes import tube

#: The Fig. 2 bands of the tube's top handle: (lowest z, rigidity), top band first.
BANDS = ((0.40, 1.0), (0.30, 2.0 / 3.0), (0.20, 1.0 / 3.0), (0.10, 0.0))


def saved_mesh(mesh, path):
    """``mesh`` written to ``path`` and read back (what a scene loading the file will see)."""
    mesh.save(path)
    loaded = Mesh.load(path, name=mesh.name)
    if loaded.n_vertices != mesh.n_vertices or np.abs(loaded.vertices - mesh.vertices).max() > 1e-6:
        raise SystemExit(f"make_scenes: {path} does not read back as written")
    return loaded


def biped_scene(out):
    mesh = saved_mesh(biped().mesh, out / "biped.obj")
    rig = rig_humanoid(mesh)
    poses = rig.library({h.name: h.center_in(mesh.vertices) for h in rig.handles})
    walk = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in rig.walk_options().items()}
    walk["joints"] = {k: v.tolist() for k, v in rig.joints.items()}
    # a straight route: pose-mode feet cannot yaw, so a turning route would make them slide
    route = {"points": [[0.0, 0.0, 0.0], [0.0, 0.0, 1.2], [0.0, 0.0, 2.4]], "kind": "polyline"}
    walk.update(steps=6, slope_deg=0.0, path=route)
    return [SceneMesh("biped", mesh, out / "biped.obj", handles=rig.handles, poses=poses.to_dict(),
                      settings={"walk": walk})]


def tube_mesh(out):
    return saved_mesh(tube(radius=0.1, height=1.0, resolution=32, split=40), out / "tube.obj")


def bend_step(handle, z_center, angle=90.0):
    return {"handles": [handle], "rotate": {"axis": [0.0, 1.0, 0.0], "angle": angle, "center": [0.0, 0.0, z_center]}}


def tube_fig2_scene(out, mesh):
    z = mesh.vertices[:, 2]
    top = np.flatnonzero(z > BANDS[-1][0] - 1e-9)
    weights = np.zeros(len(top))
    for lowest, rigidity in reversed(BANDS):
        weights[z[top] > lowest - 1e-9] = rigidity
    handles = [Handle("bottom", np.flatnonzero(z < -0.4)), Handle("top", top, weights, center=(0.0, 0.0, 0.5))]
    poses = PoseLibrary.from_steps([{"name": "bend", "steps": [bend_step("top", -0.1)]}],
                                   {h.name: h.center_in(mesh.vertices) for h in handles})
    return [SceneMesh("tube", mesh, out / "tube.obj", handles=handles, poses=poses.to_dict())]


def tube_bend_scene(out, mesh):
    z = mesh.vertices[:, 2]
    handles = [Handle("bottom", np.flatnonzero(z < -0.45)), Handle("top", np.flatnonzero(z > 0.45))]
    twist = {"handles": ["top"], "rotate": {"axis": [0.0, 0.0, 1.0], "angle": 180.0}}
    poses = PoseLibrary.from_steps([{"name": "bend", "steps": [bend_step("top", -0.45)]},
                                    {"name": "twist", "steps": [twist]}],
                                   {h.name: h.center_in(mesh.vertices) for h in handles})
    return [SceneMesh("tube", mesh, out / "tube.obj", handles=handles, poses=poses.to_dict())]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "scenes"))
    out = Path(parser.parse_args(argv).out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    workspace = Workspace(out)
    mesh = tube_mesh(out)
    for name, meshes in (("biped_walk.json", biped_scene(out)), ("tube_fig2.json", tube_fig2_scene(out, mesh)),
                         ("tube_bend.json", tube_bend_scene(out, mesh))):
        path = write_scene(out / name, meshes, workspace)
        read_scene(path, workspace)  # every scene written must load
        print(path)


if __name__ == "__main__":
    main()
