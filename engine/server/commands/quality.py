"""Deformation quality of a request: ``refine`` and ``volume``, from the request, the mesh's
stored settings (``settings.deform`` of its scene) or the defaults.

Interactive commands (``deform``, ``pose.blend``, ``drag``) default to ``refine: "auto"``
(:data:`INTERACTIVE_REFINE`): as many refinement iterations as fit a time budget, warm-started
from the mesh's previous request (:class:`LiveRefinement`), so a pose being dragged is
refined as it moves and one held still keeps converging; ``refine: 0`` is the paper's method,
one solve. Jobs (``animate``, ``walk``, ``render`` of a blend) default to refined frames
(:data:`JOB_REFINE` warm-started iterations per frame, also what ``"auto"`` means for a job),
which cost about three solves a frame and reach ARAP-level shapes (``bench/quality.py``).
"""

import numpy as np

from engine.core import checks
from engine.core.motion.animation import OFFLINE_REFINE
from engine.core.deformation.deformer import MAX_REFINE, WarmStart
from engine.core.deformation.frames import vertex_normals
from engine.errors import ArgumentError, DeformError

#: Refinement of an interactive deform unless told otherwise: iterations within a time budget.
INTERACTIVE_REFINE = "auto"
#: Warm-started refinement iterations per frame of a job unless told otherwise.
JOB_REFINE = OFFLINE_REFINE
#: Time an ``"auto"`` request's deform (solve and iterations) aims at unless told otherwise
#: (the declared default of ``refine_budget_ms``, at most 1000 ms as it runs on the request loop),
#: ms; a target on the move gets at most :data:`MOVING_SOLVES` bare solves of it.
REFINE_BUDGET_MS = 10.0
#: A moving target's ``"auto"`` request aims at this many times the mesh's bare solve (its
#: first, cold request's), at least one iteration: one warm iteration a frame tracks a drag as
#: well as five (SMPL hand raised 30 cm: every frame's strain 0.27 either way, E/E30 1.002
#: against 1.000 once held) at 1.8 bare solves against 6.9 (bench/posing.py --live); the held
#: target (sent again, or ``settle``) gets the whole budget to converge.
MOVING_SOLVES = 2.5
#: Most iterations one ``"auto"`` request takes, whatever its budget.
MAX_AUTO_ITERATIONS = 30
#: An ``"auto"`` refinement whose last iteration lowered its energy by less than this fraction
#: has converged: the same target sent again returns the same shape without iterating.
CONVERGED = 1e-4


def quality(settings, args, job, deformer=None, mesh=None, bare=None, volume=False):
    """``{"refine", "volume"}`` for a request ``args`` (a job or not) on a mesh with ``settings``;
    ``volume`` is the command's own default (a retarget keeps the volume unless told not to).

    ``refine`` is an integer, or ``"auto"`` for an interactive request (a job's ``"auto"`` is
    :data:`JOB_REFINE`). A ``deformer`` over its factor budget (``Deformer.over_budget``:
    meshes of millions of vertices) cannot refine: its jobs and ``"auto"`` requests then get
    ``refine`` 0, and a request that asks for a number of iterations is refused with
    ``refine_too_large`` before any job starts. The same holds for a ``mesh`` (default the
    deformer's) with vertices that have no normal, with ``refine_no_normal`` (the contract of
    ``docs/protocol.md``): the refinement's inner-diameter ray cast
    (:func:`engine.core.deformation.thickness.inner_diameter`) sends a ray along each vertex normal, and
    the normal of a vertex no face uses (or whose faces cancel, a sheet folded flat onto
    itself) is zero. Such a ray no longer hangs the cast (:func:`engine.core.geometry.raycast.first_hits`
    gives it no hit), so this refusal is the protocol's choice, not a guard against a hang.
    The normals are computed (one compiled pass) only when refining, and not at all when
    ``bare`` gives those vertices' ids.
    """
    stored = settings.get("deform", {})
    given = {k: args.values[k] for k in ("refine", "volume") if args.values.get(k) is not None}
    options = {"refine": INTERACTIVE_REFINE if not job else JOB_REFINE, "volume": volume, **stored, **given}
    refine = options["refine"]
    if refine == "auto":
        refine = JOB_REFINE if job else "auto"
    else:
        refine = checks.scalar(refine, "'refine'", ArgumentError, "bad_refine", integer=True, minimum=0,
                               maximum=MAX_REFINE)
    if not isinstance(options["volume"], bool):
        raise ArgumentError(f"'volume' must be true or false, got {checks.show(options['volume'])}")
    asked = "refine" in given and given["refine"] != "auto"   # a number of iterations: refused, not lowered
    if refine and deformer is not None and deformer.over_budget:
        if asked:
            raise DeformError(f"this mesh's deformer is over its factor budget "
                              f"({deformer.max_factor_bytes / 1e9:.2f} GB) and cannot refine: use refine 0",
                              code="refine_too_large")
        refine = 0
    mesh = deformer.mesh if mesh is None and deformer is not None else mesh
    if bare is None:
        bare = without_normal(mesh) if refine and mesh is not None else ()
    if refine and len(bare):
        if asked:
            raise DeformError(f"this mesh has {len(bare)} vertices without a normal (e.g. {bare[0]}: no face uses "
                              "it, or its faces cancel) and cannot refine: use refine 0, or remove them",
                              code="refine_no_normal", vertices=len(bare))
        refine = 0
    return {"refine": refine, "volume": options["volume"]}


def interactive(entry, args):
    """:func:`quality` of an interactive request on the mesh ``entry``
    (:class:`engine.server.state.MeshEntry`) with its ``refine_budget_ms`` as ``budget_ms``."""
    live = live_refinement(entry)
    if live.bare is None:
        live.bare = without_normal(entry.mesh)
    return {**quality(entry.settings, args, job=False, mesh=entry.mesh, bare=live.bare),
            "budget_ms": args["refine_budget_ms"]}


def live_deform(entry, transforms, shape, settle=False):
    """``(positions (n,3), quality)`` of an interactive request on the mesh ``entry`` with
    ``shape`` from :func:`interactive`, through the entry's :class:`LiveRefinement`."""
    return live_refinement(entry).deform(entry.deformer(), transforms, settle=settle, **shape)


def live_refinement(entry):
    """The :class:`LiveRefinement` of the mesh ``entry``, made on first use."""
    if entry.live is None:
        entry.live = LiveRefinement()
    return entry.live


def without_normal(mesh):
    """Ids ``(k,) int`` of the vertices of ``mesh`` whose area-weighted normal is zero."""
    N = vertex_normals(mesh.vertices, mesh.faces, mesh.n_vertices)
    return np.flatnonzero(~N.any(axis=1))


class LiveRefinement:
    """The interactive refinement of one mesh: where its next ``"auto"`` request starts.

    Each ``"auto"`` request runs as many warm-started iterations of the refinement as its
    budget fits, at the per-iteration cost measured on the requests before it (a moving
    target's budget at most :data:`MOVING_SOLVES` bare solves). A request
    whose handle transforms differ from the last one's starts from the last result
    extrapolated from the two before (:class:`engine.core.deformation.deformer.WarmStart`: a drag in motion
    is tracked); the same transforms sent again, a ``settle`` drag, or the second request,
    start from the last result moved only by the change of the smoothed mesh, so a held
    target's energy keeps falling to the refined pose; once an iteration lowers it by less
    than :data:`CONVERGED`, the same transforms return that shape as it is. Requests with a
    number of iterations start from scratch, as before, and end the warm start; a new handle
    layout is a new :class:`LiveRefinement` (:meth:`engine.server.state.MeshEntry.layout_changed`).

    Attributes
    ----------
    warm : engine.core.deformation.deformer.WarmStart
    stacked : (4H,3) float array or None
        The last ``"auto"`` request's transforms, stacked (:meth:`Deformer.stack`).
    positions : (n,3) float array or None
        Its result.
    energy : float or None
        Its refinement energy (after its last evaluated iteration).
    converged : bool
    per_iteration : float or None
        Measured seconds of a request divided by its iterations (an average over requests).
    solve_seconds : float or None
        The mesh's bare solve, measured on the last cold request.
    bare : (k,) int array or None
        The mesh's vertices without a normal (:func:`without_normal`), found once.
    """

    def __init__(self):
        self.per_iteration = self.solve_seconds = self.bare = None
        self.reset()

    def reset(self):
        """Forget the warm start (not the measured cost): the next ``"auto"`` request starts cold."""
        self.warm = WarmStart()
        self.stacked = self.positions = self.energy = None
        self.volume = self.converged = False

    def deform(self, deformer, transforms, refine=INTERACTIVE_REFINE, volume=False, budget_ms=REFINE_BUDGET_MS,
               settle=False):
        """``(positions (n,3), quality)`` of one interactive request.

        Parameters
        ----------
        deformer : engine.core.deformation.deformer.Deformer
        transforms : dict of str to (4,4) array_like
        refine : "auto" or int
            As :func:`quality` gives it.
        volume : bool
        budget_ms : float
            Time the ``"auto"`` deform aims at, ms (at least one iteration runs).
        settle : bool
            The target is held (a ``settle`` drag): converge, do not extrapolate.

        Returns
        -------
        positions : (n,3) float64 array
        quality : dict
            ``refine`` (as asked, ``"auto"`` or a number), ``volume``, ``iterations`` taken,
            ``converged`` (null for a number of iterations), ``warm``, ``energy`` (the
            refinement energy, null without refinement) and ``seconds`` of the deform.
        """
        if refine == "auto" and deformer.over_budget:
            refine = 0
        if refine != "auto":
            self.reset()
            P = deformer.deform(transforms, refine=refine, volume=volume, warm=self.warm)
            stats = self.warm.stats
            energy = stats.get("energy")
            return P, {"refine": refine, "volume": volume, "iterations": stats["iterations"], "converged": None,
                       "warm": False, "energy": float(energy[-1]) if energy else None, "seconds": stats["seconds"]}
        stacked = deformer.stack(transforms)
        started = self.stacked is not None and self.volume == volume
        same = started and np.array_equal(stacked, self.stacked)
        if same and self.converged:
            return self.positions, {"refine": "auto", "volume": volume, "iterations": 0, "converged": True,
                                    "warm": True, "energy": self.energy, "seconds": 0.0}
        history = self.warm
        if not started:
            history.clear()
        elif same or settle or len(history.frames) < 2:
            # no step to extrapolate: the last result moved by the smoothed mesh's change (one
            # frame alone would start the free vertices where they were, the handles jumping)
            history.frames, history.smooth = history.frames[-1:] * 2, history.smooth[-1:] * 2
        deformer.prepare_refinement()   # built once, outside the measured cost
        moving = started and not (same or settle)
        if moving and self.solve_seconds is not None:
            budget_ms = min(budget_ms, 1e3 * MOVING_SOLVES * self.solve_seconds)
        iterations = 1 if self.per_iteration is None else int(
            np.clip(1e-3 * budget_ms // self.per_iteration, 1, MAX_AUTO_ITERATIONS))
        try:   # a bad result must not become the next request's start
            P = checks.finite_positions(deformer.deform(transforms, refine=iterations, volume=volume, warm=history),
                                        "the refined mesh")
        except np.linalg.LinAlgError as exc:   # Anderson's least squares on overflowing iterates
            self.reset()
            raise DeformError("the refinement overflowed: a transform moves too far",
                              code="deform_non_finite") from exc
        except DeformError:
            self.reset()
            raise
        stats = history.stats
        if "solve_seconds" in stats:
            self.solve_seconds = stats["solve_seconds"]
        cost = stats["seconds"] / max(stats["iterations"], 1)
        self.per_iteration = cost if self.per_iteration is None else 0.5 * (self.per_iteration + cost)
        energies = ([self.energy] if started and (same or settle) else []) + list(stats["energy"])
        self.converged = len(energies) > 1 and energies[-2] - energies[-1] <= CONVERGED * energies[-2]
        self.stacked, self.positions, self.volume, self.energy = stacked, P, volume, float(energies[-1])
        return P, {"refine": "auto", "volume": volume, "iterations": stats["iterations"],
                   "converged": bool(self.converged), "warm": bool(stats["warm"]), "energy": self.energy,
                   "seconds": stats["seconds"]}
