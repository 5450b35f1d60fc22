"""What a plugin sees of the engine: read-only copies of meshes and job results.

Plugins only ever get copies (:func:`frozen`), so a plugin writing into an array changes
nothing in the engine.
"""

from dataclasses import dataclass

import numpy as np

from engine.core.geometry.mesh import edge_uses


def frozen(array):
    """A read-only copy of ``array`` (a plugin writing into it changes nothing in the engine)."""
    out = np.array(array, copy=True)
    out.flags.writeable = False
    return out


def frozen_map(values):
    """``values`` with every array replaced by a read-only copy."""
    return {k: frozen(v) if isinstance(v, np.ndarray) else v for k, v in values.items()}


@dataclass(frozen=True)
class MeshView:
    """A mesh as plugins see it: ``vertices (n,3)`` rest, ``faces (m,3)``, ``deformed (n,3)`` or
    None (the last deformed positions), ``handles {name: ids (k,)}``; all read-only copies."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    deformed: np.ndarray
    handles: dict

    @property
    def edges(self):
        """Unique undirected edges ``(e,2)`` of the faces, smaller id first."""
        return edge_uses(self.faces)[0]


class EngineView:
    """Read-only access to the engine for plugin commands: meshes, job results, workspace paths."""

    def __init__(self, ctx, progress=None, cancelled=None):
        self._ctx = ctx
        self._progress = progress
        self._cancelled = cancelled

    def meshes(self):
        """Names of the loaded meshes."""
        return list(self._ctx.state.meshes)

    def mesh(self, name):
        """The :class:`MeshView` of mesh ``name``; ``unknown_mesh`` if there is none."""
        entry = self._ctx.state.entry(name)
        return MeshView(name, frozen(entry.mesh.vertices), frozen(entry.mesh.faces),
                        None if entry.last is None else frozen(entry.last),
                        {h: frozen(handle.vertices) for h, handle in entry.handles.items()})

    def job_result(self, job_id):
        """A finished job's result map, arrays as read-only copies (``job.result``'s errors otherwise)."""
        return frozen_map(self._ctx.call("job.result", {"job": job_id}))

    def resolve(self, path):
        """``path`` resolved inside the workspace (``path_outside_workspace`` otherwise)."""
        return self._ctx.workspace.resolve(path)

    def progress(self, fraction, frame=None, message=None):
        """Report progress (0..1, optional frame number and message) of a long-running command;
        ignored for the others."""
        if self._progress is not None:
            self._progress(fraction, frame=frame, message=message)

    def cancelled(self):
        """True once the command was cancelled or ran out of time: stop soon."""
        return bool(self._cancelled is not None and self._cancelled())
