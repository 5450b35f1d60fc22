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
        self._compiled = None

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
        problem = _Problem(self._chains(), list(self.handles), names, points, targets, self.scale)
        start_w = lib.checked_weights(start or {})
        if order is None:
            order = [lib.names[i] for i in problem.greedy_order()]
        else:
            order = lib.checked_order(order)
            order += [p for p in lib.names if p not in order]  # left-out poses still get a weight
        position = {p: i for i, p in enumerate(lib.names)}
        order_idx = np.array([position[p] for p in order])
        t = np.array([start_w.get(p, 0.0) for p in order])
        last_w = lib.checked_weights(last) if last is not None else start_w
        t_last = np.array([last_w.get(p, 0.0) for p in order])
        energy_of = _Energy(problem, order_idx, lam, t_last)

        E = energy_of.full(t)
        passes = 0
        for passes in range(1, (1 if mode == "step" else max_passes) + 1):
            t, E_new = self._one_pass(energy_of, t, E, self.ladders[mode])
            converged = E - E_new <= 1e-14 * max(1.0, abs(E))
            E = E_new
            if converged:
                break
        points_now = problem.points_at(order_idx, t)
        errors = np.linalg.norm(points_now - targets, axis=1)
        return DragResult(
            weights={p: float(w) for p, w in zip(order, t)}, order=order,
            error=float(errors.max()), errors=errors,
            reached=bool(errors.max() <= self.tolerance * self.scale),
            tolerance=self.tolerance * self.scale, energy=float(E), passes=passes,
            evaluations=energy_of.evaluations, points=points_now)

    def _chains(self):
        """The library compiled to padded step arrays, rebuilt when the library changed."""
        key = self.library.revision
        if self._compiled is None or self._compiled[0] != key:
            self._compiled = (key, _Chains(self.library, list(self.handles)))
        return self._compiled[1]

    def _one_pass(self, energy_of, t, E, ladder):
        """One coordinate pass over the poses in order; returns the new ``(t, E)``.

        Per pose, the first batch holds the whole halving ladder upwards then downwards:
        the sequential method takes the first improving upward step, and tries downward
        steps only when no upward step improves. Later batches continue in the chosen
        direction from the accepted step size.
        """
        t = t.copy()
        R_suffix, x_suffix = energy_of.suffixes(t)
        prefix = energy_of.identity()
        lo, hi = self.bounds
        both = np.concatenate([ladder, -ladder])
        for k in range(len(t)):
            batch = energy_of.coordinate(k, prefix, (R_suffix[k], x_suffix[k]), t)
            steps = both
            while len(steps):
                candidates = np.clip(t[k] + steps, lo, hi)
                values = batch(candidates)
                better = np.flatnonzero(values < E - 1e-15 * max(1.0, abs(E)))
                if not len(better):
                    break
                j = better[0]  # upward steps come first, largest first
                t[k], E = candidates[j], values[j]
                steps = np.sign(steps[j]) * ladder[ladder <= abs(steps[j])]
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


class _Chains:
    """Every pose's steps on every handle, padded to one step count, for batched evaluation.

    ``angles (P,H,S)`` radians, ``K``/``K2 (P,H,S,3,3)`` cross-product matrices of the unit
    axes and their squares, ``centers``/``translations (P,H,S,3)``; padding steps have zero
    angle and translation, i.e. they are identities. Poses are in library order.
    """

    def __init__(self, library, handle_names):
        column = {h: k for k, h in enumerate(handle_names)}
        P, H = len(library), len(handle_names)
        per = [[[] for _ in range(H)] for _ in range(P)]
        for p, pose in enumerate(library.poses):
            for step in pose.steps:
                for h in step.handles:
                    if h in column:
                        per[p][column[h]].append(step.transform)
        S = max([1] + [len(chain) for row in per for chain in row])
        self.angles = np.zeros((P, H, S))
        axes = np.zeros((P, H, S, 3))
        self.centers = np.zeros((P, H, S, 3))
        self.translations = np.zeros((P, H, S, 3))
        for p, row in enumerate(per):
            for h, chain in enumerate(row):
                for s, tr in enumerate(chain):
                    self.angles[p, h, s] = np.radians(tr.angle)
                    axes[p, h, s], self.centers[p, h, s], self.translations[p, h, s] = (
                        tr.axis, tr.center, tr.translation)
        K = np.zeros((P, H, S, 3, 3))
        K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -axes[..., 2], axes[..., 1], -axes[..., 0]
        self.K = K - np.swapaxes(K, -1, -2)
        self.K2 = self.K @ self.K

    def select(self, columns):
        """The same chains restricted to handle ``columns`` ``(h,)``."""
        out = object.__new__(_Chains)
        for name in ("angles", "centers", "translations", "K", "K2"):
            setattr(out, name, getattr(self, name)[:, columns])
        return out

    def at(self, poses, t):
        """``(R (m,H,3,3), x (m,H,3))`` of pose ``poses[i]``'s steps scaled by ``t[i]``, ``(m,)`` each.

        The steps compose left to right, ``M_0 M_1 ... M_last`` (eq. 4 within a pose).
        """
        theta = t[:, None, None] * self.angles[poses]                        # (m,H,S)
        R = (_I3 + np.sin(theta)[..., None, None] * self.K[poses]
             + (1.0 - np.cos(theta))[..., None, None] * self.K2[poses])       # (m,H,S,3,3)
        c = self.centers[poses]
        x = c - (R @ c[..., None])[..., 0] + t[:, None, None, None] * self.translations[poses]
        R_total, x_total = R[:, :, -1], x[:, :, -1]
        for s in range(R.shape[2] - 2, -1, -1):
            x_total = (R[:, :, s] @ x_total[..., None])[..., 0] + x[:, :, s]
            R_total = R[:, :, s] @ R_total
        return R_total, x_total


_I3 = np.eye(3)


class _Problem:
    """The constraints of one solve: points by handle, targets and the poses' chains on them."""

    def __init__(self, chains_by_handle, handle_names, names, points, targets, scale):
        self.scale2 = scale * scale
        used = list(dict.fromkeys(names))
        self.hidx = np.array([used.index(n) for n in names])
        self.points, self.targets = points, targets
        self.chains = chains_by_handle.select(np.array([handle_names.index(h) for h in used]))
        self.n_handles = len(used)

    def moved(self, R, x, Q):
        """Points ``Q`` ``(c,3)`` moved by their handle's ``(R (m,H,3,3), x (m,H,3))`` -> ``(m,c,3)``."""
        return (R[:, self.hidx] @ Q[None, :, :, None])[..., 0] + x[:, self.hidx]

    def sq_error(self, R, x, Q):
        """Sum of squared target distances ``(m,)`` of ``Q`` moved by each transform set."""
        return ((self.moved(R, x, Q) - self.targets) ** 2).sum(axis=(1, 2))

    def greedy_order(self):
        """Pose indices (library order) sorted by the error of each pose alone at weight 1."""
        P = len(self.chains.angles)
        cost = self.sq_error(*self.chains.at(np.arange(P), np.ones(P)), self.points)
        return np.argsort(cost, kind="stable")

    def composite(self, order, t):
        """``(R (H,3,3), x (H,3))`` of ``M_h(t)`` with pose indices ``order`` and weights ``t``."""
        R_all, x_all = self.chains.at(order, t)
        R, x = R_all[0], x_all[0]
        for k in range(1, len(order)):
            R, x = _compose(R, x, R_all[k], x_all[k])
        return R, x

    def points_at(self, order, t):
        """Constrained points ``(c,3)`` moved by ``M_h(t)``."""
        R, x = self.composite(order, t)
        return self.moved(R[None], x[None], self.points)[0]


def _compose(RA, xA, RB, xB):
    """``A B`` for batches of rigid maps ``(..., 3, 3)``, ``(..., 3)``: B acts first."""
    return RA @ RB, (RA @ xB[..., None])[..., 0] + xA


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
        R, x = self.problem.composite(self.order, t)
        err = self.problem.sq_error(R[None], x[None], self.problem.points)[0]
        return float(err / self.problem.scale2 + self._regulariser(t[None, :])[0])

    def suffixes(self, t):
        """Per pose position ``k``, the product of the poses after it, ``(P,H,3,3)``, ``(P,H,3)``."""
        R_all, x_all = self.problem.chains.at(self.order, t)
        P, H = len(t), self.problem.n_handles
        R_suffix, x_suffix = np.empty((P, H, 3, 3)), np.empty((P, H, 3))
        R, x = np.broadcast_to(_I3, (H, 3, 3)), np.zeros((H, 3))
        for k in range(P - 1, -1, -1):
            R_suffix[k], x_suffix[k] = R, x
            R, x = _compose(R_all[k], x_all[k], R, x)
        return R_suffix, x_suffix

    def identity(self):
        H = self.problem.n_handles
        return np.broadcast_to(_I3, (H, 3, 3)), np.zeros((H, 3))

    def advance(self, prefix, k, t_k):
        """The prefix for pose position ``k+1`` once pose ``k``'s weight is fixed at ``t_k``."""
        Rk, xk = self.problem.chains.at(self.order[k:k + 1], np.array([t_k]))
        return _compose(prefix[0], prefix[1], Rk[0], xk[0])

    def coordinate(self, k, prefix, suffix, t):
        """A function: candidate weights ``(m,)`` for pose position ``k`` -> energies ``(m,)``."""
        problem = self.problem
        Q = problem.moved(suffix[0][None], suffix[1][None], problem.points)[0]   # B p
        pose = self.order[k]
        base = t.copy()

        def energies(candidates):
            self.evaluations += len(candidates)
            R, x = problem.chains.at(np.full(len(candidates), pose), candidates)
            R, x = _compose(prefix[0], prefix[1], R, x)
            W = np.repeat(base[None, :], len(candidates), axis=0)
            W[:, k] = candidates
            return problem.sq_error(R, x, Q) / problem.scale2 + self._regulariser(W)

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

