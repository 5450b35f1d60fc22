"""Rotation-invariant Laplacian editing (the paper's section 2): precompute once, deform per frame.

With handle constraints ``w_i v_i = w_i c_i`` stacked under the Laplacian (eq. 2), the
least-squares positions are (eq. 3)::

    P = A^-1 (L^T D + S^T W^2 C),     A = L~^T L~ = L^T L + S^T W^2 S.

Split ``P = P_s + A^-1 L^T D`` where ``P_s = A^-1 S^T W^2 C`` is the smoothed mesh (the
solve with ``D = 0``). Each target ``c_i = M_h [v_i; 1]`` is linear in its handle's matrix,
so ``P_s = B @ M`` with a precomputed basis ``B`` ``(n, 4H)`` and the stacked matrices ``M``
``(4H, 3)``: one dense product. The rest differential coordinates ``L V`` are stored in
frames of the rest smoothed mesh and re-expressed in frames of the deformed smoothed mesh,
which leaves a single 3-column sparse back-substitution per frame.

Beyond the paper (issue 19), ``deform(transforms, refine=k, volume=...)``:

- ``carrier="blend"`` takes each vertex's rotation from a blend of the handle rotations
  (:mod:`engine.core.poses.blend`) instead of frames of the smoothed mesh, which collapses free parts.
- ``refine=k`` runs up to ``k`` local/global iterations of :mod:`engine.core.deformation.refine` (rotation-fitted
  detail plus ARAP spokes, bending stiffness set by ``solidity``) on a second factorisation
  computed once, on first use or by :meth:`Deformer.prepare_refinement`. ``warm=True`` starts
  from the previous refined call, extrapolated from the last two (corrected by the change in
  the handles' motion), which is what animations want: one or two iterations per frame then
  track the converged pose.
- ``volume=True`` restores the enclosed volume (an open mesh's boundary loops capped,
  :mod:`engine.core.deformation.volume`).
- ``rigidity="calibrated"`` (the default) makes a painted weight ``w`` mean that fraction of
  rigidity at any resolution (:mod:`engine.core.deformation.rigidity`); ``"paint"`` is the paper's raw
  constraint weights. The refined path always calibrates.

Many shells (issue 27): a shell (connected component) with no handle vertex leaves eq. (3)
singular. Characters are made of many (eyes, teeth, hair, clothing layers, shoes, rigid
segments, props), so by default (:mod:`engine.core.geometry.shells`) shells that touch at rest get glue
edges: extra Laplacian neighbours (and refinement spokes) between a vertex and the nearest
corner of the other shell's nearest triangle. ``L V`` includes them, so the rest pose and
rigid motions stay exact, and the solve treats touching shells as one surface. Glued-on
shells without a handle of their own turn their detail with the handle-rotation blend
(:mod:`engine.core.poses.blend`) rather than frames of their smoothed mesh, which collapses toward
the glue. A group of shells still without a handle is held at rest in the system and, after
every solve (refined, volume-kept or smoothed alike), bound to the nearest solved surface:
rigidly (best-fit rotation of its anchor points and triangle frames) or, for a large layer
close to the body, vertex by vertex in the frames of the nearest triangles. All bindings are
found in ``__init__``; per frame they cost gathers and a batched 3x3 SVD, linear in the
bound vertices. ``pin_unconstrained=True`` pins shells without a handle at rest instead.

Memory (issue 15): the least-squares factor of ``L^T L + W^2`` holds about 180 non-zeros a
vertex on a regular mesh (3.7 GB at 2M vertices). ``system="auto"`` first analyses it
symbolically (:class:`engine.core.deformation.linsolve.Analysis`) and, when it would take more than
``max_factor_bytes``, solves the Poisson form of :mod:`engine.core.deformation.systems` instead: a quarter
to a third of the fill, the same handles and rotated differential coordinates, but a
membrane-like smoothed mesh that does not carry a handle's rotation into its surroundings.
On the armadillo quality scene (43k vertices, a hand lowered 70 degrees; RMS displacement
5.4% of the bounding-box diagonal) the Poisson result is RMS 3.7% and at most 7.7% of the
diagonal away from least squares, with 1.4x the mean edge strain and 1.8x the ARAP energy;
handles stay within 3e-5 of the diagonal of their targets (bench/systems.py, bench/RESULTS.md).
"""

import logging
import time
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from threadpoolctl import ThreadpoolController

from engine.core import checks
from engine.core.deformation import systems
from engine.core.deformation.cores import each, worth_splitting
from engine.core.poses.blend import RotationBlend
from engine.core.poses.constraints import Constraints
from engine.errors import ArgumentError, DeformError, HandleError
from engine.core.deformation.frames import FrameBuilder, to_local
from engine.core.deformation.laplacian import laplacian as build_laplacian
from engine.core.deformation.linsolve import Analysis
from engine.core.deformation.quality import EdgeLengths
from engine.core.geometry.mesh import Mesh
from engine.core.deformation.refine import Refiner
from engine.core.deformation.rigidity import calibrated
from engine.core.poses.rotations import extrapolate
from engine.core.geometry.shells import Shells
from engine.core.deformation.thickness import inner_diameter, solidity as solidity_field
from engine.core.deformation.strainlimit import StrainLimiter
from engine.core.deformation.volume import VolumeKeeper

CARRIERS = ("smooth", "blend")
#: Most refinement iterations one deform may ask for (a cold deform converges in about 30).
MAX_REFINE = 500
#: A warm start repeats the detail's last step unless it is over this many times the step
#: before (:class:`WarmStart`): repeating a jump overshoots (Mannequin retargeting a BVH walk
#: whose first frame is a T-pose: the third frame's strain 0.84 at the hands, 0.40 without).
JUMP = 3.0
#: A warm-started frame whose largest edge strain ``|l / l_rest - 1|`` rose by more than this
#: over the frame before is solved again from scratch with :data:`RESTART_REFINE` iterations,
#: and the lower-energy result is kept (:meth:`Deformer._refined`): two iterations from the
#: last frame can settle in a fold that a cold solve does not reach (Mannequin retargeting
#: CMU 131's start-walk-stop: the tiny edges behind a swinging ankle collapsed to 7 % for
#: 13 frames, strain 0.93, where a cold solve of the same frame gives 0.07 there).
RESTART_RISE = 0.05
#: Restarts a clip may take, per warm frame (and one more): a clip strained all along jitters by
#: more than the rise from frame to frame, and solving each such frame again cold cost 5x the
#: time (a Bandai-Namco walk on the Mannequin: 55 restarts in 156 frames, 16 frames a second);
#: CMU 131's folds take about one in 13 frames.
RESTART_SHARE = 0.1
#: ... but a warm frame that tears an edge (strain over this: twice its rest length) where the
#: frame before did not is solved again cold whatever the budget: an outside SWAT's trousers,
#: glued to its body, settled in folds that took its budget early in a walk, then tore at the
#: crotch (2.6) for 7 frames (4-step walk 2.21 -> 0.296 after the strain limit, 11 restarts in
#: 58 frames instead of 7, the walk 1.15 -> 1.24 s). A clip strained past it all along keeps
#: its budget.
TORN = 1.0
#: Iterations of such a restart, as many as a cold deform takes to converge.
RESTART_REFINE = 30
RIGIDITY = ("paint", "calibrated")
#: The default ``max_factor_bytes``: keeps a whole build at 2M vertices under 4 GB (the
#: least-squares factor fits up to about 1.2M vertices on a regular mesh).
MAX_FACTOR_BYTES = 2.5e9

log = logging.getLogger(__name__)


class Deformer:
    """Laplacian deformer for one mesh and one handle layout.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
    handles : sequence of engine.core.rigging.handles.Handle
        Names must be unique. Vertices may belong to several handles.
    laplacian : {"umbrella", "cotangent"}
        Weights of the Laplacian; the paper uses the umbrella operator (eq. 1).
    rotation_invariant : bool
        Rotate the differential coordinates with the smoothed-mesh frames (the paper's
        method). ``False`` keeps them fixed, which is only useful as a comparison.
    pin_unconstrained : bool
        A shell (connected component) without any handle vertex cannot be solved on its own.
        By default shells that touch are glued into one surface and every group of shells
        still without a handle follows the nearest solved surface (:mod:`engine.core.geometry.shells`);
        ``True`` pins shells without a handle at rest, unglued, instead. Handles that name
        their parents (:attr:`engine.core.rigging.handles.Handle.parent`) keep two segments
        held by handles that are no kin from being glued. A mesh with no
        handle at all raises ``unconstrained_component`` unless pinned. Unreferenced
        (isolated) vertices are always pinned at rest.
    solver : {"cholmod", "cholespy", "scipy"}, optional
        Force a factorisation backend (see :mod:`engine.core.deformation.linsolve`).
    carrier : {"smooth", "blend"}
        Where ``refine=0`` takes vertex rotations from: frames of the smoothed mesh (the
        paper) or the blend of handle rotations (:mod:`engine.core.poses.blend`).
    rigidity : {"calibrated", "paint"}
        ``"paint"`` uses painted weights as constraint weights (the paper, resolution
        dependent); ``"calibrated"`` maps them to weights that give that rigidity.
    solidity : "auto", float or (n,) float array
        Bending stiffness of the refinement as a fraction of the local inner diameter
        (:mod:`engine.core.deformation.refine`, :mod:`engine.core.deformation.thickness`): 0.1 behaves like skin (close to
        ARAP, joints fold; tubes flatten and kink under large bends), 1 like solid rubber
        (limbs bend evenly and stay round, joints cost more ARAP energy). ``"auto"`` is solid
        where the inner diameter is uniform (limbs, tubes) and skin where it changes.
    system : {"auto", "least_squares", "poisson"}
        The linear system of :mod:`engine.core.deformation.systems`: the paper's least squares, the
        lower-fill Poisson form, or (``"auto"``) least squares unless its factor would take
        more than ``max_factor_bytes``, then Poisson with a logged warning.
    max_factor_bytes : float
        The factor budget of ``system="auto"``, bytes (estimated by the symbolic analysis).

    Attributes
    ----------
    system : str
        The system in use, ``"least_squares"`` or ``"poisson"``.
    factor_bytes : float
        Estimated size of its factor, bytes.
    over_budget : bool
        ``system="auto"`` found the least-squares factor over ``max_factor_bytes`` and fell
        back to Poisson. The refinement factors a system of the same fill, so ``refine > 0``
        then raises ``refine_too_large`` (as it does whenever that factor is over budget).
    last_stats : dict
        Of the last :meth:`deform`: ``system``, ``refine``, ``warm``, ``iterations``, ``seconds``, and
        when refined ``energy`` (the refinement energy, non-increasing) and ``rejected``
        (Anderson steps undone), and when refined from a cold start ``solve_seconds`` (its
        bare solve's); ``volume_offset`` (mesh units) with ``volume=True``.

    Examples
    --------
    >>> d = Deformer(mesh, [foot, hand])                       # doctest: +SKIP
    >>> P = d.deform({"left_foot": M})                         # doctest: +SKIP
    >>> P = d.deform({"left_foot": M}, refine=30)              # doctest: +SKIP
    >>> for M in track:                                        # doctest: +SKIP
    ...     P = d.deform({"left_foot": M}, refine=1, warm=True)
    """

    def __init__(self, mesh, handles, laplacian="umbrella", rotation_invariant=True,
                 pin_unconstrained=False, solver=None, carrier="smooth", rigidity="calibrated",
                 solidity="auto", system="auto", max_factor_bytes=MAX_FACTOR_BYTES):
        start = time.perf_counter()
        self.mesh = mesh
        self.handles = list(handles)
        self.rotation_invariant = rotation_invariant
        self.carrier = _choice(carrier, CARRIERS, "carrier")
        calibrate = _choice(rigidity, RIGIDITY, "rigidity") == "calibrated"
        kind = _choice(system, ("auto",) + systems.SYSTEMS, "system")
        budget = checks.scalar(max_factor_bytes, "max_factor_bytes", ArgumentError, code="bad_max_factor_bytes",
                               positive=True)
        self.solidity = solidity
        self.max_factor_bytes = budget
        self.over_budget = False
        self._solver = solver
        self._index = _handle_index(self.handles, mesh.n_vertices)
        V, n = mesh.vertices, mesh.n_vertices
        self.centers = {h.name: h.center_in(V) for h in self.handles}

        self._constraints = c = Constraints(self.handles, V)
        self._shells = shells = Shells(mesh, c.weight2 > 0, pin_unconstrained, *_kinship(self.handles, n))
        self._L = L = build_laplacian(mesh, laplacian, shells.glue)
        pinned = shells.held.astype(np.float64)
        self._rigid = c.rigid | (pinned > 0)
        self._pinned = pinned
        free = np.where(c.rigid, c.weight2, 0.0) + pinned  # the semi-rigid vertices unconstrained
        self._system, A, stiffness_diagonal, analysis = self._analysed_system(kind, budget, free)
        scale = self._system.constraint_scale
        weight2 = scale * c.weight2
        semi = np.flatnonzero(~self._rigid & (c.weight2 > 0)) if calibrate else []
        if len(semi):
            weight2[semi] = calibrated(analysis.factorize(A).solve, n, semi, c.paint[semi])
        diagonal = weight2 + scale * pinned
        if not np.array_equal(diagonal, scale * free):
            A.setdiag(stiffness_diagonal + diagonal)  # in place: every diagonal entry is stored
        self._factor = analysis.factorize(A)
        self.factor_bytes = analysis.bytes
        del A, analysis
        solved = self._factor.solve(np.hstack([c.rhs(weight2), (scale * pinned)[:, None] * V]))
        self._basis = np.ascontiguousarray(solved[:, :-3])   # (n, 4H)
        self._pinned_part = np.ascontiguousarray(solved[:, -3:])  # (n, 3)
        del solved
        self._blas = _blas_controller()  # found once here, not in the first frame

        rest_smooth = self.smooth({})
        self._frames = FrameBuilder(mesh.faces, n, rest_smooth)
        self._delta = self._system.delta
        self._blend = RotationBlend(self._basis[:, 3::4])
        self._carried_blend = RotationBlend(self._basis[shells.carried, 3::4])
        if rotation_invariant:
            self._local = to_local(self._delta, self._frames.frames(rest_smooth))
        else:
            self._fixed_detail = self._factor.solve(self._system.detail(self._delta))
        self._refiner = self._volume = self._inner = self._limiter = None
        self._warm = WarmStart()     # the history of deform(..., warm=True)
        self._edges = None   # the mesh's EdgeLengths (_edge_lengths), on first use
        self.last_stats = {}
        self.precompute_seconds = time.perf_counter() - start
        log.info("deformer for %s: %d vertices, %d handles, %s, %s (%.2f GB factor), %.3f s", mesh.name or "mesh",
                 n, len(self.handles), self.system, self._factor.backend, self.factor_bytes / 1e9,
                 self.precompute_seconds)

    @property
    def system(self):
        """The linear system in use: ``"least_squares"`` or ``"poisson"`` (:mod:`engine.core.deformation.systems`)."""
        return self._system.name

    @property
    def backend(self):
        """Name of the sparse factorisation library in use."""
        return self._factor.backend

    @property
    def shells(self):
        """How the mesh's shells are glued and bound (:class:`engine.core.geometry.shells.Shells`)."""
        return self._shells

    @property
    def handle_names(self):
        return [h.name for h in self.handles]

    def deform(self, transforms, refine=0, volume=False, warm=False):
        """Deformed positions for handle transforms.

        Parameters
        ----------
        transforms : dict of str to (4,4) array_like
            Affine matrix per handle name, mapping rest positions to deformed positions;
            handles not named stay at rest.
        refine : int
            At most this many local/global iterations of :mod:`engine.core.deformation.refine` (0: the
            paper's method alone, with ``carrier``). A cold start begins at the
            rotation-blend solve; iterations stop early once the energy stalls. About 30
            converge a cold deform; 1 or 2 per frame suffice with ``warm``.
        volume : bool
            Restore the rest enclosed volume (an open mesh's holes capped, :mod:`engine.core.deformation.volume`).
        warm : bool or WarmStart
            With ``refine``, start from the previous refined call, extrapolated from the
            last two, instead of from scratch: the animation path. ``True`` uses the
            deformer's own history; a :class:`WarmStart` keeps one animation's (so several
            animations, or threads, can share a deformer).

        Returns
        -------
        (n,3) float64 array
        """
        start = time.perf_counter()
        with self._blas.limit(limits=1, user_api="blas"):
            stacked = self.stack(transforms)
            refine = checks.scalar(refine, "refine", DeformError, "bad_refine", integer=True, minimum=0,
                                   maximum=MAX_REFINE)
            stats = {"refine": refine, "warm": False, "iterations": 0}
            history = warm if isinstance(warm, WarmStart) else self._warm
            if warm is False:   # a cold refined call starts the deformer's own history
                history.clear()
            if refine > 0:
                P, stats = self._refined(stacked, refine, history)
            else:
                P = self._solve(stacked, self.carrier)
            if volume:
                P, stats["volume_offset"] = self._volume_keeper().correct(P)
                if refine > 0:
                    history.frames[-1] = (P, history.frames[-1][1])
            self._carry(P)
        stats["system"] = self.system
        stats["seconds"] = time.perf_counter() - start
        self.last_stats = history.stats = stats   # a WarmStart's own: jobs may share the deformer
        return P

    def keep_volume(self, positions):
        """``positions (n,3)`` of a deform moved along their normals so the mesh encloses its
        rest volume (as ``deform(..., volume=True)`` does, :mod:`engine.core.deformation.volume`),
        the rigid pieces and the shells that follow carried again: a clip's frames chosen
        without the volume keeper, kept after.

        Returns
        -------
        (n,3) float64 array, and the offset scale applied (mesh units)."""
        with self._blas.limit(limits=1, user_api="blas"):
            P, offset = self._volume_keeper().correct(positions)
            return self._carry(P), offset

    def keep_volumes(self, frames, check=None, done=None):
        """Every frame of ``frames (N,n,3)`` kept at the rest volume as :meth:`keep_volume`
        keeps one, in place, two at a time on two cores (:func:`engine.core.deformation.cores.each`).
        ``check()`` runs before every frame (a cancel check may raise), ``done(count)`` in this
        thread as frames are done (progress)."""
        self._volume_keeper()   # built now, before two threads would each build it

        def keep(f):
            if check is not None:
                check()
            frames[f] = self.keep_volume(frames[f])[0]

        each(range(len(frames)), keep, done, split=worth_splitting(self.mesh.n_vertices))

    def limit_strain(self, positions, limit):
        """``positions (n,3)`` of a deform with the few edges left past ``limit`` (largest
        ``|l / l_rest - 1|``) brought within it by small moves of the free vertices about
        them (:mod:`engine.core.deformation.strainlimit`), the rigid pieces and the shells that
        follow carried again; unchanged where that would not lower the largest strain
        invisibly.

        Returns
        -------
        (n,3) float64 array, and whether it was changed."""
        limiter = self._limiter     # one read: threads may share the deformer
        if limiter is None or limiter.limit != limit:
            limiter = StrainLimiter(self.mesh, self._mobility(), limit, self._edge_lengths())
            self._limiter = limiter
        P, moved = limiter.apply(positions)
        return (self._carry(P) if moved else P), moved

    def _carry(self, P):
        """``P (n,3)`` with the rigid pieces and then the shells without a handle moved as
        the solved surface carries them, in place."""
        if self._shells.pieces is not None:   # before the binding, which may anchor on them
            self._shells.pieces.apply(P)
        return self._follow(P)

    def warm_start(self, positions, quaternions, transforms, restart=False):
        """A :class:`WarmStart` whose last frame is ``positions (n,3)`` with the refinement's
        ``quaternions (n,4)`` (a :attr:`WarmStart.last`), deformed by ``transforms``: a clip's
        frames solved again from one kept earlier start warm, not cold."""
        history = WarmStart(restart)
        history.frames = [(np.asarray(positions, dtype=np.float64), np.asarray(quaternions, dtype=np.float64))]
        with self._blas.limit(limits=1, user_api="blas"):
            history.smooth = [self._basis @ self.stack(transforms)]
        return history

    def prepare_refinement(self):
        """Build the refinement (second factorisation, inner diameters) now, not on first use.

        Semi-rigid vertices are calibrated against the refinement's own stiffness, which
        costs one more solve and factorisation here."""
        if self._refiner is None:
            if self.over_budget:
                raise DeformError(f"refinement would factor a system as large as the least-squares one, over "
                                  f"max_factor_bytes ({self.max_factor_bytes / 1e9:.2f} GB): deform with refine=0",
                                  code="refine_too_large")
            d = self._diameter()
            solid = solidity_field(self.mesh, d) if isinstance(self.solidity, str) else self.solidity
            thickness = np.asarray(solid, dtype=np.float64) * d
            refiner = Refiner(self.mesh, self._L, self._rigid, thickness, self._shells.glue, solver=self._solver,
                              max_factor_bytes=self.max_factor_bytes)
            free = refiner.free
            semi = np.flatnonzero(self._constraints.weight2[free] > 0)
            if len(semi):
                omega2 = np.zeros(self.mesh.n_vertices)
                omega2[free[semi]] = calibrated(refiner.solve_free, len(free), semi,
                                                self._constraints.paint[free[semi]])
                refiner.set_soft(omega2)
            self._targets = self._constraints.targets()
            self._pinned_targets = self._pinned[:, None] * self.mesh.vertices
            self._refiner = refiner
        return self._refiner

    def smooth(self, transforms):
        """The smoothed mesh ``(n,3)``: eq. (3) with ``D = 0``, by one dense product (shells
        without a handle follow it)."""
        return self._follow(self._basis @ self.stack(transforms) + self._pinned_part)

    def stack(self, transforms):
        """Transforms as the ``(4H,3)`` stack of ``M_h[:3,:]^T`` blocks, checked.

        Raises
        ------
        DeformError
            ``unknown_handle``, ``bad_transform``, ``transform_non_finite`` or
            ``transform_not_affine``.
        """
        stacked = np.tile(np.eye(4, 3), (len(self.handles), 1))
        for name, M in transforms.items():
            k = self._index.get(name)
            if k is None:
                raise DeformError(f"no handle named '{name}'; handles are {self.handle_names}",
                                  code="unknown_handle")
            stacked[4 * k:4 * k + 4] = checked_matrix(M, name)[:3, :].T
        return stacked

    def _follow(self, P):
        """``P`` ``(n,3)`` with the rows of shells without a handle bound to the solved
        surface (:class:`engine.core.geometry.shells.Binding`), in place."""
        if self._shells.binding is not None:
            self._shells.binding.apply(P)
        return P

    def _solve(self, stacked, carrier, moved=None, quats=None):
        """The paper's solve (eq. 3) with rotations from ``carrier``; ``moved`` is ``basis @
        stacked`` and ``quats`` ``(n,4)`` the blend's quaternions when the caller has them already."""
        smooth = (self._basis @ stacked if moved is None else moved) + self._pinned_part
        if not self.rotation_invariant:
            return smooth + self._fixed_detail
        if carrier == "blend":
            delta = self._blend.rotate(self._delta, self._blend.quaternions(stacked) if quats is None else quats)
        else:
            delta = self._frames.rotate(self._local, smooth)
            carried = self._shells.carried
            if len(carried):   # shells glued on without a handle: their smoothed frames are noise
                blend = self._carried_blend
                delta[carried] = blend.rotate(self._delta[carried], blend.quaternions(stacked))
        return smooth + self._factor.solve(self._system.detail(delta))

    def _refined(self, stacked, iterations, history):
        refiner = self.prepare_refinement()
        targets = self._targets @ stacked + self._pinned_targets
        smooth = self._basis @ stacked   # the pinned part is left out: it cancels in differences
        warm = bool(history.frames)
        if warm:
            P, quats = (np.array(x) for x in history.frames[-1])
            P += smooth - history.smooth[-1]   # the last result moved by the smoothed mesh's change
            if len(history.frames) == 2:
                # and by the detail's last step again (so feet planting or lifting turn at
                # once), unless that step jumped: over JUMP times the one before it
                (P0, q0), (P1, q1) = history.frames
                s0, s1 = history.smooth
                step = (P1 - s1) - (P0 - s0)
                size = float(np.abs(step).max())
                if history.step is not None and size <= JUMP * history.step:
                    P += step
                    extrapolate(q0, q1, quats)
                history.step = size
            stats = refiner.run(P, quats, targets, iterations)
            strain = self._largest_strain(P) if history.restart else None
            history.warm_frames += 1
            if strain is not None and history.strain is not None and strain > history.strain + RESTART_RISE \
                    and (history.restarts < 1 + RESTART_SHARE * history.warm_frames or strain > TORN >= history.strain):
                history.restarts += 1
                P2, quats2, stats2 = self._cold_refined(stacked, smooth, targets, RESTART_REFINE)
                if refiner.energy(P2, quats2, targets) < refiner.energy(P, quats, targets):
                    P, quats, stats, strain = P2, quats2, {**stats2, "restarted": True}, self._largest_strain(P2)
                    iterations, warm = RESTART_REFINE, False
                    history.clear(keep_budget=True)
                stats["restart_tried"] = True
        else:
            P, quats, stats = self._cold_refined(stacked, smooth, targets, iterations)
            strain = self._largest_strain(P) if history.restart else None
        if strain is not None and np.isfinite(strain):
            history.strain = strain
        history.frames = history.frames[-1:] + [(P, quats)]
        history.smooth = history.smooth[-1:] + [smooth]
        return P, {"refine": iterations, "warm": warm, **stats}

    def _cold_refined(self, stacked, smooth, targets, iterations):
        """``(P (n,3), quats (n,4), stats)`` refined from the rotation-blend solve, not a warm start."""
        solving = time.perf_counter()
        quats = self._blend.quaternions(stacked)
        P = self._solve(stacked, "blend", smooth, quats)
        solved = time.perf_counter() - solving
        stats = self._refiner.run(P, quats, targets, iterations, cold=True)
        return P, quats, {**stats, "solve_seconds": solved}   # the cold start's bare solve

    def _largest_strain(self, P):
        """The largest ``|l / l_rest - 1|`` over the mesh's edges at positions ``P (n,3)``."""
        return float(self._edge_lengths().strains(P).max(initial=0.0))

    def _edge_lengths(self):
        """The mesh's :class:`EdgeLengths`, built on first use."""
        if self._edges is None:   # built whole, then set once: threads may share the deformer
            self._edges = EdgeLengths(self.mesh)
        return self._edges

    def _mobility(self):
        """``(n,)`` how freely each vertex may move after a solve: 0 on rigid vertices, ``1 - w``
        on painted ones (the volume keeper's and the strain limiter's)."""
        return np.where(self._rigid, 0.0, 1.0 - self._constraints.paint)

    def _volume_keeper(self):
        if self._volume is None:
            self._volume = VolumeKeeper(self.mesh, self._mobility(), 0.5 * np.median(self._diameter()))
        return self._volume

    def _diameter(self):
        """Inner diameter per vertex (:mod:`engine.core.deformation.thickness`), computed once. It is cast
        from the referenced vertices only (an unreferenced vertex has no normal, so no ray, and
        would otherwise count in the diffusion radius' median); unreferenced ones take the median."""
        if self._inner is None:
            mesh = self.mesh
            used = np.unique(mesh.faces)
            if len(used) == mesh.n_vertices:
                self._inner = inner_diameter(mesh)
            else:
                index = np.zeros(mesh.n_vertices, dtype=np.int64)
                index[used] = np.arange(len(used))
                inner = inner_diameter(Mesh(mesh.vertices[used], index[mesh.faces], name=mesh.name))
                self._inner = np.full(mesh.n_vertices, np.median(inner))
                self._inner[used] = inner
        return self._inner

    def _analysed_system(self, kind, budget, diagonal):
        """The system of ``kind`` (``"auto"``: least squares within ``budget`` bytes, else
        Poisson) as :meth:`_analysed` returns it."""
        if kind != "auto":
            return self._analysed(kind, diagonal)
        least = self._analysed("least_squares", diagonal, budget)
        name = self.mesh.name or "mesh"
        if least[3].bytes <= budget:
            return least
        log.warning("%s: the least-squares factor would take more than %.2f GB (max_factor_bytes %.2f GB): "
                    "solving the lower-fill Poisson form instead, without refinement", name, least[3].bytes / 1e9,
                    budget / 1e9)
        self.over_budget = True
        del least  # before the Poisson matrices exist
        poisson = self._analysed("poisson", diagonal)
        if poisson[3].bytes > budget:
            log.warning("%s: even the Poisson factor takes %.2f GB, over max_factor_bytes %.2f GB",
                        name, poisson[3].bytes / 1e9, budget / 1e9)
        return poisson

    def _analysed(self, kind, diagonal, limit=None):
        """``(system, A, stiffness diagonal (n,), Analysis of A)`` for system ``kind``, where
        ``A`` adds ``diagonal`` ``(n,)`` (the paper's weights, scaled to the system's) to the
        stiffness; the analysis counts at most ``limit`` bytes."""
        system, S = systems.build(kind, self._L, self.mesh.vertices, self._shells.degree)
        A = (S + sp.diags(system.constraint_scale * diagonal)).tocsc()
        stiffness_diagonal = S.diagonal()
        del S
        return system, A, stiffness_diagonal, Analysis(A, self._solver, limit=limit)


class WarmStart:
    """The last two refined results ``(positions (n,3), quaternions (n,4))`` of one animation
    and their smoothed meshes (``(n,3)``, without the pinned part), where its next
    :meth:`Deformer.deform` with ``warm`` starts: extrapolated, with the change in the
    smoothed mesh's step as a correction; a step over :data:`JUMP` times the one before it
    (a clip's T-posed first frame to its second) is not repeated. With ``restart`` (a clip's
    frames, not a drag's requests, whose strain rises as the user pulls), a frame whose largest
    edge strain rose by over :data:`RESTART_RISE` is solved again cold, as often as
    :data:`RESTART_SHARE` allows and always where it starts to tear (:data:`TORN`)
    (``stats["restart_tried"]``; ``stats["restarted"]``, ``warm`` false and ``refine``
    :data:`RESTART_REFINE` when that one was kept). ``stats`` is the ``last_stats`` of the last
    :meth:`Deformer.deform` that used it (another thread's deform may have replaced the
    deformer's own since)."""

    def __init__(self, restart=False):
        self.restart = restart
        self.stats = {}
        self.clear()

    @property
    def last(self):
        """``(positions (n,3), quaternions (n,4))`` of the last refined frame, or ``None``."""
        return self.frames[-1] if self.frames else None

    def clear(self, keep_budget=False):
        """Forget the frames (the next deform starts cold); ``keep_budget`` keeps the count of
        warm frames and restarts, as a restart does within one clip."""
        self.frames = []
        self.smooth = []
        self.step = None    # the size of the detail's last extrapolated step, mesh units
        self.strain = None  # the last frame's largest edge strain (RESTART_RISE)
        if not keep_budget:
            self.warm_frames = self.restarts = 0   # for the restarts' budget (RESTART_SHARE)


@lru_cache(maxsize=1)
def _blas_controller():
    """Threaded BLAS only slows the per-frame products (n x 4H by 4H x 3): they are too small
    to split, and on a busy machine spinning threads cost 50x. Limit it inside ``deform``."""
    return ThreadpoolController()


def _choice(value, options, what):
    if value not in options:
        raise ArgumentError(f"{what} must be one of {options}, got {value!r}", code=f"bad_{what}")
    return value


_AFFINE_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def checked_matrix(M, name="transform"):
    """``M`` as a ``(4,4)`` float64 affine matrix, or a coded :class:`DeformError`."""
    try:
        M = np.asarray(M, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DeformError(f"{name}: transform is not numeric", code="bad_transform") from exc
    if M.shape != (4, 4):
        raise DeformError(f"{name}: transform must be 4x4, got shape {M.shape}", code="bad_transform")
    if not np.isfinite(M).all():
        raise DeformError(f"{name}: transform has NaN or infinite entries", code="transform_non_finite")
    if np.abs(M[3] - _AFFINE_ROW).max() > 1e-9:   # np.allclose costs 30 us a call
        raise DeformError(f"{name}: the last row of a transform must be (0, 0, 0, 1), got {M[3].tolist()}",
                          code="transform_not_affine")
    return M


def _kinship(handles, n_vertices):
    """``(owner (n,), related (h,h))`` for :class:`engine.core.geometry.shells.Shells`: each
    vertex's handle (the last one listing it with a weight above zero, ``-1`` for none), and
    which handles may glue: any two unless both belong to a chain of parents
    (:attr:`engine.core.rigging.handles.Handle.parent`) and neither is the other's parent;
    ``(None, None)`` when no handle names a parent."""
    names = {h.name: k for k, h in enumerate(handles)}
    parent = np.array([names.get(h.parent, -1) for h in handles], dtype=np.int64)
    if not (parent >= 0).any():
        return None, None
    in_chain = parent >= 0
    in_chain[parent[parent >= 0]] = True
    k = np.arange(len(handles))
    related = ~(in_chain[:, None] & in_chain[None, :])
    related |= (parent[:, None] == k[None, :]) | (parent[None, :] == k[:, None]) | (k[:, None] == k[None, :])
    owner = np.full(n_vertices, -1, dtype=np.int64)
    for j, h in enumerate(handles):
        owner[h.vertices[h.weights > 0]] = j
    return owner, related


def _handle_index(handles, n_vertices):
    index = {}
    for k, h in enumerate(handles):
        if h.name in index:
            raise HandleError(f"two handles are named '{h.name}'", code="handle_duplicate_name")
        h.check_against(n_vertices)
        index[h.name] = k
    return index
