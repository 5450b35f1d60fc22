"""Drag-to-pose: find pose weights so that handle points reach targets (sections 4 and 4.1).

The energy of weights ``t`` is, with ``d`` the rest bounding-box diagonal::

    E(t) = sum_c |M_h(t) p_c - p'_c|^2 / d^2          (eq. 5, every constraint c)
         + w_sum           * sum_i |t_i|             (1) sum of weights
         + w_one_minus_sum * (1 - sum_i t_i)^2       (2) one minus sum of weights (default)
         + w_example       * min_i |t - e_i|^2        (3) distance to the nearest example pose
         + w_last          * |t - t_last|^2           (4) distance from the last solution

It is evaluated in handle space: only the constrained points are transformed, never the
mesh. Two choices beyond the paper keep a drag from moving what it must not:

- A pose whose steps move none of the constrained handles cannot help reach a target, so it
  is *held*: it keeps its weight from before the drag whatever the energy terms say (term (2)
  would otherwise pull it in to make the weights sum to one). :attr:`DragResult.moved` lists
  the poses the search was free to change.
- Weights are searched within ``bounds``, ``[0, 1]`` by default (between rest and the
  example); ``None`` is the paper's unbounded search. An unreachable target then ends at the
  nearest reachable pose within the bounds, with ``reached`` false and the remaining error.
- A *chain* drag (``poses``: the poses of a dragged limb, e.g. a rigged humanoid's, see
  :func:`chain_poses`) holds every other pose, searches its tiers in turn (a hand's arm first,
  the spine only when the arm alone cannot reach), blends in library order (the chain's
  parent-first sculpting order, the same from drag to drag), defaults to term (4) alone
  (:data:`CHAIN_ENERGY`) and follows each tier's coordinate passes with a few damped
  Gauss-Newton steps (:func:`_polish`): joint poses move a point along strongly coupled
  directions, along which coordinate passes crawl. A tier that stops short with poses at a
  bound has met a dead end (an ankle turned up to its limit to lift a toe, where the leg's
  fold reaches): those poses go back to their start weights, and the joining tier's poses get
  a pass of their own before all are searched together. The result is the tier's that came
  nearest.

The search is the paper's Hooke-Jeeves-style coordinate descent: poses ordered
greedily by how close each alone brings the constraints to their targets; per pose, the
weight is increased by a step that halves on failure down to a threshold, and decreased if
increasing never helped; then the next pose. The pass runs compiled
(:func:`engine.core.poses.kernels.search_pass`); with plugin energy terms (``extra_terms``) it runs as
:func:`batched_pass`, which makes the same choices while evaluating candidates in batches.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from engine.core.poses import kernels
from engine.core import checks
from engine.errors import PoseError

ENERGY_TERMS = ("sum", "one_minus_sum", "example", "last")
#: Term (2), the paper's recommendation, with a weight that leaves reachable targets reached.
DEFAULT_ENERGY = {"one_minus_sum": 1e-4}
MODES = ("step", "converge", "settle")
#: Weight bounds of a search unless told otherwise: from rest (0) to the example pose (1).
DEFAULT_BOUNDS = (0.0, 1.0)
#: Time budget of a ``"settle"`` search, milliseconds.
SETTLE_BUDGET_MS = 50.0
#: Damped Gauss-Newton iterations after each tier's coordinate passes of a chain drag, per mode.
POLISH_ITERATIONS = {"step": 8, "converge": 30, "settle": 30}
#: Finite-difference step of the polish's Jacobian, pose weight.
JACOBIAN_STEP = 1e-6
#: Default energy of a chain drag: term (4) alone, a little, so that joints the targets do not
#: need stay where they are (term (2) would turn them to make the weights sum to one).
CHAIN_ENERGY = {"last": 1e-5}
_UNSET = object()


@dataclass
class Constraint:
    """Drag a point of a handle to a target.

    Parameters
    ----------
    handle : str
    target : (3,) array_like
        Where the point should go, in mesh units.
    vertex : int, optional
        A vertex of the handle (constrained, weight > 0).
    point : (3,) array_like, optional
        A rest-space point, snapped to the handle's nearest constrained vertex; used when
        ``vertex`` is not given.
    """

    handle: str
    target: object
    vertex: int = None
    point: object = None


@dataclass
class DragResult:
    """Outcome of :meth:`DragSearch.solve`.

    ``weights`` maps pose name to weight; ``order`` is the blend order the weights were
    found for (pass both to ``PoseLibrary.blend``); ``errors`` ``(c,)`` are the distances of
    the constrained points from their targets in mesh units, ``error`` their maximum;
    ``reached`` says whether every constraint is within ``tolerance``; ``moved`` lists the
    poses the search could change (the others move no constrained handle and kept their
    weight); ``seconds`` is the search's wall time.
    """

    weights: dict
    order: list
    error: float
    errors: np.ndarray
    reached: bool
    tolerance: float
    energy: float
    passes: int
    evaluations: int
    points: np.ndarray = field(repr=False, default=None)
    moved: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def message(self):
        if self.reached:
            return f"reached all targets within {self.error:.3g}"
        return (f"target not reachable with these poses: the nearest reachable pose leaves a "
                f"point {self.error:.3g} away (tolerance {self.tolerance:.3g})")


class DragSearch:
    """Pose-space search for one pose library and mesh.

    Parameters
    ----------
    library : engine.core.poses.library.PoseLibrary
    rest_vertices : (n,3) float array
        Rest positions; constraints' points and the energy's scale come from them.
    handles : dict of str to engine.core.rigging.handles.Handle, or a sequence of Handle
    step : float
        Initial weight step of the line search.
    min_step : float
        The search on a pose stops once the step falls below this (one pass, ``"step"``).
    converge_min_step : float
        The same threshold for ``"converge"`` mode, finer, since offline time is cheap.
    bounds : (float, float), None or dict
        Default weight bounds of :meth:`solve` (:data:`DEFAULT_BOUNDS`); None is unbounded; a
        dict bounds each named pose on its own (see :meth:`solve`).
    tolerance : float
        A constraint counts as reached within ``tolerance * bbox diagonal``.
    """

    def __init__(self, library, rest_vertices, handles, step=0.5, min_step=1.0 / 256,
                 converge_min_step=1e-6, bounds=DEFAULT_BOUNDS, tolerance=1e-3):
        self.library = library
        self.rest = np.asarray(rest_vertices, dtype=np.float64)
        self.handles = handles if isinstance(handles, dict) else {h.name: h for h in handles}
        self.scale = float(np.linalg.norm(np.ptp(self.rest, axis=0))) or 1.0
        self.ladders = {mode: step * 0.5 ** np.arange(int(np.floor(np.log2(step / smallest))) + 1)
                        for mode, smallest in zip(MODES, (min_step, converge_min_step, converge_min_step))}
        self.bounds = _checked_bounds(bounds)
        self.tolerance = tolerance

    def resolve(self, constraints):
        """Constraints as ``(handle names (c,), rest points (c,3), targets (c,3))``, checked."""
        if not constraints:
            raise PoseError("a drag needs at least one constraint", code="constraint_missing")
        names, points, targets = [], [], []
        for c in constraints:
            handle = self.handles.get(c.handle)
            if handle is None:
                raise PoseError(f"no handle named '{c.handle}'; handles are {sorted(self.handles)}",
                                code="unknown_handle")
            target = np.asarray(c.target, dtype=np.float64) if c.target is not None else None
            if target is None or target.shape != (3,) or not np.isfinite(target).all():
                raise PoseError(f"constraint on '{c.handle}': target must be 3 finite numbers",
                                code="constraint_bad_target")
            names.append(c.handle)
            points.append(self.rest[self._constrained_vertex(handle, c)])
            targets.append(target)
        return names, np.array(points), np.array(targets)

    def solve(self, constraints, energy=None, mode="step", start=None, order=None, last=None,
              max_passes=100, extra_terms=(), bounds=_UNSET, budget_ms=SETTLE_BUDGET_MS, poses=None):
        """Find pose weights for ``constraints``.

        Parameters
        ----------
        constraints : list of Constraint
        energy : dict, optional
            Weights of the extra terms by name (``sum``, ``one_minus_sum``, ``example``,
            ``last``); default :data:`DEFAULT_ENERGY`, or :data:`CHAIN_ENERGY` with ``poses``.
            Missing terms are off.
        mode : {"step", "converge", "settle"}
            One coordinate pass (interactive, per move of the target), passes until nothing
            improves (offline), or passes until nothing improves or ``budget_ms`` runs out
            (when the target stops moving).
        start : dict, optional
            Warm start ``{pose: t}``; default all zero.
        order : list of str, optional
            Fixed blend order; default the greedy order (each pose alone vs the targets).
        last : dict, optional
            The previous solution for term (4); default ``start``.
        extra_terms : sequence of callable, optional
            More energy terms (plugins'), each ``term(points (m,c,3), weights (m,P)) -> (m,)``:
            for ``m`` candidate weight vectors (columns in the returned ``order``) and the
            constrained points each moves to, the energy added to each. Any given switches the
            pass to :func:`batched_pass`.
        bounds : (float, float), None or dict, optional
            Weight bounds of this search; default the search's ``bounds``; None is unbounded;
            a dict gives each named pose its own pair (or None), the others
            :data:`DEFAULT_BOUNDS` (names not in the library are ignored). Start weights of free
            poses are clipped into them; held poses keep theirs.
        budget_ms : float
            Time budget of ``"settle"``, milliseconds (a pass that has started finishes).
        poses : list of str, or list of list of str, optional
            The poses the search may change (a chain, e.g. from :func:`chain_poses`); the others
            keep their ``start`` weights. Tiers (a list of lists) widen the search as needed:
            the first tier is searched alone, and while the targets are not reached the next
            tier joins it and the search goes on from there (poses left at a bound back at
            their start, see the module docstring). Default every pose, in one tier.
            With ``poses`` and no ``order``, the blend order is the library order, so that
            successive drags of a chain (sculpted parent first) blend alike; the default
            ``energy`` is :data:`CHAIN_ENERGY`, and each tier's passes are followed by
            :data:`POLISH_ITERATIONS` damped Gauss-Newton steps (:func:`_polish`).
        """
        clock = time.perf_counter()
        lib = self.library
        if not len(lib):
            raise PoseError("the pose library is empty: sculpt example poses first",
                            code="pose_library_empty")
        if mode not in MODES:
            raise PoseError(f"mode must be one of {MODES}, got {mode!r}", code="bad_argument")
        chain = poses is not None
        lam = _checked_energy((CHAIN_ENERGY if chain else DEFAULT_ENERGY) if energy is None else energy)
        names, points, targets = self.resolve(constraints)
        used = list(dict.fromkeys(names))
        hidx = np.array([used.index(n) for n in names], dtype=np.int64)
        arrays = lib.compiled().select(used).arrays
        start_w = lib.checked_weights(start or {})
        tiers = _checked_tiers(lib, poses)
        if order is None and chain:
            order = lib.names
        elif order is None:
            cost = kernels.alone_costs(*arrays, hidx, points, targets)
            order = [lib.names[i] for i in np.argsort(cost, kind="stable")]
        else:
            order = lib.checked_order(order)
            order += [p for p in lib.names if p not in order]  # left-out poses still get a weight
        ids = lib.indices(order)
        t = np.array([start_w.get(p, 0.0) for p in order])
        last_w = lib.checked_weights(last) if last is not None else start_w
        t_last = np.array([last_w.get(p, 0.0) for p in order])
        lam = np.array([lam.get(term, 0.0) for term in ENERGY_TERMS])
        problem = (hidx, points, targets, self.scale ** 2, lam, t_last)

        lo_all, hi_all = _bound_arrays(self.bounds if bounds is _UNSET else _checked_bounds(bounds), order)
        free = arrays[0][ids].sum(axis=1) > 0  # the pose moves a constrained handle
        budget = checks.scalar(budget_ms, "budget_ms", PoseError, "bad_argument", positive=True) / 1e3
        ladder = self.ladders[mode]

        def points_at(w):
            return _moved(kernels.blend_maps(*arrays, ids, w), hidx, points)

        if extra_terms:
            def energies(T):
                base = np.array([kernels.energy(*arrays, ids, w, *problem) for w in T])
                moved = np.array([points_at(w) for w in T])
                return base + sum(_checked_term(term(moved, T), len(T)) for term in extra_terms)

            def search_pass(E, lo, hi):
                return batched_pass(energies, t, E, ladder, lo, hi)

            def energy(w):
                return float(energies(w[None])[0])
        else:
            def search_pass(E, lo, hi):
                return kernels.search_pass(*arrays, ids, t, E, *problem, ladder, lo, hi)

            def energy(w):
                return kernels.energy(*arrays, ids, w, *problem)

        polish = POLISH_ITERATIONS[mode] if chain else 0
        passes = evaluations = 0
        t_start, best, searched = t.copy(), None, np.zeros(len(order), dtype=bool)
        for tier in tiers:
            # a tier that stopped short with poses at a bound (a dead end: an ankle turned up to
            # its limit to lift a toe) puts them back to the start and gives the joining poses
            # a pass of their own before all are searched together
            stuck = searched & ((t <= lo_all) | (t >= hi_all)) & (t != t_start)
            t[:] = np.where(stuck, t_start, t)
            joining = free & ~searched & (np.isin(order, tier) if tier is not None else True)
            searched = searched | joining   # a new array: a kept best holds the last one
            t[:] = np.clip(t, *_held(searched, lo_all, hi_all, t))
            E = energy(t)
            if stuck.any() and joining.any():
                E, count = search_pass(E, *_held(joining, lo_all, hi_all, t))
                passes, evaluations = passes + 1, evaluations + count
            lo, hi = _held(searched, lo_all, hi_all, t)
            for _ in range(1 if mode == "step" else max_passes):
                E_new, count = search_pass(E, lo, hi)
                passes, evaluations = passes + 1, evaluations + count
                converged = E - E_new <= 1e-14 * max(1.0, abs(E))
                E = E_new
                if converged or (mode == "settle" and time.perf_counter() - clock >= budget):
                    break
            E, count = _polish(points_at, energy, t, E, lo, hi, targets, self.scale ** 2 * lam[3], t_last, polish)
            evaluations += count
            points_now = points_at(t)
            errors = np.linalg.norm(points_now - targets, axis=1)
            if best is None or errors.max() < best[0].max():
                best = errors, t.copy(), E, points_now, searched
            if errors.max() <= self.tolerance * self.scale:
                break
        errors, t, E, points_now, searched = best
        return DragResult(
            weights={p: float(w) for p, w in zip(order, t)}, order=order,
            error=float(errors.max()), errors=errors,
            reached=bool(errors.max() <= self.tolerance * self.scale),
            tolerance=self.tolerance * self.scale, energy=float(E), passes=passes,
            evaluations=evaluations, points=points_now, moved=[p for p, f in zip(order, searched) if f],
            seconds=time.perf_counter() - clock)

    def _constrained_vertex(self, handle, c):
        active = handle.vertices[handle.weights > 0]
        if not len(active):
            raise PoseError(f"handle '{handle.name}' has no constrained vertex", code="constraint_bad_vertex")
        if c.vertex is not None:
            try:
                vertex = int(c.vertex)
            except (TypeError, ValueError):
                raise PoseError("constraint vertex must be an integer id", code="constraint_bad_vertex") from None
            if vertex not in set(active.tolist()):
                raise PoseError(f"vertex {vertex} is not a constrained vertex of handle '{handle.name}'",
                                code="constraint_vertex_not_in_handle")
            return vertex
        point = None if c.point is None else np.asarray(c.point, dtype=np.float64)
        if point is None or point.shape != (3,) or not np.isfinite(point).all():
            raise PoseError(f"constraint on '{handle.name}' needs a vertex id or a rest point (3,)",
                            code="constraint_bad_vertex")
        return int(active[np.argmin(np.linalg.norm(self.rest[active] - point, axis=1))])


def _polish(points_at, energy, t, E, lo, hi, targets, last, t_last, iterations):
    """Damped Gauss-Newton (Levenberg-Marquardt) on the free weights of ``t``, updated in place.

    Coordinate passes crawl along the valleys that joints moving a point the same way make (a
    shoulder and an elbow both carrying the hand forward); a few steps along the constraint
    Jacobian's least-squares direction cross them. Each step solves
    ``(J^T J + last I + mu D) dt = J^T r - last (t - t_last)`` (``r (3c,)`` the points'
    offsets from their targets, ``J (3c,F)`` by forward differences, ``D`` the diagonal of
    ``J^T J``), clipped into ``lo, hi``, and is kept only if the full ``energy`` drops; ``mu``
    grows tenfold on a rejected step and shrinks threefold on a kept one.

    Parameters
    ----------
    points_at : callable(w (P,)) -> (c,3)
    energy : callable(w (P,)) -> float
    t : (P,) float array
    E : float
        Energy of ``t``.
    lo, hi : (P,) float arrays
        Bounds; poses with ``lo == hi`` stay.
    targets : (c,3) float array
    last : float
        Term (4)'s weight times the squared scale (the energy's ``w_last * d^2``).
    t_last : (P,) float array
    iterations : int

    Returns ``(E, evaluations)``.
    """
    free = np.flatnonzero(lo < hi)
    evaluations, mu = 0, 1e-3
    for _ in range(iterations if len(free) else 0):
        q = points_at(t)
        r = (targets - q).ravel()
        J = np.empty((len(r), len(free)))
        for j, k in enumerate(free):
            w = t.copy()
            w[k] += JACOBIAN_STEP if w[k] + JACOBIAN_STEP <= hi[k] else -JACOBIAN_STEP
            J[:, j] = (points_at(w) - q).ravel() / (w[k] - t[k])
        A, g = J.T @ J, J.T @ r - last * (t - t_last)[free]
        evaluations += len(free) + 1
        while mu < 1e8:
            dt = np.linalg.solve(A + last * np.eye(len(free)) + mu * np.diag(np.diag(A) + 1e-12), g)
            w = t.copy()
            w[free] = np.clip(t[free] + dt, lo[free], hi[free])
            E_new = energy(w)
            evaluations += 1
            if E_new < E:
                t[:], E, mu = w, E_new, mu / 3
                break
            mu *= 10
        else:
            break
    return E, evaluations


def chain_poses(chains, handles):
    """The tiers of poses a drag of ``handles`` may change, from a rig's ``chains``.

    Parameters
    ----------
    chains : dict of str to list of list of str
        Handle -> tiers of pose names (e.g. :attr:`engine.core.rigging.posingposes.PosingSet.chains`).
    handles : sequence of str
        The constrained handles.

    Returns
    -------
    list of list of str, or None
        Tier ``k`` is the union of the handles' tiers ``k`` (for ``poses`` of
        :meth:`DragSearch.solve`); None, every pose, when a handle has no chain (a handle the
        rig did not make, or its root).
    """
    if not chains or any(h not in chains for h in handles):
        return None
    tiers = [chains[h] for h in dict.fromkeys(handles)]
    return [list(dict.fromkeys(p for chain in tiers for p in (chain[k] if k < len(chain) else ())))
            for k in range(max(map(len, tiers)))]


def batched_pass(energies, t, E, ladder, lo, hi):
    """One coordinate pass making :func:`engine.core.poses.kernels.search_pass`'s choices, in batches.

    Parameters
    ----------
    energies : callable(T (m,P)) -> (m,)
        Energy of each of ``m`` candidate weight vectors.
    t : (P,) float array
        Weights in blend order, updated in place.
    E : float
        Energy of ``t``.
    ladder : (L,) float array
        Decreasing positive steps.
    lo, hi : (P,) float arrays
        Weight bounds per pose; a pose with ``lo == hi`` is held.

    For each pose the first batch holds the whole ladder upwards, then downwards; the first
    improving candidate is taken and the next batch continues from it with that step and the
    finer ones in the same direction, until a batch brings no improvement: exactly the
    sequential search's path. Returns ``(E, evaluations)``.
    """
    eps = 1e-15 * max(1.0, abs(E))
    evaluations = 0
    for k in np.flatnonzero(lo < hi):
        steps = np.concatenate([ladder, -ladder])
        while len(steps):
            T = np.repeat(t[None], len(steps), axis=0)
            T[:, k] = np.clip(t[k] + steps, lo[k], hi[k])
            e = energies(T)
            evaluations += len(steps)
            better = np.flatnonzero(e < E - eps)
            if not len(better):
                break
            i = better[0]
            t[k], E = T[i, k], float(e[i])
            steps = steps[i:][np.sign(steps[i:]) == np.sign(steps[i])]
    return E, evaluations


def _held(free, lo, hi, t):
    """``(lo, hi)`` ``(P,)``: the bounds for the ``free`` poses, ``t`` (held) for the others."""
    return np.where(free, lo, t), np.where(free, hi, t)


def _moved(maps, hidx, points):
    """``(c,3)``: constrained rest ``points`` moved by their handles' blended ``maps (H,3,4)``."""
    return np.einsum("cij,cj->ci", maps[hidx, :, :3], points) + maps[hidx, :, 3]


def _checked_term(values, m):
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (m,) or not np.isfinite(values).all():
        raise PoseError(f"an extra energy term must return {m} finite values, got shape {values.shape}",
                        code="bad_energy")
    return values


def _checked_energy(energy):
    return checks.number_map(energy, "energy", PoseError, "bad_energy", known=ENERGY_TERMS, minimum=0.0)


def _checked_tiers(lib, poses):
    """``poses`` of :meth:`DragSearch.solve` as a list of tiers of known pose names (``[None]``:
    one tier of every pose)."""
    if poses is None:
        return [None]
    if isinstance(poses, (str, bytes)) or not isinstance(poses, (list, tuple)) or not poses:
        raise PoseError(f"poses must be a non-empty list of pose names or of lists of them, got {poses!r}",
                        code="bad_argument")
    tiers = [list(tier) for tier in poses] if all(isinstance(p, (list, tuple)) for p in poses) else [list(poses)]
    unknown = sorted({repr(p) for tier in tiers for p in tier if not isinstance(p, str) or p not in lib})
    if unknown:
        raise PoseError(f"no pose named {', '.join(unknown)}; poses are {lib.names}", code="unknown_pose")
    return tiers


def _checked_bounds(bounds):
    """``(lo, hi)`` floats with ``lo <= hi`` (``None`` is ``(-inf, inf)``), or for per-pose
    bounds a dict of pose name to such a pair."""
    if isinstance(bounds, dict):
        if not all(isinstance(name, str) for name in bounds):
            raise PoseError("per-pose bounds are {pose name: [lo, hi] or null}", code="bad_argument")
        return {name: _checked_pair(pair) for name, pair in bounds.items()}
    return _checked_pair(bounds)


def _checked_pair(bounds):
    if bounds is None:
        return -np.inf, np.inf
    if isinstance(bounds, (str, bytes, dict)) or np.ndim(bounds) != 1 or len(bounds) != 2:
        raise PoseError(f"bounds must be [lo, hi] or null, got {bounds!r}", code="bad_argument")
    lo, hi = (checks.scalar(b, "bounds", PoseError, "bad_argument") for b in bounds)
    if lo > hi:
        raise PoseError(f"bounds must have lo <= hi, got {[lo, hi]}", code="bad_argument")
    return lo, hi


def _bound_arrays(bounds, order):
    """``(lo, hi)`` ``(P,)`` arrays for the poses in ``order`` from checked ``bounds``: one pair
    for all, or per pose (:data:`DEFAULT_BOUNDS` for poses not named)."""
    pairs = [bounds.get(name, DEFAULT_BOUNDS) for name in order] if isinstance(bounds, dict) else [bounds] * len(order)
    return np.array([lo for lo, _ in pairs], dtype=np.float64), np.array([hi for _, hi in pairs], dtype=np.float64)
