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
  nearest reachable pose within the bounds, with ``reached`` false and the remaining error. The search is the paper's Hooke-Jeeves-style coordinate descent: poses ordered
greedily by how close each alone brings the constraints to their targets; per pose, the
weight is increased by a step that halves on failure down to a threshold, and decreased if
increasing never helped; then the next pose. The pass runs compiled
(:func:`engine.core.kernels.search_pass`); with plugin energy terms (``extra_terms``) it runs as
:func:`batched_pass`, which makes the same choices while evaluating candidates in batches.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from engine.core import kernels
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
    library : engine.core.poses.PoseLibrary
    rest_vertices : (n,3) float array
        Rest positions; constraints' points and the energy's scale come from them.
    handles : dict of str to engine.core.handles.Handle, or a sequence of Handle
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
              max_passes=100, extra_terms=(), bounds=_UNSET, budget_ms=SETTLE_BUDGET_MS):
        """Find pose weights for ``constraints``.

        Parameters
        ----------
        constraints : list of Constraint
        energy : dict, optional
            Weights of the extra terms by name (``sum``, ``one_minus_sum``, ``example``,
            ``last``); default :data:`DEFAULT_ENERGY`. Missing terms are off.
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
        """
        clock = time.perf_counter()
        lib = self.library
        if not len(lib):
            raise PoseError("the pose library is empty: sculpt example poses first",
                            code="pose_library_empty")
        if mode not in MODES:
            raise PoseError(f"mode must be one of {MODES}, got {mode!r}", code="bad_argument")
        lam = _checked_energy(DEFAULT_ENERGY if energy is None else energy)
        names, points, targets = self.resolve(constraints)
        used = list(dict.fromkeys(names))
        hidx = np.array([used.index(n) for n in names], dtype=np.int64)
        arrays = lib.compiled().select(used).arrays
        start_w = lib.checked_weights(start or {})
        if order is None:
            cost = kernels.alone_costs(*arrays, hidx, points, targets)
            order = [lib.names[i] for i in np.argsort(cost, kind="stable")]
        else:
            order = lib.checked_order(order)
            order += [p for p in lib.names if p not in order]  # left-out poses still get a weight
        poses = lib.indices(order)
        t = np.array([start_w.get(p, 0.0) for p in order])
        last_w = lib.checked_weights(last) if last is not None else start_w
        t_last = np.array([last_w.get(p, 0.0) for p in order])
        lam = np.array([lam.get(term, 0.0) for term in ENERGY_TERMS])
        problem = (hidx, points, targets, self.scale ** 2, lam, t_last)

        lo, hi = _bound_arrays(self.bounds if bounds is _UNSET else _checked_bounds(bounds), order)
        free = arrays[0][poses].sum(axis=1) > 0  # the pose moves a constrained handle
        lo = np.where(free, lo, t)
        hi = np.where(free, hi, t)
        t[:] = np.clip(t, lo, hi)
        budget = checks.scalar(budget_ms, "budget_ms", PoseError, "bad_argument", positive=True) / 1e3
        ladder = self.ladders[mode]
        if extra_terms:
            def energies(T):
                base = np.array([kernels.energy(*arrays, poses, w, *problem) for w in T])
                moved = np.array([_moved(kernels.blend_maps(*arrays, poses, w), hidx, points) for w in T])
                return base + sum(_checked_term(term(moved, T), len(T)) for term in extra_terms)

            def search_pass(E):
                return batched_pass(energies, t, E, ladder, lo, hi)

            E = float(energies(t[None])[0])
        else:
            def search_pass(E):
                return kernels.search_pass(*arrays, poses, t, E, *problem, ladder, lo, hi)

            E = kernels.energy(*arrays, poses, t, *problem)
        passes = evaluations = 0
        for passes in range(1, (1 if mode == "step" else max_passes) + 1):
            E_new, count = search_pass(E)
            evaluations += count
            converged = E - E_new <= 1e-14 * max(1.0, abs(E))
            E = E_new
            if converged or (mode == "settle" and time.perf_counter() - clock >= budget):
                break
        points_now = _moved(kernels.blend_maps(*arrays, poses, t), hidx, points)
        errors = np.linalg.norm(points_now - targets, axis=1)
        return DragResult(
            weights={p: float(w) for p, w in zip(order, t)}, order=order,
            error=float(errors.max()), errors=errors,
            reached=bool(errors.max() <= self.tolerance * self.scale),
            tolerance=self.tolerance * self.scale, energy=float(E), passes=passes,
            evaluations=evaluations, points=points_now, moved=[p for p, f in zip(order, free) if f],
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


def batched_pass(energies, t, E, ladder, lo, hi):
    """One coordinate pass making :func:`engine.core.kernels.search_pass`'s choices, in batches.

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
