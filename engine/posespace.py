"""Drag-to-pose: find pose weights so that handle points reach targets (sections 4 and 4.1).

The energy of weights ``t`` is, with ``d`` the rest bounding-box diagonal::

    E(t) = sum_c |M_h(t) p_c - p'_c|^2 / d^2          (eq. 5, every constraint c)
         + w_sum           * sum_i |t_i|             (1) sum of weights
         + w_one_minus_sum * (1 - sum_i t_i)^2       (2) one minus sum of weights (default)
         + w_example       * min_i |t - e_i|^2        (3) distance to the nearest example pose
         + w_last          * |t - t_last|^2           (4) distance from the last solution

It is evaluated in handle space: only the constrained points are transformed, never the
mesh. The search is the paper's Hooke-Jeeves-style coordinate descent: poses ordered
greedily by how close each alone brings the constraints to their targets; per pose, the
weight is increased by a step that halves on failure down to a threshold, and decreased if
increasing never helped; then the next pose. All step sizes of one halving ladder are
evaluated in one vectorised batch, which gives exactly the sequential method's choices.
"""

from dataclasses import dataclass, field

import numpy as np

from engine.errors import PoseError

ENERGY_TERMS = ("sum", "one_minus_sum", "example", "last")
#: Term (2), the paper's recommendation, with a weight that leaves reachable targets reached.
DEFAULT_ENERGY = {"one_minus_sum": 1e-4}
MODES = ("step", "converge")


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
    ``reached`` says whether every constraint is within ``tolerance``.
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
    library : engine.poses.PoseLibrary
    rest_vertices : (n,3) float array
        Rest positions; constraints' points and the energy's scale come from them.
    handles : dict of str to engine.handles.Handle, or a sequence of Handle
    step : float
        Initial weight step of the line search.
    min_step : float
        The search on a pose stops once the step falls below this (one pass, ``"step"``).
    converge_min_step : float
        The same threshold for ``"converge"`` mode, finer, since offline time is cheap.
    bounds : (float, float)
        Weights are searched within these bounds (extrapolation beyond [0, 1] allowed).
    tolerance : float
        A constraint counts as reached within ``tolerance * bbox diagonal``.
    """

    def __init__(self, library, rest_vertices, handles, step=0.5, min_step=1.0 / 256,
                 converge_min_step=1e-6, bounds=(-1.0, 2.0), tolerance=1e-3):
        self.library = library
        self.rest = np.asarray(rest_vertices, dtype=np.float64)
        self.handles = handles if isinstance(handles, dict) else {h.name: h for h in handles}
        self.scale = float(np.linalg.norm(np.ptp(self.rest, axis=0))) or 1.0
        self.ladders = {mode: step * 0.5 ** np.arange(int(np.floor(np.log2(step / smallest))) + 1)
                        for mode, smallest in zip(MODES, (min_step, converge_min_step))}
        self.bounds = bounds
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
              max_passes=100):
        """Find pose weights for ``constraints``.

        Parameters
        ----------
        constraints : list of Constraint
        energy : dict, optional
            Weights of the extra terms by name (``sum``, ``one_minus_sum``, ``example``,
            ``last``); default :data:`DEFAULT_ENERGY`. Missing terms are off.
        mode : {"step", "converge"}
            One coordinate pass (interactive) or passes until nothing improves (offline).
        start : dict, optional
            Warm start ``{pose: t}``; default all zero.
        order : list of str, optional
            Fixed blend order; default the greedy order (each pose alone vs the targets).
        last : dict, optional
            The previous solution for term (4); default ``start``.
        """
        lib = self.library
        if not len(lib):
            raise PoseError("the pose library is empty: sculpt example poses first",
                            code="pose_library_empty")
        if mode not in MODES:
            raise PoseError(f"mode must be one of {MODES}, got {mode!r}", code="bad_argument")
        lam = _checked_energy(DEFAULT_ENERGY if energy is None else energy)
        names, points, targets = self.resolve(constraints)
        problem = _Problem(lib, names, points, targets, self.scale)
        start_w = lib.checked_weights(start or {})
        order = problem.greedy_order() if order is None else lib.checked_order(order)
        missing = [p for p in lib.names if p not in order]
        order = order + missing  # poses left out of a given order still get a weight
        t = np.array([start_w.get(p, 0.0) for p in order])
        last_w = lib.checked_weights(last) if last is not None else start_w
        t_last = np.array([last_w.get(p, 0.0) for p in order])
        energy_of = _Energy(problem, order, lam, t_last)

        E = energy_of.full(t)
        passes = 0
        for passes in range(1, (1 if mode == "step" else max_passes) + 1):
            t, E_new = self._one_pass(energy_of, t, E, self.ladders[mode])
            converged = E - E_new <= 1e-14 * max(1.0, abs(E))
            E = E_new
            if converged:
                break
        errors = problem.errors(order, t)
        return DragResult(
            weights={p: float(w) for p, w in zip(order, t)}, order=order,
            error=float(errors.max()), errors=errors,
            reached=bool(errors.max() <= self.tolerance * self.scale),
            tolerance=self.tolerance * self.scale, energy=float(E), passes=passes,
            evaluations=energy_of.evaluations, points=problem.points_at(order, t))

    def _one_pass(self, energy_of, t, E, full_ladder):
        """One coordinate pass over the poses in order; returns the new ``(t, E)``."""
        t = t.copy()
        prefix, suffix = energy_of.prefixes_and_suffixes(t)
        lo, hi = self.bounds
        for k in range(len(t)):
            batch = energy_of.coordinate(k, prefix, suffix[k], t)
            moved = False
            for direction in (1.0, -1.0):
                ladder = full_ladder
                while len(ladder):
                    candidates = np.clip(t[k] + direction * ladder, lo, hi)
                    values = batch(candidates)
                    better = np.flatnonzero(values < E - 1e-15 * max(1.0, abs(E)))
                    if not len(better):
                        break
                    j = better[0]  # the sequential search accepts the first (largest) improving step
                    t[k], E, moved = candidates[j], values[j], True
                    ladder = ladder[j:]
                if moved:
                    break  # decreasing is only tried when increasing did not help
            prefix = energy_of.advance(prefix, k, t[k])
        return t, E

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


class _Problem:
    """The constrained points grouped by handle, and each pose's steps on those handles."""

    def __init__(self, library, names, points, targets, scale):
        self.scale2 = scale * scale
        self.handle_names = list(dict.fromkeys(names))
        rows = np.array(names)
        self.points = [points[rows == h] for h in self.handle_names]   # per handle (p,3)
        self.targets = [targets[rows == h] for h in self.handle_names]
        self.order_of_rows = np.concatenate([np.flatnonzero(rows == h) for h in self.handle_names])
        self.chains = {p.name: [_StepChain([s.transform for s in p.steps if h in s.handles])
                                for h in self.handle_names] for p in library.poses}

    def greedy_order(self):
        """Pose names sorted by the constraint error of each pose alone at weight 1."""
        names = list(self.chains)
        cost = [sum(_sq_error(*chain.at(np.ones(1)), P, T)[0]
                    for chain, P, T in zip(self.chains[n], self.points, self.targets)) for n in names]
        return [names[i] for i in np.argsort(cost, kind="stable")]

    def composite(self, order, t):
        """Per handle, ``(R (3,3), x (3,))`` of ``M_h(t)`` for weights ``t`` in ``order``."""
        out = []
        for h in range(len(self.handle_names)):
            R, x = np.eye(3), np.zeros(3)
            for name, w in zip(order, t):
                Rk, xk = self.chains[name][h].at(np.array([w]))
                R, x = R @ Rk[0], R @ xk[0] + x
            out.append((R, x))
        return out

    def points_at(self, order, t):
        """Constrained points ``(c,3)`` moved by ``M_h(t)``, in the constraints' order."""
        moved = np.concatenate([P @ R.T + x for (R, x), P in zip(self.composite(order, t), self.points)])
        out = np.empty_like(moved)
        out[self.order_of_rows] = moved
        return out

    def errors(self, order, t):
        moved = np.concatenate([P @ R.T + x for (R, x), P in zip(self.composite(order, t), self.points)])
        dist = np.linalg.norm(moved - np.concatenate(self.targets), axis=1)
        out = np.empty_like(dist)
        out[self.order_of_rows] = dist
        return out


class _StepChain:
    """The steps of one pose on one handle, evaluated for a batch of weights at once."""

    def __init__(self, transforms):
        self.empty = not transforms
        axes = np.array([tr.axis for tr in transforms]).reshape(-1, 3)
        self.angles = np.radians([tr.angle for tr in transforms])
        K = np.zeros((len(axes), 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
        K -= K.transpose(0, 2, 1)
        self.K, self.K2 = K, K @ K
        self.centers = np.array([tr.center for tr in transforms]).reshape(-1, 3)
        self.translations = np.array([tr.translation for tr in transforms]).reshape(-1, 3)

    def at(self, t):
        """``(R (k,3,3), x (k,3))`` of the product of the steps scaled by each ``t`` ``(k,)``."""
        k = len(t)
        if self.empty:
            return np.broadcast_to(np.eye(3), (k, 3, 3)), np.zeros((k, 3))
        theta = t[:, None] * self.angles[None, :]                                # (k,s)
        R = (np.eye(3) + np.sin(theta)[..., None, None] * self.K
             + (1.0 - np.cos(theta))[..., None, None] * self.K2)                  # (k,s,3,3)
        x = (self.centers - np.einsum("ksij,sj->ksi", R, self.centers)
             + t[:, None, None] * self.translations)                             # (k,s,3)
        R_total, x_total = R[:, -1], x[:, -1]
        for s in range(R.shape[1] - 2, -1, -1):  # left-to-right product: M_0 M_1 ... M_last
            x_total = np.einsum("kij,kj->ki", R[:, s], x_total) + x[:, s]
            R_total = R[:, s] @ R_total
        return R_total, x_total


class _Energy:
    """Energy of weight vectors for a fixed order, with batched single-coordinate updates."""

    def __init__(self, problem, order, lam, t_last):
        self.problem = problem
        self.order = order
        self.lam = lam
        self.t_last = t_last
        self.evaluations = 0

    def full(self, t):
        self.evaluations += 1
        err = sum(_sq_error(R[None], x[None], P, T)[0] for (R, x), P, T in
                  zip(self.problem.composite(self.order, t), self.problem.points, self.problem.targets))
        return float(err / self.problem.scale2 + self._regulariser(t[None, :])[0])

    def prefixes_and_suffixes(self, t):
        """Per handle, the product of poses before pose 0 (identity) and after each pose ``k``."""
        n_h = len(self.problem.handle_names)
        prefix = [(np.eye(3), np.zeros(3)) for _ in range(n_h)]
        suffix = [None] * len(t)
        acc = [(np.eye(3), np.zeros(3)) for _ in range(n_h)]
        for k in range(len(t) - 1, -1, -1):
            suffix[k] = list(acc)
            for h in range(n_h):
                Rk, xk = self.problem.chains[self.order[k]][h].at(t[k:k + 1])
                R, x = acc[h]
                acc[h] = (Rk[0] @ R, Rk[0] @ x + xk[0])
        return prefix, suffix

    def advance(self, prefix, k, t_k):
        """The prefix for pose ``k+1`` once pose ``k``'s weight is fixed at ``t_k``."""
        out = []
        for h, (R, x) in enumerate(prefix):
            Rk, xk = self.problem.chains[self.order[k]][h].at(np.array([t_k]))
            out.append((R @ Rk[0], R @ xk[0] + x))
        return out

    def coordinate(self, k, prefix, suffix, t):
        """A function: candidate weights ``(m,)`` for pose ``k`` -> energies ``(m,)``."""
        chains = [self.problem.chains[self.order[k]][h] for h in range(len(prefix))]
        moved = [P @ R.T + x for (R, x), P in zip(suffix, self.problem.points)]
        base = t.copy()

        def energies(candidates):
            self.evaluations += len(candidates)
            err = np.zeros(len(candidates))
            for chain, (RA, xA), Q, T in zip(chains, prefix, moved, self.problem.targets):
                Rk, xk = chain.at(candidates)
                err += _sq_error(RA @ Rk, np.einsum("ij,kj->ki", RA, xk) + xA, Q, T)
            W = np.repeat(base[None, :], len(candidates), axis=0)
            W[:, k] = candidates
            return err / self.problem.scale2 + self._regulariser(W)

        return energies

    def _regulariser(self, W):
        """Terms (1)-(4) for weight vectors ``W`` ``(m,P)`` -> ``(m,)``."""
        out = np.zeros(len(W))
        lam = self.lam
        if lam.get("sum"):
            out += lam["sum"] * np.abs(W).sum(axis=1)
        if lam.get("one_minus_sum"):
            out += lam["one_minus_sum"] * (1.0 - W.sum(axis=1)) ** 2
        if lam.get("example"):
            sq = (W ** 2).sum(axis=1)
            out += lam["example"] * (sq[:, None] - 2.0 * W + 1.0).min(axis=1)  # |t - e_i|^2
        if lam.get("last"):
            out += lam["last"] * ((W - self.t_last) ** 2).sum(axis=1)
        return out


def _sq_error(R, x, P, T):
    """Sum of squared distances ``(k,)`` of points ``P`` ``(p,3)`` moved by each ``(R, x)`` to ``T``."""
    moved = np.einsum("kij,pj->kpi", R, P) + x[:, None, :]
    return ((moved - T) ** 2).sum(axis=(1, 2))


def _checked_energy(energy):
    if not isinstance(energy, dict):
        raise PoseError(f"energy must be a map of term weights {ENERGY_TERMS}", code="bad_energy")
    out = {}
    for name, w in energy.items():
        if name not in ENERGY_TERMS:
            raise PoseError(f"unknown energy term '{name}'; terms are {ENERGY_TERMS}", code="bad_energy")
        try:
            w = float(w)
        except (TypeError, ValueError):
            raise PoseError(f"energy weight of '{name}' is not a number", code="bad_energy") from None
        if not np.isfinite(w) or w < 0:
            raise PoseError(f"energy weight of '{name}' must be finite and >= 0", code="bad_energy")
        out[name] = w
    return out

