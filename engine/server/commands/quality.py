"""Deformation quality of a request: ``refine`` and ``volume``, from the request, the mesh's
stored settings (``settings.deform`` of its scene) or the defaults.

Interactive commands (``deform``, ``pose.blend``, ``drag``) default to the paper's method,
one solve (:data:`INTERACTIVE_REFINE`); jobs (``animate``, ``walk``, ``render`` of a blend)
default to refined frames (:data:`JOB_REFINE` warm-started iterations per frame), which cost
about three solves a frame and reach ARAP-level shapes (``bench/quality.py``).
"""

import numpy as np

from engine.core import checks
from engine.core.animation import OFFLINE_REFINE
from engine.core.deformer import MAX_REFINE
from engine.core.frames import vertex_normals
from engine.errors import ArgumentError, DeformError

#: Refinement iterations of an interactive deform unless told otherwise: the paper's one solve.
INTERACTIVE_REFINE = 0
#: Warm-started refinement iterations per frame of a job unless told otherwise.
JOB_REFINE = OFFLINE_REFINE


def quality(settings, args, job, deformer=None, mesh=None):
    """``{"refine", "volume"}`` for a request ``args`` (a job or not) on a mesh with ``settings``.

    A ``deformer`` over its factor budget (``Deformer.over_budget``: meshes of millions of
    vertices) cannot refine: its jobs then default to ``refine`` 0, and a request that asks
    for refinement is refused with ``refine_too_large`` before any job starts. The same holds
    for a ``mesh`` (default the deformer's) with vertices that have no normal, with
    ``refine_no_normal``: the refinement's inner-diameter ray cast
    (:func:`engine.core.thickness.inner_diameter`) sends a ray along each vertex normal, the
    normal of a vertex no face uses (or whose faces cancel, a sheet folded flat onto itself)
    is zero, and the compiled traversal of :func:`engine.core.raycast.first_hits` never
    leaves the cell of a ray that does not move, so the job would spin at 100 % CPU where no
    cancel can reach it. The normals are computed (one compiled pass) only when refining.
    """
    stored = settings.get("deform", {})
    given = {k: args.values[k] for k in ("refine", "volume") if args.values.get(k) is not None}
    options = {"refine": INTERACTIVE_REFINE if not job else JOB_REFINE, "volume": False, **stored, **given}
    refine = checks.scalar(options["refine"], "'refine'", ArgumentError, "bad_refine", integer=True, minimum=0,
                           maximum=MAX_REFINE)
    if not isinstance(options["volume"], bool):
        raise ArgumentError(f"'volume' must be true or false, got {checks.show(options['volume'])}")
    if refine and deformer is not None and deformer.over_budget:
        if "refine" in given:
            raise DeformError(f"this mesh's deformer is over its factor budget "
                              f"({deformer.max_factor_bytes / 1e9:.2f} GB) and cannot refine: use refine 0",
                              code="refine_too_large")
        refine = 0
    mesh = deformer.mesh if mesh is None and deformer is not None else mesh
    bare = without_normal(mesh) if refine and mesh is not None else ()
    if len(bare):
        if "refine" in given:
            raise DeformError(f"this mesh has {len(bare)} vertices without a normal (e.g. {bare[0]}: no face uses "
                              "it, or its faces cancel) and cannot refine: use refine 0, or remove them",
                              code="refine_no_normal", vertices=len(bare))
        refine = 0
    return {"refine": refine, "volume": options["volume"]}


def without_normal(mesh):
    """Ids ``(k,) int`` of the vertices of ``mesh`` whose area-weighted normal is zero."""
    N = vertex_normals(mesh.vertices, mesh.faces, mesh.n_vertices)
    return np.flatnonzero(~N.any(axis=1))
