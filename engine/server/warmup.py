"""Warm an engine up as it starts, on a thread of its own, so that the first character a user
loads, rigs and poses takes what the later ones take.

A process pays once for what the first load, rig and refined deform reach: the mesh readers'
imports (trimesh's alone about half a second) and the numba kernels, loaded from the on-disk
caches that ``scripts/warm.py`` filled at set-up. On a 24k-vertex character (FinalBaseMesh)
load, rig, deformer and first frame took 2.0-2.3 s in a new process and 1.3-1.4 s in one that
had done it before. :func:`workload` reaches them on the generated biped, with a second shell
glued on. Requests are answered meanwhile (the thread shares the interpreter with them); a
forked job's child is forked once the warm-up is over (:meth:`WarmUp.wait`), since a module
the warm-up was importing at the fork would stay locked in the child for ever
(:mod:`engine.server.forked`).
"""

import logging
import threading
import time

import numpy as np

from engine.core.deformation.deformer import Deformer
from engine.core.geometry.mesh import Mesh
from engine.core.rigging.characters import biped
from engine.core.rigging.humanoid import rig_humanoid

log = logging.getLogger(__name__)

#: Most a forked job waits for the warm-up, seconds (it takes 1.5-2 s here; one stuck past this
#: no longer holds jobs back).
WAIT_SECONDS = 60.0


class WarmUp:
    """The warm-up of an engine: :func:`workload` on a daemon thread when ``enabled``.

    Attributes
    ----------
    state : str
        ``off``, ``running``, ``done`` or ``failed`` (a failed warm-up costs the first
        requests the time it would have saved, nothing else).
    seconds : float or None
        How long it took, once done.
    """

    def __init__(self, enabled):
        self.state = "running" if enabled else "off"
        self.seconds = None
        self._over = threading.Event()
        if enabled:
            threading.Thread(target=self._run, name="warm-up", daemon=True).start()
        else:
            self._over.set()

    def wait(self, timeout=WAIT_SECONDS):
        """Wait until the warm-up is over (done or failed), at most ``timeout`` seconds."""
        self._over.wait(timeout)

    def _run(self):
        start = time.perf_counter()
        try:
            workload()
            self.seconds = time.perf_counter() - start
            self.state = "done"
            log.info("warmed up in %.1f s", self.seconds)
        except Exception:
            self.state = "failed"
            log.exception("warm-up failed: the first requests load what it would have")
        finally:
            self._over.set()


def workload():
    """Import the mesh readers and run a rig and a refined, volume-kept deform of the biped
    with a touching shell. Returns ``(deformer, rig, library)`` for more work on them."""
    import trimesh  # noqa: F401  (OBJ, PLY, STL: engine.core.geometry.meshio imports it on first use)

    import engine.core.geometry.fbxread  # noqa: F401
    import engine.core.geometry.gltfread  # noqa: F401

    mesh = biped().mesh
    rig = rig_humanoid(mesh)
    deformer = Deformer(with_a_touching_shell(mesh), rig.handles)   # the glue between shells
    library = rig.library(deformer.centers)
    pose = library.blend({"left_knee_flexion": 0.5})
    deformer.deform(pose, refine=2, volume=True)
    deformer.deform(pose)   # the paper's frames, refine 0
    return deformer, rig, library


def with_a_touching_shell(mesh):
    """``mesh`` with a copy of its first face lifted off it by a thousandth of its size: a
    second shell that touches the first, so the deformer glues them."""
    lifted = mesh.vertices[mesh.faces[0]] + 1e-3 * np.ptp(mesh.vertices, axis=0).max() * np.array([0.0, 0.0, 1.0])
    faces = np.vstack([mesh.faces, mesh.n_vertices + np.arange(3)[None]])
    return Mesh(np.vstack([mesh.vertices, lifted]), faces)
