"""Walk cycles: alternating foot tracks over a ground, driven through :class:`engine.core.animation.Driver`.

:func:`walk` is the biped walk; :func:`gait` is its machinery for any foot schedule (runs and
hops come from the shipped ``gaits`` plugin). Feet follow the route (straight, or a path),
planted feet do not slide, the ground may slope or follow a height function.
"""

from dataclasses import dataclass

import numpy as np

from engine.core import checks
from engine.core.animation import DEFAULT_FPS, Animation, Driver, frame_times
from engine.core.paths import Path
from engine.core.transforms import rotation_matrix
from engine.errors import ArgumentError


@dataclass
class Walk(Animation):
    """A walk: an :class:`Animation` plus its gait facts.

    ``stance (N,2) bool`` says when each foot (left, right) is planted; ``max_foot_slide``
    is the largest distance a planted foot's vertex moved during one stance, and
    ``max_foot_error`` the largest distance of a foot vertex from its target, mesh units.
    """

    stance: np.ndarray = None
    leg_length: float = 0.0

    @property
    def max_foot_slide(self):
        slide = 0.0
        for foot in range(2):
            planted = self.stance[:, foot]
            start = None
            for f in range(len(planted)):
                if planted[f] and start is None:
                    start = f
                elif not planted[f]:
                    start = None
                if start is not None:
                    slide = max(slide, float(np.linalg.norm(self.points[f, foot] - self.points[start, foot])))
        return slide

    @property
    def max_foot_error(self):
        return float(self.errors.max())


def walk(deformer, left_foot, right_foot, steps=4, step_length=None, slope_deg=0.0, cadence=1.8,
         lift=None, stance=0.6, fps=DEFAULT_FPS, direction=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0),
         ground=None, path=None, root=None, mode="direct", library=None, energy=None,
         progress=None, cancel=None):
    """Walk a biped: alternate foot tracks on a ground, and deform every frame.

    Parameters
    ----------
    deformer : engine.core.deformer.Deformer
        Built with at least the two foot handles (direct mode: usually only feet and an
        optional root, since every other handle stays at rest).
    left_foot, right_foot : str
        Foot handle names; the left foot steps first.
    steps : int
        Number of steps (each moves one foot).
    step_length : float, optional
        Distance between the feet at double support, mesh units; default 0.45 leg lengths.
    slope_deg : float
        Ground slope along the walking direction, degrees; positive walks downhill.
    cadence : float
        Steps per second.
    lift : float, optional
        Foot clearance at mid-swing, mesh units; default 0.1 leg lengths.
    stance : float in [0.5, 1)
        Fraction of a foot's gait cycle spent planted.
    fps : float
    direction, up : (3,) array_like
        Walking direction (projected level) and the up axis.
    ground : callable, optional
        ``ground(P (m,3)) -> (m,)`` height along ``up`` at level positions; replaces the slope.
    path : engine.core.paths.Path or (k,3) array_like, optional
        Route of the body on the ground (level); default a straight line along ``direction``.
    root : str, optional
        A pelvis/root handle that travels with the body.
    mode : {"direct", "pose"}
    library : engine.core.poses.PoseLibrary, optional
        Example poses for pose mode.
    energy, progress, cancel
        As for :func:`animate`.

    Returns
    -------
    Walk
    """
    if not (isinstance(steps, (int, np.integer)) and steps >= 1):
        raise ArgumentError("steps must be a positive integer", code="walk_bad_steps")
    if not 0.5 <= stance < 1.0:
        raise ArgumentError("stance must be in [0.5, 1): a walk always has a foot down", code="walk_bad_stance")
    if not (np.isfinite(cadence) and cadence > 0):
        raise ArgumentError("cadence (steps per second) must be positive", code="walk_bad_cadence")
    T = 1.0 / cadence

    def schedule(leg):
        length = 0.45 * leg if step_length is None else float(step_length)
        if not (np.isfinite(length) and length > 0):
            raise ArgumentError("step_length must be positive and lift non-negative", code="walk_bad_gait")
        return FootSchedule.alternating(steps, length, T, 2.0 * T * (1.0 - stance), 0.25 * T)

    return gait(deformer, left_foot, right_foot, schedule, lift, slope_deg, fps, direction, up, ground, path,
                root, mode, library, energy, progress, cancel)


def gait(deformer, left_foot, right_foot, schedule, lift=None, slope_deg=0.0, fps=DEFAULT_FPS,
         direction=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0), ground=None, path=None, root=None, mode="direct",
         library=None, energy=None, progress=None, cancel=None):
    """Feet moved over a ground by a foot schedule, deformed every frame: :func:`walk`'s machinery
    for any gait (runs, hops: see the shipped ``gaits`` plugin).

    Parameters
    ----------
    schedule : callable(leg_length: float) -> FootSchedule
        Called once the character's leg length (mesh units) is known, so strides can scale with it.
    lift : float, optional
        Foot clearance at mid-swing, mesh units; default 0.1 leg lengths.
    deformer, left_foot, right_foot, slope_deg, fps, direction, up, ground, path, root, mode,
    library, energy, progress, cancel
        As for :func:`walk`.

    Returns
    -------
    Walk
    """
    if not (np.isfinite(slope_deg) and abs(slope_deg) < 60):
        raise ArgumentError("slope_deg must be finite and below 60 degrees", code="walk_bad_slope")
    frame = _GroundFrame(deformer, left_foot, right_foot, direction, up, root)
    leg = frame.leg_length
    plan = schedule(leg)
    lift = 0.1 * leg if lift is None else float(lift)
    if not (np.isfinite(lift) and lift >= 0):
        raise ArgumentError("step_length must be positive and lift non-negative", code="walk_bad_gait")
    height = ground if ground is not None else frame.slope(slope_deg)
    route = frame.route(path, plan.length)
    times = frame_times(plan.duration, fps)

    N = len(times)
    targets, rotations = np.empty((N, 2, 3)), np.empty((N, 2, 3, 3))
    planted = np.empty((N, 2), dtype=bool)
    s_feet = np.empty((N, 2))
    for foot in range(2):
        s, u, planted[:, foot] = plan.progress(foot, times)
        s_feet[:, foot] = s
        targets[:, foot], rotations[:, foot] = frame.foot_targets(foot, s, u, route, height, lift)
    roots = frame.root_maps(s_feet.mean(axis=1), np.abs(s_feet[:, 0] - s_feet[:, 1]), route, height,
                            plan.bounce(times))
    driver = Driver(deformer, [left_foot, right_foot], frame.foot_vertices, mode, library, energy,
                     root_handle=root if mode == "direct" else None)
    anim = driver.run(times, fps, targets, rotations, roots, progress, cancel)
    return Walk(**vars(anim), stance=planted, leg_length=leg)


class FootSchedule:
    """When each foot swings and where it lands, as arc length ``s`` along the route.

    Parameters
    ----------
    windows : [list, list]
        Per foot (left, right), its swings in time order as ``(t0, t1, s_from, s_to)``: seconds
        and mesh units.
    duration : float
        Length of the clip, seconds.
    length : float
        Route length the clip needs, mesh units.
    hang : float
        How high the body rises at the top of a flight phase (both feet off the ground), mesh units.
    """

    def __init__(self, windows, duration, length, hang=0.0):
        self.windows, self.duration, self.length, self.hang = windows, duration, length, hang

    @classmethod
    def alternating(cls, steps, step_length, T, swing, delay, hang=0.0):
        """Feet taking turns: step ``k`` moves foot ``k % 2`` to ``(k+1) step_length`` during
        ``[delay + k T, delay + k T + swing]``; swings longer than ``T`` overlap into flight."""
        windows = [[], []]
        landed = [0.0, 0.0]
        for k in range(steps):
            foot = k % 2
            target = (k + 1) * step_length
            t0 = delay + k * T
            windows[foot].append((t0, t0 + swing, landed[foot], target))
            landed[foot] = target
        return cls(windows, delay + (steps - 1) * T + swing + 0.25 * T, (steps + 2) * step_length, hang)

    def bounce(self, times):
        """``(N,)`` rise of the body: ``hang`` times a sine arch over every flight phase."""
        out = np.zeros(len(times))
        for a0, a1, _, _ in self.windows[0]:
            for b0, b1, _, _ in self.windows[1]:
                lo, hi = max(a0, b0), min(a1, b1)
                inside = (times > lo) & (times < hi)
                out[inside] = self.hang * np.sin(np.pi * (times[inside] - lo) / (hi - lo))
        return out

    def progress(self, foot, times):
        """``(s (N,), lift fraction u (N,) in [0,1] or 0, planted (N,) bool)`` for one foot."""
        s, u = np.zeros(len(times)), np.zeros(len(times))
        planted = np.ones(len(times), dtype=bool)
        for t0, t1, a, b in self.windows[foot]:
            s[times >= t1] = b
            swinging = (times > t0) & (times < t1)
            phase = (times[swinging] - t0) / (t1 - t0)
            s[swinging] = a + (b - a) * phase * phase * (3 - 2 * phase)
            u[swinging] = phase
            planted[swinging] = False
        return s, u, planted


class _GroundFrame:
    """The biped's rest layout relative to the ground: feet points, directions, leg length."""

    def __init__(self, deformer, left_foot, right_foot, direction, up, root):
        by_name = {h.name: h for h in deformer.handles}
        for name in (left_foot, right_foot) + ((root,) if root else ()):
            if name not in by_name:
                raise ArgumentError(f"no handle named '{name}'; handles are {sorted(by_name)}",
                                    code="unknown_handle")
        V = deformer.mesh.vertices
        self.up = checks.unit_vector(up, "up", ArgumentError, "walk_bad_direction")
        forward = np.asarray(direction, dtype=np.float64)
        forward = forward - (forward @ self.up) * self.up
        self.forward = checks.unit_vector(forward, "direction", ArgumentError, "walk_bad_direction")
        self.foot_vertices = [_sole_vertex(V, by_name[name], self.up) for name in (left_foot, right_foot)]
        feet = V[self.foot_vertices]
        self.base = feet.mean(axis=0)            # rest midpoint between the soles
        self.offsets = feet - self.base           # each sole relative to it
        mesh_height = float(np.ptp(V @ self.up))
        if root:
            self.leg_length = float((deformer.centers[root] - self.base) @ self.up)
        else:
            self.leg_length = 0.5 * mesh_height
        if not self.leg_length > 0:
            self.leg_length = 0.5 * mesh_height

    def slope(self, slope_deg):
        """Height function of a plane sloping down along the walking direction."""
        grade = np.tan(np.radians(slope_deg))
        base, forward = self.base, self.forward
        return lambda P: -grade * ((P - base) @ forward)

    def route(self, path, length):
        """The body's level route as a Path starting at the rest midpoint."""
        if path is None:
            return Path([self.base, self.base + length * self.forward])
        route = Path.of(path)
        level = route.points - np.outer((route.points - self.base) @ self.up, self.up)
        return Path(level - level[0] + self.base, route.kind, "none")

    def _on_route(self, route, s, height):
        """Level point ``(m,3)``, heading rotation ``(m,3,3)`` and ground height ``(m,)`` at arc length ``s``."""
        u = np.clip(s / max(route.length, 1e-12), 0.0, 1.0)
        point, tangent = route.at(u), route.tangent(u)
        tangent = tangent - np.outer(tangent @ self.up, self.up)
        tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
        angle = np.arctan2(np.cross(self.forward, tangent) @ self.up, tangent @ self.forward)
        heading = np.array([rotation_matrix(self.up, a) for a in angle])
        return point, heading, height(point) - height(self.base[None])[0]

    def foot_targets(self, foot, s, lift_phase, route, height, lift):
        """Targets ``(N,3)`` and orientations ``(N,3,3)`` of one foot's sole vertex."""
        point, heading, _ = self._on_route(route, s, height)
        offset = np.einsum("nij,j->ni", heading, self.offsets[foot])
        level = point + offset
        rise = height(level) - height(self.base[None])[0]
        lateral = np.cross(self.up, np.einsum("nij,j->ni", heading, self.forward))
        ahead = level + 1e-3 * np.einsum("nij,j->ni", heading, self.forward) * self.leg_length
        grade = (height(ahead) - height(level)) / (1e-3 * self.leg_length)
        pitch = np.array([rotation_matrix(a, -np.arctan(g)) for a, g in zip(lateral, grade)])
        clearance = lift * np.sin(np.pi * lift_phase)
        return level + np.outer(rise + clearance, self.up), pitch @ heading

    def root_maps(self, s, spread, route, height, bounce):
        """``(N,4,4)`` body maps: travel along the route, follow the ground, sink as the stride opens,
        rise by ``bounce (N,)`` in flight."""
        point, heading, rise = self._on_route(route, s, height)
        leg = self.leg_length
        sink = leg - np.sqrt(np.maximum(leg * leg - (0.5 * spread) ** 2, 0.0))
        maps = np.tile(np.eye(4), (len(s), 1, 1))
        maps[:, :3, :3] = heading
        lifted = point + np.outer(rise - sink + bounce, self.up)
        maps[:, :3, 3] = lifted - np.einsum("nij,j->ni", heading, self.base)
        return maps


def _sole_vertex(V, handle, up):
    """The constrained vertex of ``handle`` nearest the bottom of its centroid: the foot's contact point."""
    active = handle.vertices[handle.weights > 0]
    P = V[active]
    centroid = P.mean(axis=0)
    bottom = centroid - ((centroid - P[np.argmin(P @ up)]) @ up) * up
    return int(active[np.argmin(np.linalg.norm(P - bottom, axis=1))])
