"""rigless: skeleton-free posing and animation of triangle meshes (rotation-invariant Laplacian editing).

The package is layered; each layer imports only the ones above it in this list:

- :mod:`engine.errors`: every exception, each with a stable code.
- :mod:`engine.core`: the library (mesh, Laplacian, frames, solver, deformer, handles,
  transforms, poses, pose-space search, paths, animation, gait, walk metrics, characters,
  humanoid rig, selection, brush, scene files, export). Needs numpy, scipy and numba, never the engine's server.
- :mod:`engine.wire`: the msgpack wire codec and default endpoints, shared with the clients.
- :mod:`engine.render`: offscreen review rendering with Open3D.
- :mod:`engine.pluginhost`: discovery and isolation of plugins.
- :mod:`engine.batch`: batch jobs on Dask.
- :mod:`engine.server`: the ZeroMQ engine (protocol, state, journal, jobs, commands).

The common library names are importable from the top and load on first use, so importing
``engine.wire`` (as clients do) costs nothing more:

>>> from engine import Mesh, Handle, Deformer, PoseLibrary, DragSearch, Constraint, walk, animate, export
>>> callable(walk) and callable(export)
True
"""

import importlib

#: Public name -> the core module that defines it.
_PUBLIC = {
    "Mesh": "engine.core.geometry.mesh",
    "Handle": "engine.core.rigging.handles",
    "Deformer": "engine.core.deformation.deformer",
    "Transform": "engine.core.poses.transforms",
    "PoseLibrary": "engine.core.poses.library",
    "DragSearch": "engine.core.poses.posespace",
    "Constraint": "engine.core.poses.posespace",
    "Track": "engine.core.motion.animation",
    "animate": "engine.core.motion.animation",
    "Path": "engine.core.motion.paths",
    "walk": "engine.core.motion.gait",
    "export": "engine.core.export",
    "biped": "engine.core.rigging.characters",
    "rig_humanoid": "engine.core.rigging.humanoid",
    "HumanoidRig": "engine.core.rigging.humanoid",
    "Clip": "engine.core.motion.clips",
    "read_clip": "engine.core.motion.clips",
    "retarget": "engine.core.motion.retarget",
}

__all__ = sorted(_PUBLIC) + ["__version__"]


def __getattr__(name):
    if name == "__version__":  # read from the installed package's metadata, once, on first use
        from importlib import metadata

        try:
            value = metadata.version("rigless")
        except metadata.PackageNotFoundError:  # a checkout that was never installed
            value = "0+unknown"
        globals()[name] = value
        return value
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'engine' has no attribute '{name}'")


def __dir__():
    return __all__
