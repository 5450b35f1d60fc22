"""Animation: drag constraints moved along paths, deformed frame by frame.

Each frame, every constraint has a target. Two ways to reach it:

- ``mode="pose"`` (the paper's method): the drag search finds example-pose weights that
  bring the constrained handle points to their targets (warm-started from the previous
  frame, continuity term on, blend order fixed at the first frame), then eq. (4) blends
  the handle transforms and the deformer deforms. An optional root map (the body's travel
  along its path) is applied on top of every handle; targets are taken into its frame.
- ``mode="direct"``: each constrained handle follows its target rigidly (translation plus
  an optional orientation); the *riders* (for a walk: every driven handle but the feet)
  follow the root map; every other handle stays at rest and the surface in between follows
  by Laplacian editing. Needs no example poses.

Poses can be *held* (fixed weights through the clip, e.g. arms lowered from a T-pose): they
are left out of the search and blended last in the order, so they act first on the rest
shape and every searched pose acts on top of them.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from engine.core import checks
from engine.core.deformation.deformer import MAX_REFINE, WarmStart
from engine.core.motion.paths import Path
from engine.core.poses.library import PoseLibrary
from engine.core.poses.posespace import DEFAULT_BOUNDS, DEFAULT_ENERGY, Constraint, DragSearch
from engine.core.poses.transforms import rotation_between
from engine.errors import ArgumentError, Cancelled

MODES = ("pose", "direct")
#: Refinement iterations of an animation's first (cold) frame when it refines at all.
COLD_REFINE = 30
#: Refinement iterations a frame for offline work (engine jobs, batches) unless told
#: otherwise: warm-started, ARAP-level shapes at about three solves a frame (bench/quality.py).
OFFLINE_REFINE = 2
#: Frames per second of every animation, walk and export unless told otherwise.
DEFAULT_FPS = 24.0
#: Per-frame energy in pose mode: term (2) as for dragging, plus term (4) for continuity.
ANIMATION_ENERGY = {**DEFAULT_ENERGY, "last": 1e-3}


@dataclass(frozen=True)
class SearchSettings:
    """How pose mode searches the weights of each frame.

    Attributes
    ----------
    energy : dict
        Drag-search energy terms (see :class:`engine.core.poses.posespace.DragSearch`).
    bounds : (float, float), None or dict
        Weights are searched within these (default :data:`~engine.core.poses.posespace.DEFAULT_BOUNDS`,
        rest to example; negative weights bend a pose the other way); None is unbounded; a dict
        gives named poses their own (:meth:`engine.core.poses.posespace.DragSearch.solve`).
    passes : int
        Coordinate passes per frame; a cold start (the first frame) gets ten times as many.
    step : float
        First step of the weight line search.
    library_order : bool
        Blend in library order from the first frame on (parent poses before child poses, as
        eq. (4)'s product is not commutative) rather than the order the first search picks.
    """

    energy: dict = field(default_factory=lambda: dict(ANIMATION_ENERGY))
    bounds: object = DEFAULT_BOUNDS     # (lo, hi), None or {pose: (lo, hi) or None}
    passes: int = 8
    step: float = 0.5
    library_order: bool = False


@dataclass
class Track:
    """A drag constraint on ``vertex`` of ``handle`` moved along ``path`` from ``start`` to ``end`` seconds."""

    handle: str
    vertex: int
    path: Path
    start: float = 0.0
    end: float = 1.0

    def target(self, t):
        span = max(self.end - self.start, 1e-12)
        return self.path.at((t - self.start) / span)[0]


@dataclass
class Animation:
    """Frames of a deformed mesh and what drove them.

    ``vertices (N,n,3) float32``; ``times (N,)`` seconds; ``targets``/``points (N,c,3)``:
    each constraint's target and where its vertex really went; ``weights``: per-frame pose
    weights (pose mode) or ``None``.
    """

    vertices: np.ndarray
    fps: float
    times: np.ndarray
    targets: np.ndarray
    points: np.ndarray
    mode: str
    weights: list = None
    handles: list = field(default_factory=list)

    @property
    def frames(self):
        return len(self.vertices)

    @property
    def errors(self):
        """``(N,c)`` distance of each constrained vertex from its target, mesh units."""
        return np.linalg.norm(self.points - self.targets, axis=2)


def animate(deformer, tracks, duration, fps=DEFAULT_FPS, mode="pose", library=None, energy=None,
            progress=None, cancel=None, bounds=DEFAULT_BOUNDS, refine=0, volume=False):
    """Move constraints along their paths and deform every frame.

    Parameters
    ----------
    deformer : engine.core.deformation.deformer.Deformer
    tracks : list of Track
    duration : float
        Seconds; the animation has ``round(duration * fps) + 1`` frames.
    fps : float
    mode : {"pose", "direct"}
    library : engine.core.poses.library.PoseLibrary
        Required in pose mode.
    energy : dict, optional
        Drag-search energy terms in pose mode; default :data:`ANIMATION_ENERGY`.
    progress : callable(fraction, frame, message), optional
    cancel : callable or threading.Event, optional
        Checked every frame; when set, raises :class:`Cancelled`.
    bounds : (float, float), None or dict
        Pose weight bounds of each frame's search; None is the paper's unbounded search; a
        dict bounds named poses on their own (:meth:`engine.core.poses.posespace.DragSearch.solve`).
    refine, volume
        Deformation quality of every frame, as for :class:`Driver` (0 and False: the paper's).
    """
    return prepare(deformer, tracks, duration, fps, mode, library, energy, bounds, refine, volume)(progress, cancel)


def prepare(deformer, tracks, duration, fps=DEFAULT_FPS, mode="pose", library=None, energy=None,
            bounds=DEFAULT_BOUNDS, refine=0, volume=False):
    """Check everything :func:`animate` would, then return ``run(progress, cancel) -> Animation``.

    Lets a caller (the engine's job system) refuse bad arguments before queuing the work.
    """
    if not tracks:
        raise ArgumentError("an animation needs at least one track", code="animation_no_tracks")
    times = frame_times(duration, fps)
    search = SearchSettings(bounds=bounds) if energy is None else SearchSettings(energy=energy, bounds=bounds)
    driver = Driver(deformer, [t.handle for t in tracks], [t.vertex for t in tracks], mode, library, search,
                    refine=refine, volume=volume)
    targets = np.array([[tr.target(t) for tr in tracks] for t in times])
    return lambda progress=None, cancel=None: driver.run(times, fps, targets, None, None, progress, cancel)


class Driver:
    """Per-frame constraint solving and deformation shared by :func:`animate` and :func:`engine.core.motion.gait.walk`.

    Parameters
    ----------
    deformer : engine.core.deformation.deformer.Deformer
    handles : list of str
        The constrained handle of each constraint ``(c,)`` (a handle may appear more than once).
    vertices : (c,) int array_like
        The constrained vertex of each constraint, in its handle.
    mode : {"pose", "direct"}
    library : engine.core.poses.library.PoseLibrary or None
        Required in pose mode and for held poses.
    search : SearchSettings
        Pose mode's per-frame search.
    riders : list of str, optional
        Handles that follow the root map (on top of the held, and in pose mode the searched,
        poses); default every handle in pose mode and none in direct mode.
    hold : dict of str to float, optional
        Pose weights held through the clip (see the module docstring).
    refine : int
        Refinement iterations per frame (:meth:`engine.core.deformation.deformer.Deformer.deform`), each
        frame warm-started from the last two; the first frame, cold, gets :data:`COLD_REFINE`.
        0 is the paper's method.
    volume : bool
        Keep every frame's enclosed volume (an open mesh's holes capped).
    """

    def __init__(self, deformer, handles, vertices, mode, library, search, riders=None, hold=None, refine=0,
                 volume=False):
        if mode not in MODES:
            raise ArgumentError(f"mode must be one of {MODES}, got {mode!r}", code="animation_bad_mode")
        by_name = {h.name: h for h in deformer.handles}
        for name in list(handles) + list(riders or []):
            if name not in by_name:
                raise ArgumentError(f"no handle named '{name}'; handles are {sorted(by_name)}",
                                    code="unknown_handle")
        if mode == "pose" and (library is None or not len(library)):
            raise ArgumentError("pose mode needs example poses; use mode='direct' without them",
                                code="pose_library_empty")
        self.deformer, self.mode, self.library, self.settings = deformer, mode, library, search
        self.refine = checks.scalar(refine, "refine", ArgumentError, "bad_refine", integer=True, minimum=0,
                                    maximum=MAX_REFINE)
        self.volume = bool(volume)
        self.handles = list(handles)
        if riders is None:
            riders = list(by_name) if mode == "pose" else []
        self.riders = list(dict.fromkeys(r for r in riders if r not in self.handles))
        self.hold = _checked_hold(library, hold)
        self.held = library.blend(self.hold, list(self.hold)) if self.hold else {}
        self.vertices = np.array([int(v) for v in vertices])
        for name, v in zip(self.handles, self.vertices):
            if v not in set(by_name[name].vertices.tolist()):
                raise ArgumentError(f"vertex {v} is not in handle '{name}'", code="constraint_vertex_not_in_handle")
        self.rest_points = deformer.mesh.vertices[self.vertices]
        self._constraints_of = {name: [i for i, h in enumerate(self.handles) if h == name]
                                for name in dict.fromkeys(self.handles)}   # a handle's constraints, for snapping
        self.search = self.order = None
        if mode == "pose":
            searched = _without(library, self.hold)
            self.order = searched.names if search.library_order else None
            self.search = DragSearch(searched, deformer.mesh.vertices, deformer.handles, step=search.step,
                                     bounds=search.bounds)

    def run(self, times, fps, targets, rotations, roots, progress, cancel, periodic=False, snap=None):
        """Deform every frame; ``targets (N,c,3)``, ``rotations (N,c,3,3)`` or None, ``roots (N,4,4)`` or None.

        ``snap (N,c)`` in [0, 1], pose mode: after each frame's search every constrained handle
        moves that share (its constraints' mean) of the least rigid correction putting its
        constraints on their targets (:func:`snapped`). Walks snap planted feet wholly, so
        they stay on their marks even where the leg's poses cannot reach them (a box leg with
        no knee: the free zones above the foot take up the rest), and swinging feet less as
        they rise.

        ``periodic``: the clip is a cycle whose last frame repeats its first, so pose mode first
        searches the cycle once without deforming and starts from the weights that pass ends
        with (those the last frame will start from), as if the cycle had been running, and
        refined frames are each refined cold to convergence (no warm start to break the loop).
        """
        N, n = len(times), self.deformer.mesh.n_vertices
        frames = np.empty((N, n, 3), dtype=np.float32)
        points = np.empty_like(targets)
        weights_log = [] if self.mode == "pose" else None
        roots = np.tile(np.eye(4), (N, 1, 1)) if roots is None else roots
        weights, order = {}, self.order
        warm = WarmStart(restart=True)
        if periodic and self.mode == "pose":
            for f in range(N - 1):   # frame N-1 repeats frame 0: start frame 0 as N-1 will start
                check_cancel(cancel, f"cancelled while searching the cycle, at frame {f} of {N}")
                _, weights, order = self._pose(targets[f], roots[f], weights, order)
        snap = np.zeros(targets.shape[:2]) if snap is None else snap
        for f in range(N):
            check_cancel(cancel, f"cancelled at frame {f} of {N}")
            if self.mode == "direct":
                transforms = self._direct(targets[f], None if rotations is None else rotations[f], roots[f])
            else:
                transforms, weights, order = self._pose(targets[f], roots[f], weights, order, snap[f])
                weights_log.append(weights)
            # a cycle refines every frame to convergence, cold, so its last frame leads back to
            # its first exactly; a clip warm-starts each frame from the two before it
            P = self.deformer.deform(transforms, refine=frame_refine(f, self.refine, cold=periodic), volume=self.volume,
                                     warm=False if periodic else warm)
            frames[f] = P
            points[f] = P[self.vertices]
            if progress is not None:   # a cycle's last frame closes it: the clip keeps N - 1
                shown = N - 1 if periodic else N
                progress((f + 1) / N, f, f"frame {f + 1}/{shown}" if f < shown else "closing the cycle")
        return Animation(frames, fps, times, targets, points, self.mode, weights_log, self.handles)

    def _direct(self, targets, rotations, root):
        transforms = {name: root @ self.held.get(name, np.eye(4)) for name in self.riders}
        for i, (name, p, target) in enumerate(zip(self.handles, self.rest_points, targets)):
            R = np.eye(3) if rotations is None else rotations[i]
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = R, target - R @ p
            transforms[name] = M
        return transforms

    def _pose(self, targets, root, weights, order, snap=None):
        inverse = np.linalg.inv(root)
        local = targets @ inverse[:3, :3].T + inverse[:3, 3]
        constraints = [Constraint(h, x, vertex=int(v)) for h, v, x in zip(self.handles, self.vertices, local)]
        passes = self.settings.passes * (1 if weights else 10)   # a cold start has further to go
        r = self.search.solve(constraints, energy=self.settings.energy, mode="converge", start=weights,
                              last=weights, order=order, max_passes=passes)
        blended = self.library.blend({**r.weights, **self.hold}, r.order + list(self.hold))
        moved = list(dict.fromkeys(self.handles + self.riders))
        transforms = {name: root @ blended.get(name, np.eye(4)) for name in moved}
        for name, mine in (self._constraints_of.items() if snap is not None else ()):
            share = snap[mine].mean()
            if share > 0:
                transforms[name] = snapped(transforms[name], self.rest_points[mine], targets[mine], share)
        return transforms, r.weights, r.order


def snapped(transform, rest, targets, share=1.0):
    """``(4,4)``: ``transform`` followed by ``share`` (in [0, 1]) of the least rigid
    correction that takes the transformed ``rest (k,3)`` points onto ``targets (k,3)``: the
    rotation, about their mean, turning the first point's offset to the last onto the
    targets' (none for one point), then the translation of their mean. Exact at share 1 for
    one point, and for two or more whose targets keep their shape (a rigid foot's sole and toe
    at their rest distance); a share turns by that fraction of the angle and moves that
    fraction of the way (the fractional transform of eq. 4)."""
    moved = rest @ transform[:3, :3].T + transform[:3, 3]
    R = np.eye(3)
    if len(rest) > 1 and np.linalg.norm(moved[-1] - moved[0]) > 0 and np.linalg.norm(targets[-1] - targets[0]) > 0:
        R = rotation_between((moved[-1] - moved[0])[None], (targets[-1] - targets[0])[None])[0]
    R = Rotation.from_rotvec(share * Rotation.from_matrix(R).as_rotvec()).as_matrix()
    centre = moved.mean(axis=0)
    correction = np.eye(4)
    correction[:3, :3] = R
    correction[:3, 3] = centre + share * (targets.mean(axis=0) - centre) - R @ centre
    return correction @ transform


def check_cancel(cancel, message):
    """Raise :class:`~engine.errors.Cancelled` with ``message`` if ``cancel`` (an Event or a
    callable, or None) says so: each frame's cancellation point, searched or deformed."""
    if cancel is not None and (cancel.is_set() if hasattr(cancel, "is_set") else cancel()):
        raise Cancelled(message)


def strain_limited(deformer, frames, limit, cancel=None, worst=None):
    """``frames (N,n,3)`` of ``deformer``'s mesh with each frame's few edges left past the
    strain ``limit`` brought within it by small moves about them, in place
    (:meth:`engine.core.deformation.deformer.Deformer.limit_strain`; frames it would change
    visibly stay as solved); returns ``(N,)`` bool, the frames changed. ``worst (N,)``, each
    frame's largest strain where the caller measured it, spares the frames within the limit."""
    changed = np.zeros(len(frames), dtype=bool)
    for f in range(len(frames)) if worst is None else np.flatnonzero(np.asarray(worst) > limit):
        P = frames[f]
        check_cancel(cancel, f"cancelled limiting the strain of frame {f} of {len(frames)}")
        limited, changed[f] = deformer.limit_strain(P, limit)
        if changed[f]:
            frames[f] = limited
    return changed


def _checked_hold(library, hold):
    """``hold`` as checked weights of poses in ``library`` (``{}`` when none)."""
    if not hold:
        return {}
    if library is None:
        raise ArgumentError("held poses need a pose library", code="pose_library_empty")
    return library.checked_weights(hold)


def _without(library, hold):
    """``library`` itself, or a copy without the ``hold`` poses (which are never searched)."""
    if not hold:
        return library
    kept = [p.to_dict() for p in library.poses if p.name not in hold]
    if not kept:
        raise ArgumentError("every example pose is held; the walk needs poses to search",
                            code="pose_library_empty")
    return PoseLibrary.from_dict({"poses": kept}, library.centers)


def frame_refine(frame, refine, cold=False):
    """Refinement iterations of frame ``frame`` of a clip refined ``refine`` a frame: the first
    frame (every frame with ``cold``) starts cold and gets :data:`COLD_REFINE`; 0 stays 0."""
    if not refine:
        return 0
    return COLD_REFINE if frame == 0 or cold else refine


def frame_times(duration, fps):
    if not np.isfinite(duration) or duration <= 0 or not np.isfinite(fps) or not 0 < fps <= checks.MAX_FPS:
        raise ArgumentError(f"duration and fps must be positive, fps at most {checks.MAX_FPS:g}; got {duration} "
                            f"and {fps}", code="animation_bad_timing")
    return np.arange(int(round(duration * fps)) + 1) / fps
