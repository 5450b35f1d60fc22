"""Walk cycles: alternating foot tracks over a ground, driven through :class:`engine.core.motion.animation.Driver`.

:func:`walk` is the biped walk; :func:`gait` is its machinery for any foot schedule (runs and
hops come from the shipped ``gaits`` plugin). Feet follow the route (straight, or a path),
planted feet do not slide, the ground may slope or follow a height function. Every clip is
measured for plausibility (:mod:`engine.core.motion.walkmetrics`); an in-place walk is one
periodic cycle on a treadmill.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from engine.core import checks
from engine.core.motion import walkmetrics
from engine.core.motion.animation import (DEFAULT_FPS, Animation, Driver, SearchSettings, check_cancel, frame_times,
                                          strain_limited)
from engine.core.poses.posespace import DEFAULT_BOUNDS
from engine.core.motion.paths import Path
from engine.core.poses.transforms import rotation_matrix
from engine.errors import ArgumentError

#: Pose mode's search in a walk. The feet's targets are reachable by construction, so the
#: energy terms only break ties (fewest poses, closest to the last frame) and must not pull a
#: planted foot off its mark: on a 2 m character 1 mm of error costs ``(1e-3 / 2)^2 = 2.5e-7``,
#: 25 times the continuity term of a weight moving 0.1 in a frame (a heavier ``last`` left
#: planted feet sliding by more than 1 mm, and in-place cycles not closing, on SMPL). The
#: first step is small because weights change by a few hundredths per frame, and a larger one
#: can jump a knee over the straight-leg fold onto its hyperextended branch; parent poses
#: blend before child poses (library order).
WALK_SEARCH = SearchSettings(energy={"sum": 1e-9, "last": 1e-6}, passes=40,
                             step=1.0 / 16, library_order=True)
#: A swinging foot's progress along its stride is ``smoothstep(u ** SWING_LAG)`` at swing
#: phase ``u``: it rises while still behind or under the body and travels fastest late in the
#: swing, so the hip flexes less while the knee is bent (refined SMPL walk with heel-off:
#: crotch strain 0.29 at 1.3, 0.26 at 1.7, 0.25 at 2.2); its clearance is :func:`clearance`.
SWING_LAG = 2.2
#: How the legs reach the ground as the stride opens. Each leg is the straight line from the
#: hip (the root's centre) to the ankle (the foot handle's centre) at rest. The body sinks as
#: far as the leg of a foot *ahead* of it (or under it) needs to reach that foot flat; a foot
#: *behind* it rolls onto the front of its sole (heel-off) until its ankle has risen as far as
#: its leg still lacks, at most ``HEEL_OFF_MAX`` radians, and a swinging foot leaves the
#: ground with that pitch. The legs then stay nearly as straight at double support as at
#: rest, and the thighs open no wider than the stride needs (refined SMPL walk: thighs at
#: double support +23/-2 degrees instead of +27/-14, crotch strain 0.29 -> 0.21 there).
HEEL_OFF_MAX = np.radians(25.0)
#: A walk aiming its knees (``swing_knee``) lowers its lift at most to this share of it ...
MIN_LIFT_SHARE = 0.5
#: ... and, for a knee bent over :data:`RAISE_MARGIN_DEG` less than the aim, raises it at most
#: to this share, where that keeps within the strain limit and, unrefined, :data:`RAISE_SLACK`
#: of the strain before (4-step walks: Quaternius' Cyberpunk knee 27 -> 42 degrees, strain 0.27
#: -> 0.22; Kenney 17 -> 21; a raise kept only within the limit took a box-legged figure, over
#: it already, from 0.35 to 0.44). A refined walk's probes are strain-limited as the walk is,
#: and their limit alone bounds the raise (outside the corpus, a Quaternius goblin's knee 26 ->
#: 37 degrees at 0.30, a platformer's 18 -> 28; Saxon 33 -> 39, the Knight 32 -> 36). The
#: share is 3: a chibi's stubby legs bend their knees little for their lift (the platformer's,
#: a seventh of its height, 28 degrees at twice its lift, 36 at three times; no corpus walk
#: raises its lift that far).
MAX_LIFT_SHARE = 3.0
RAISE_MARGIN_DEG = 5.0
RAISE_SLACK = 0.02
#: A walk whose first swing strains over the limit at its lift trades knee bend for strain:
#: its lift comes down until the knee bends this much (degrees, a degree over the 30 a walk
#: should show), where a probe there strains less (4-step walks: the 480-vertex Knight 0.32 ->
#: 0.29 at the back of its one-ring knee, knee 36 -> 32; Madara 0.78 -> 0.65).
STRAINED_KNEE_DEG = 31.0
#: A walk aimed at a swing knee (``swing_knee``) whose knees bend less than this (degrees) at
#: every mid-swing says so in its warnings: its legs swing stiff (a digitigrade mech's, whose
#: legs bend another way than its knee poses, walked at 0 degrees with nothing said).
STIFF_KNEE_DEG = 10.0
#: Rest joints a walk needs to report knee flexion.
LEG_JOINTS = tuple(f"{side}_{joint}" for side in ("left", "right") for joint in ("hip", "knee", "ankle"))


@dataclass
class Walk(Animation):
    """A walk: an :class:`Animation` plus its gait facts.

    ``stance (N,2) bool`` says when each foot (left, right) is planted; ``max_foot_slide``
    is the largest distance a planted foot's vertex moved during one stance relative to its
    target (which stays put on the ground until it rolls onto its toe behind the body, see
    :data:`HEEL_OFF_MAX`, or moves with the belt of an in-place walk), and
    ``max_foot_error`` the largest distance of a constrained foot vertex from its target,
    mesh units. The first two constraints (``points[:, :2]``) are the soles of the left and
    right feet; pose mode adds their toes.

    Plausibility (:mod:`engine.core.motion.walkmetrics`): ``max_strain`` the largest relative
    edge-length change over the clip, ``strained`` whether it exceeds
    :data:`~engine.core.motion.walkmetrics.STRAIN_LIMIT`; ``max_folded_faces`` the most faces turned
    inside out in one frame; ``knee_flexions (s,)`` the swinging knee's flexion at each
    mid-swing and ``knee_flexion`` their maximum, degrees (``None`` unless ``joints`` were
    given). ``in_place`` clips are one periodic cycle: the frame after the last is the first,
    and ``loop_error`` is the largest distance between the first frame and that next one, as
    a fraction of the character's height. ``warnings``: what a user should check (knees that
    barely bend, :data:`STIFF_KNEE_DEG`).
    """

    stance: np.ndarray = None
    leg_length: float = 0.0
    max_strain: float = 0.0
    strained: bool = False
    max_folded_faces: int = 0
    knee_flexion: float = None
    knee_flexions: np.ndarray = None
    in_place: bool = False
    loop_error: float = None
    warnings: list = field(default_factory=list)

    @property
    def max_foot_slide(self):
        slide = 0.0
        drift = self.points[:, :2] - self.targets[:, :2]
        for foot in range(2):
            planted = self.stance[:, foot]
            start = None
            for f in range(len(planted)):
                if planted[f] and start is None:
                    start = f
                elif not planted[f]:
                    start = None
                if start is not None:
                    slide = max(slide, float(np.linalg.norm(drift[f, foot] - drift[start, foot])))
        return slide

    @property
    def looped(self):
        """``(N+1,n,3)`` frames closed by a copy of the first: key frames for a looping player
        (glTF, whose last key must equal the first for a seamless wrap)."""
        return np.concatenate([self.vertices, self.vertices[:1]])

    @property
    def max_foot_error(self):
        return float(self.errors.max())

    def facts(self):
        """The clip's gait facts as plain numbers (``None`` where not measured), for job results:
        ``max_foot_slide``, ``max_foot_error``, ``max_strain``, ``max_folded_faces``,
        ``knee_flexion``, ``loop_error``, ``warnings`` (list of str)."""
        return {"max_foot_slide": self.max_foot_slide, "max_foot_error": self.max_foot_error,
                "max_strain": self.max_strain, "max_folded_faces": self.max_folded_faces,
                "knee_flexion": self.knee_flexion, "loop_error": self.loop_error, "warnings": list(self.warnings)}


def walk(deformer, left_foot, right_foot, steps=4, step_length=None, slope_deg=0.0, cadence=1.8,
         lift=None, stance=0.6, fps=DEFAULT_FPS, direction=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0),
         ground=None, path=None, root=None, mode="direct", library=None, energy=None,
         progress=None, cancel=None, *, handles=None, in_place=False, hold=None, joints=None,
         leg_length=None, crouch=0.0, bounds=DEFAULT_BOUNDS, refine=0, volume=False, swing_knee=None):
    """Walk a biped: alternate foot tracks on a ground, and deform every frame.

    Parameters
    ----------
    deformer : engine.core.deformation.deformer.Deformer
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
    swing_knee : float, optional
        Degrees, with ``joints``: the knee flexion a walk aims at, at its first mid-swing on
        the deformed surface. A knee bent further has its lift lowered so it bends about this
        much (a knee bent further than a walk needs compresses the back of the knee and the
        front of the ankle: refined walks with the rig's 37, Adventurer 0.31 -> 0.30, Ybot 0.31
        -> 0.25); one bent much less has it raised where the strain allows (:func:`_aimed_lift`).
    stance : float in [0.5, 1)
        Fraction of a foot's gait cycle spent planted.
    fps : float
    direction, up : (3,) array_like
        Walking direction (projected level) and the up axis.
    ground : callable, optional
        ``ground(P (m,3)) -> (m,)`` height along ``up`` at level positions; replaces the slope.
    path : engine.core.motion.paths.Path or (k,3) array_like, optional
        Route of the body on the ground (level); default a straight line along ``direction``.
    root : str, optional
        A pelvis/root handle; its rest height above the soles is the leg length.
    mode : {"direct", "pose"}
        ``"pose"`` drags each foot's sole and toe through the example poses (so the feet keep
        their orientation) with :data:`WALK_SEARCH`: blended in library order, so sculpt
        parent poses (hips) before child poses (knees, ankles).
    library : engine.core.poses.library.PoseLibrary, optional
        Example poses for pose mode (and held poses in either mode).
    energy, progress, cancel
        As for :func:`engine.core.motion.animation.animate`; ``energy`` defaults to
        :data:`WALK_SEARCH`'s.
    handles : list of str, optional
        The handles the walk drives; default all of the deformer's. The feet follow their
        targets; every other driven handle rides with the body (the root map, on top of the
        held poses in direct mode, of the searched and held poses in pose mode); handles not
        driven stay at rest.
    in_place : bool
        One periodic cycle of ``steps`` (even) steps with the body's travel removed: the
        planted foot slides back as on a treadmill and the frame after the last is the first.
        The step period is rounded so the cycle spans whole frames; needs a level, straight
        walk (no ``path``, ``ground`` or slope).
    hold : dict of str to float, optional
        Pose weights held through the clip (e.g. ``{"arms_down": 1}``; see
        :mod:`engine.core.motion.animation`).
    joints : dict of str to (3,) array_like, optional
        Rest ``{left,right}_{hip,knee,ankle}`` points (:data:`LEG_JOINTS`); when given the
        result reports knee flexion.
    leg_length : float, optional
        Mesh units; scales the default stride and lift; default the root's rest height above
        the soles, else half the mesh's height. How far the body sinks as the stride opens
        comes from each leg's rest hip-to-ankle line (see :data:`HEEL_OFF_MAX`).
    crouch : float
        The body is carried this much lower than at rest throughout (mesh units, below half
        the leg length), so the planted knee never straightens: pose mode then never meets
        the straight-leg fold, where a knee pose's two signs reach the same point.
    bounds : (float, float), None or dict
        Pose weight bounds of pose mode's search (default ``[0, 1]``; a rig whose poses bend
        both ways with negative weights, like :func:`engine.core.rigging.humanoid.rig_humanoid`'s,
        passes wider ones per pose in its walk options, see
        :meth:`engine.core.poses.posespace.DragSearch.solve`); None is unbounded.
    refine, volume
        Deformation quality of every frame (:class:`engine.core.motion.animation.Driver`): warm-started
        refinement iterations per frame and volume keeping; 0 and False are the paper's method.
        Refined, a frame a few edges leave past the strain limit is strain-limited last
        (:func:`engine.core.motion.animation.strain_limited`).

    Returns
    -------
    Walk
    """
    checked_steps(steps, in_place)
    if not 0.5 <= stance < 1.0:
        raise ArgumentError("stance must be in [0.5, 1): a walk always has a foot down", code="walk_bad_stance")
    if not (np.isfinite(cadence) and cadence > 0):
        raise ArgumentError("cadence (steps per second) must be positive", code="walk_bad_cadence")
    T = 1.0 / cadence
    if in_place and np.isfinite(fps) and fps > 0:  # whole frames per cycle
        T = max(round(steps * T * fps), steps) / (steps * fps)

    def schedule(leg):
        length = 0.45 * leg if step_length is None else float(step_length)
        if not (np.isfinite(length) and length > 0):
            raise ArgumentError("step_length must be positive and lift non-negative", code="walk_bad_gait")
        swing = 2.0 * T * (1.0 - stance)
        if in_place:
            return FootSchedule.cycle(steps, length, T, swing)
        return FootSchedule.alternating(steps, length, T, swing, 0.25 * T)

    return gait(deformer, left_foot, right_foot, schedule, lift, slope_deg, fps, direction, up, ground, path,
                root, mode, library, energy, progress, cancel, handles=handles, in_place=in_place, hold=hold,
                joints=joints, leg_length=leg_length, crouch=crouch, bounds=bounds, refine=refine, volume=volume,
                swing_knee=swing_knee)


def gait(deformer, left_foot, right_foot, schedule, lift=None, slope_deg=0.0, fps=DEFAULT_FPS,
         direction=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0), ground=None, path=None, root=None, mode="direct",
         library=None, energy=None, progress=None, cancel=None, *, handles=None, in_place=False, hold=None,
         joints=None, leg_length=None, crouch=0.0, bounds=DEFAULT_BOUNDS, refine=0, volume=False, swing_knee=None):
    """Feet moved over a ground by a foot schedule, deformed every frame: :func:`walk`'s machinery
    for any gait (runs, hops: see the shipped ``gaits`` plugin).

    Parameters
    ----------
    schedule : callable(leg_length: float) -> FootSchedule
        Called once the character's leg length (mesh units) is known, so strides can scale with it.
    lift : float, optional
        Foot clearance at mid-swing, mesh units; default 0.1 leg lengths.
    deformer, left_foot, right_foot, slope_deg, fps, direction, up, ground, path, root, mode,
    library, energy, progress, cancel, handles, in_place, hold, joints, leg_length, crouch, swing_knee
        As for :func:`walk`; ``in_place`` needs a periodic schedule (e.g. :meth:`FootSchedule.cycle`).

    Returns
    -------
    Walk
    """
    if not (np.isfinite(slope_deg) and abs(slope_deg) < 60):
        raise ArgumentError("slope_deg must be finite and below 60 degrees", code="walk_bad_slope")
    checked_in_place(in_place, path, ground, slope_deg)
    joints = _checked_joints(joints)
    axes = checked_layout([h.name for h in deformer.handles], left_foot, right_foot, root, handles, direction, up)
    frame = _GroundFrame(deformer, left_foot, right_foot, *axes, root)
    if leg_length is not None:
        frame.leg_length = checks.scalar(leg_length, "leg_length", ArgumentError, "walk_bad_gait", positive=True)
    leg = frame.leg_length
    crouch = checks.scalar(crouch, "crouch", ArgumentError, "walk_bad_gait", minimum=0.0, maximum=0.5 * leg)
    if swing_knee is not None:
        swing_knee = checks.scalar(swing_knee, "swing_knee", ArgumentError, "walk_bad_gait", minimum=0.0, maximum=180.0)
        if joints is None:
            raise ArgumentError("swing_knee needs joints (the rest hips, knees and ankles) to measure the knee",
                                code="walk_bad_gait")
    driven = [h.name for h in deformer.handles] if handles is None else list(handles)
    plan = schedule(leg)
    lift = 0.1 * leg if lift is None else float(lift)
    if not (np.isfinite(lift) and lift >= 0):
        raise ArgumentError("step_length must be positive and lift non-negative", code="walk_bad_gait")
    height = ground if ground is not None else frame.slope(slope_deg)
    route = frame.treadmill(plan.length) if in_place else frame.route(path, plan.length)
    times = frame_times(plan.duration, fps)

    N = len(times)
    planted = np.empty((N, 2), dtype=bool)
    s_feet, lifts = np.empty((N, 2)), np.empty((N, 2))
    for foot in range(2):
        s_feet[:, foot], lifts[:, foot], planted[:, foot] = plan.progress(foot, times)
    s_body = s_feet.mean(axis=1)
    if in_place:  # the body stays at the treadmill's middle, the feet move relative to it
        s_feet += plan.length - s_body[:, None]
        s_body = np.full(N, plan.length)
    behind = s_body[:, None] - s_feet                        # (N,2) each foot behind the body
    drops = np.stack([frame.drop(foot, behind[:, foot]) for foot in range(2)], axis=1)
    sink = np.where(behind <= 0, drops, 0.0).max(axis=1)     # the body reaches the feet ahead of it

    def tracks(lift):
        """Targets ``(N,c,3)`` and orientations ``(N,c,3,3)`` of the feet's constraints for a lift."""
        targets, rotations = np.empty((N, 2, 3)), np.empty((N, 2, 3, 3))
        for foot in range(2):
            targets[:, foot], rotations[:, foot] = frame.foot_targets(foot, s_feet[:, foot], lifts[:, foot],
                                                                      route, height, lift)
            heel_off = np.where(behind[:, foot] > 0, np.maximum(drops[:, foot] - sink, 0.0), 0.0)
            targets[:, foot], rotations[:, foot] = frame.heel_off(foot, targets[:, foot], rotations[:, foot],
                                                                  heel_off)
        if mode == "pose":  # the toes too, so that the search keeps each foot's orientation
            toes = np.einsum("nfij,fj->nfi", rotations, frame.toe_offsets) + targets
            targets, rotations = np.concatenate([targets, toes], axis=1), np.concatenate([rotations] * 2, axis=1)
        return targets, rotations

    roots = frame.root_maps(s_body, sink, route, height, plan.bounce(times) - crouch)
    feet, vertices = [left_foot, right_foot], list(frame.foot_vertices)
    if mode == "pose":
        feet, vertices = feet * 2, vertices + list(frame.toe_vertices)
    search = replace(WALK_SEARCH, bounds=bounds, **({} if energy is None else {"energy": energy}))
    riders = [h for h in driven + ([root] if root else []) if h not in (left_foot, right_foot)]
    driver = Driver(deformer, feet, vertices, mode, library, search, riders=riders, hold=hold, refine=refine,
                    volume=volume)
    snap = np.tile(1.0 - clearance(lifts), (1, len(feet) // 2))   # planted feet wholly, rising ones less
    mids = walkmetrics.mid_swing_frames(planted[:, 0])
    if swing_knee is not None and len(mids):
        end = mids[0] + 1

        def report(fraction, f, message):
            progress(0.0, f, f"aiming the knees, {message} of the first swing")

        def first_swing(height):
            """The walk's frames ``(end,n,3)`` at lift ``height``, up to its first mid-swing."""
            targets, rotations = tracks(height)
            frames = driver.run(times[:end], fps, targets[:end], rotations[:end], roots[:end],
                                None if progress is None else report, cancel, snap=snap[:end]).vertices
            if refine:   # judged as the walk will be
                strain_limited(deformer, frames, walkmetrics.STRAIN_LIMIT, cancel)
            return frames

        lift = _aimed_lift(first_swing, lift, swing_knee, deformer, joints, limited=bool(refine))
    anim = driver.run(times, fps, *tracks(lift), roots, progress, cancel, periodic=in_place, snap=snap)
    if refine and strain_limited(deformer, anim.vertices, walkmetrics.STRAIN_LIMIT, cancel).any():
        anim.points = anim.vertices[:, driver.vertices].astype(anim.points.dtype)   # as limited
    check_cancel(cancel, "cancelled before the clip was measured")
    return _assessed(Walk(**vars(anim), stance=planted, leg_length=leg, in_place=bool(in_place)),
                     deformer, frame.up, joints, swing_knee)


def _aimed_lift(first_swing, lift, swing_knee, deformer, joints, limited=False):
    """The lift (mesh units) at which the left knee bends about ``swing_knee`` degrees at its
    first mid-swing, on the deformed surface of ``deformer``'s mesh
    (:func:`walkmetrics.leg_knee_angles`).

    ``first_swing(lift)`` runs the walk up to that frame (a probe); the knee's bend grows about
    as the square root of the lift, so one step lands near the aim. A knee bent further than
    the aim gets a lift down to :data:`MIN_LIFT_SHARE` of ``lift``. One bent
    :data:`RAISE_MARGIN_DEG` less gets a lift up to :data:`MAX_LIFT_SHARE` of it, kept only if
    a second probe stays within the strain limit and, unless ``limited`` (the probes'
    frames strain-limited, as a refined walk's are), :data:`RAISE_SLACK` of the first probe's
    strain (a coarse knee whose back would fold keeps its lift; a probe sees the first swing
    only). A first probe over the strain limit lowers the lift further, to bend the knee
    :data:`STRAINED_KNEE_DEG`, where a probe there strains less. A probe starts cold, as a
    clip does, also for a cycle in place (whose run starts from the weights its cycle ends
    with), and for a refined walk is strain-limited as the walk will be, so that the first
    probe is over the limit only where the limiter leaves a frame as solved; its frames go to
    the walk's progress at fraction 0."""
    mesh = deformer.mesh

    def probe(height):
        frames = first_swing(height)
        knee = walkmetrics.leg_knee_angles(mesh.vertices, frames[-1:], joints, "left", deformer.handles)[0]
        return knee, float(walkmetrics.edge_strain(mesh, frames).max())

    knee, strain = probe(lift)
    if not np.isfinite(knee) or knee <= 0:
        return lift

    def bending(degrees):
        return lift * float(np.clip((degrees / knee) ** 2, MIN_LIFT_SHARE, MAX_LIFT_SHARE))

    aimed = bending(swing_knee)
    if aimed > lift and knee < swing_knee - RAISE_MARGIN_DEG:
        _, raised = probe(aimed)
        ceiling = walkmetrics.STRAIN_LIMIT if limited else min(walkmetrics.STRAIN_LIMIT, strain + RAISE_SLACK)
        return aimed if raised <= ceiling else lift
    aimed = min(aimed, lift)
    least = bending(min(STRAINED_KNEE_DEG, swing_knee))
    if strain <= walkmetrics.STRAIN_LIMIT or least >= aimed:
        return aimed
    _, lowered = probe(least)
    return least if lowered < strain else aimed


def clearance(lift_phase):
    """A swinging foot's clearance, fraction of the lift, at swing phase ``lift_phase`` in
    [0, 1] (0 when planted): it rises as ``sin(pi u)`` and comes down as its square, so the
    foot lands softly, with no downward speed."""
    u = np.asarray(lift_phase, dtype=np.float64)
    arch = np.sin(np.pi * u)
    return np.where(u > 0.5, arch * arch, arch)


def checked_steps(steps, in_place=False):
    """Raise ``walk_bad_steps`` unless ``steps`` is a positive integer (even for an in-place cycle)."""
    if not (isinstance(steps, (int, np.integer)) and steps >= 1):
        raise ArgumentError("steps must be a positive integer", code="walk_bad_steps")
    if in_place and steps % 2:
        raise ArgumentError("an in-place cycle needs an even number of steps (left and right)",
                            code="walk_bad_steps")


def checked_in_place(in_place, path=None, ground=None, slope_deg=0.0):
    """Raise ``walk_in_place_conflict`` for an in-place cycle with a route, a ground or a slope."""
    if in_place and (path is not None or ground is not None or slope_deg != 0):
        raise ArgumentError("an in-place walk is level and straight: drop path, ground and slope_deg",
                            code="walk_in_place_conflict")


def checked_layout(names, left_foot, right_foot, root=None, handles=None, direction=(0.0, 0.0, 1.0),
                   up=(0.0, 1.0, 0.0)):
    """Check a gait's handles and axes before any work: ``names`` are the mesh's handles.

    Returns ``(up, forward)``, unit ``(3,)`` arrays (``forward``: ``direction`` made level).

    Raises
    ------
    ArgumentError
        ``unknown_handle`` for a foot, root or driven handle the mesh lacks;
        ``walk_bad_direction`` for a zero ``up`` or ``direction``, or one along ``up``.
    """
    roles = [("left_foot", left_foot), ("right_foot", right_foot), ("root", root)]
    for role, name in roles + [("handles", name) for name in (handles or ())]:
        if name is not None and name not in names:
            raise ArgumentError(f"no handle named '{name}' ({role}); handles are {sorted(names)}",
                                code="unknown_handle")
    up = checks.unit_vector(up, "up", ArgumentError, "walk_bad_direction")
    direction = checks.unit_vector(direction, "direction", ArgumentError, "walk_bad_direction")
    level = direction - (direction @ up) * up
    if np.linalg.norm(level) < 1e-6:
        raise ArgumentError(f"direction {direction.round(6).tolist()} is along up {up.round(6).tolist()}: "
                            "a walk needs a direction across the ground", code="walk_bad_direction")
    return up, level / np.linalg.norm(level)


def _checked_joints(joints):
    """The :data:`LEG_JOINTS` of ``joints`` as ``(3,)`` arrays, or ``None`` when not given."""
    if joints is None:
        return None
    if not isinstance(joints, dict) or not set(LEG_JOINTS) <= set(joints):
        raise ArgumentError(f"joints must be a map with {list(LEG_JOINTS)}", code="walk_bad_joints")
    return {name: checks.vector(joints[name], f"joints['{name}']", ArgumentError, "walk_bad_joints")
            for name in LEG_JOINTS}


def _assessed(clip, deformer, up, joints, swing_knee=None):
    """``clip`` with its plausibility measured on ``deformer``'s mesh (knees by its thigh and
    shin handles, where it has them; a warning where they bend under :data:`STIFF_KNEE_DEG`
    though ``swing_knee`` degrees were aimed at); an in-place clip loses its closing frame."""
    mesh = deformer.mesh
    if clip.in_place:
        clip.loop_error = float(np.linalg.norm(clip.vertices[-1] - clip.vertices[0], axis=1).max()
                                / np.ptp(mesh.vertices @ up))
        for name in ("vertices", "times", "targets", "points", "stance"):
            setattr(clip, name, getattr(clip, name)[:-1])
        clip.weights = clip.weights[:-1] if clip.weights is not None else None
    clip.max_strain = float(walkmetrics.edge_strain(mesh, clip.vertices).max())
    clip.strained = clip.max_strain > walkmetrics.STRAIN_LIMIT
    clip.max_folded_faces = int(walkmetrics.folded_faces(mesh, clip.vertices).max())
    if joints is not None:
        clip.knee_flexions = walkmetrics.knee_flexion_at_mid_swing(mesh.vertices, clip.vertices, joints, clip.stance,
                                                                   deformer.handles)
        clip.knee_flexion = float(clip.knee_flexions.max()) if len(clip.knee_flexions) else None
        if swing_knee is not None and clip.knee_flexion is not None and clip.knee_flexion < STIFF_KNEE_DEG:
            clip.warnings.append(f"the knees barely bend ({max(clip.knee_flexion, 0.0):.0f} degrees at mid-swing, aimed at "
                                 f"{swing_knee:.0f}): the legs may bend another way than the knee poses (a "
                                 "digitigrade leg) or the knee joints be misplaced; check rig.joints, or pass a lift")
    return clip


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

    @classmethod
    def cycle(cls, steps, step_length, T, swing):
        """A periodic, steady walk of ``steps`` (even) steps over ``steps * T`` seconds: the left
        foot starts one step behind the right and swings at once; step ``k`` moves foot
        ``k % 2`` by a stride (two step lengths) during ``[k T, k T + swing]``, ``swing <= T``.
        The clip's last instant repeats its first, one cycle further on."""
        windows = [[], []]
        for k in range(steps):
            start = k * step_length
            windows[k % 2].append((k * T, k * T + swing, start, start + 2 * step_length))
        return cls(windows, steps * T, (steps + 3) * step_length)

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
        windows = self.windows[foot]
        s = np.full(len(times), windows[0][2] if windows else 0.0)  # where the foot starts
        u = np.zeros(len(times))
        planted = np.ones(len(times), dtype=bool)
        for t0, t1, a, b in windows:
            s[times >= t1] = b
            swinging = (times > t0) & (times < t1)
            phase = (times[swinging] - t0) / (t1 - t0)
            q = phase ** SWING_LAG
            s[swinging] = a + (b - a) * q * q * (3 - 2 * q)
            u[swinging] = phase
            planted[swinging] = False
        return s, u, planted


class _GroundFrame:
    """The biped's rest layout relative to the ground: feet points, directions, leg length."""

    def __init__(self, deformer, left_foot, right_foot, up, forward, root):
        by_name = {h.name: h for h in deformer.handles}
        self.up, self.forward = up, forward          # unit (3,), from checked_layout
        V = deformer.mesh.vertices
        self.foot_vertices = [sole_vertex(V, by_name[name], self.up) for name in (left_foot, right_foot)]
        self.toe_vertices = [_toe_vertex(V, by_name[name], self.forward, sole)
                             for name, sole in zip((left_foot, right_foot), self.foot_vertices)]
        self.toe_offsets = V[self.toe_vertices] - V[self.foot_vertices]   # (2,3) sole to toe
        feet = V[self.foot_vertices]
        self.base = feet.mean(axis=0)            # rest midpoint between the soles
        self.offsets = feet - self.base           # each sole relative to it
        self.leg_length = _rest_leg(V, feet, self.up, deformer.centers[root] if root else None)
        # each leg from hip to ankle (the foot handle's centre), and where a foot rolls onto its toe
        hip = deformer.centers[root] if root else self.base + self.leg_length * self.up
        ankles = np.array([deformer.centers[name] for name in (left_foot, right_foot)])
        self.ankle_offsets = ankles - feet                                     # (2,3) sole to ankle
        self.hip_ahead = (hip - ankles) @ self.forward                         # (2,)
        self.hip_above = (hip - ankles) @ self.up
        self.hip_reach = np.hypot(self.hip_ahead, self.hip_above)
        self.toe_rockers = np.array([V[_rocker_vertex(V, by_name[name], self.up, self.forward)]
                                     for name in (left_foot, right_foot)]) - feet  # (2,3) sole to toe rocker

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

    def treadmill(self, length):
        """A straight level route along the walking direction centred on the rest midpoint: an
        in-place walk keeps its body at arc length ``length`` (the middle)."""
        return Path([self.base - length * self.forward, self.base + length * self.forward])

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
        return level + np.outer(rise + lift * clearance(lift_phase), self.up), pitch @ heading

    def drop(self, foot, behind):
        """``(N,)`` how much lower than at rest the hip must be for one straight leg to reach its
        flat foot, ``behind (N,)`` the body along the route (mesh units; 0 where it reaches)."""
        ahead = behind + self.hip_ahead[foot]
        reach = self.hip_reach[foot]
        return np.maximum(self.hip_above[foot] - np.sqrt(np.maximum(reach * reach - ahead * ahead, 0.0)), 0.0)

    def heel_off(self, foot, sole, orientation, rise):
        """Sole targets ``(N,3)`` and orientations ``(N,3,3)`` of a foot rolled onto its toe so that
        its ankle rises by ``rise (N,)`` (at most :data:`HEEL_OFF_MAX`)."""
        to_ankle = self.ankle_offsets[foot] - self.toe_rockers[foot]
        behind, above = -(to_ankle @ self.forward), to_ankle @ self.up
        # pitching the toe down by t about the rocker raises the ankle by behind sin t - above (1 - cos t)
        radius = max(float(np.hypot(behind, above)), 1e-12)
        pitch = np.arcsin(np.clip((rise + above) / radius, -1.0, 1.0)) - np.arctan2(above, behind)
        pitch = np.clip(pitch, 0.0, HEEL_OFF_MAX)
        lateral = np.cross(self.up, orientation @ self.forward)
        lateral /= np.linalg.norm(lateral, axis=1, keepdims=True)   # unit, on slopes too
        roll = np.array([rotation_matrix(a, t) for a, t in zip(lateral, pitch)])
        rocker = orientation @ self.toe_rockers[foot]
        return sole + rocker - np.einsum("nij,nj->ni", roll, rocker), roll @ orientation

    def root_maps(self, s, sink, route, height, bounce):
        """``(N,4,4)`` body maps: travel along the route, follow the ground, ``sink (N,)`` lower,
        rise by ``bounce (N,)`` in flight."""
        point, heading, rise = self._on_route(route, s, height)
        maps = np.tile(np.eye(4), (len(s), 1, 1))
        maps[:, :3, :3] = heading
        lifted = point + np.outer(rise - sink + bounce, self.up)
        maps[:, :3, 3] = lifted - np.einsum("nij,j->ni", heading, self.base)
        return maps


def rest_leg(V, handles, left_foot, right_foot, up, root_center=None):
    """The rest leg length (mesh units) a walk of these feet takes unless given ``leg_length``.

    Parameters
    ----------
    V : (n,3) float array
        Rest positions.
    handles : dict of str to engine.core.rigging.handles.Handle
    left_foot, right_foot : str
    up : (3,) float array
        Unit up.
    root_center : (3,) float array, optional
        The root handle's rest centre.
    """
    feet = V[[sole_vertex(V, handles[name], up) for name in (left_foot, right_foot)]]
    return _rest_leg(V, feet, up, root_center)


def checked_lengths(leg, crouch=0.0):
    """Raise ``walk_bad_gait`` for a leg of ``leg`` mesh units that cannot walk: a zero leg (a
    mesh flat along up: strides, lifts and the ground's grade all scale with it), or a
    ``crouch`` beyond half the leg, as :func:`walk` would once running: for the engine to
    refuse them before a job is queued."""
    if not leg > 0:
        raise ArgumentError("the mesh has no height along up, so the walk has no leg length: give the right up "
                            "or a leg_length", code="walk_bad_gait")
    checks.scalar(crouch, "crouch", ArgumentError, "walk_bad_gait", minimum=0.0, maximum=0.5 * leg)


def _rest_leg(V, feet, up, root_center):
    """The root's centre above the soles' midpoint, else (or if not above) half the mesh's height."""
    leg = 0.0 if root_center is None else float((root_center - feet.mean(axis=0)) @ up)
    return leg if leg > 0 else 0.5 * float(np.ptp(V @ up))


def sole_vertex(V, handle, up):
    """The constrained vertex of ``handle`` nearest the bottom of its centroid: the foot's contact point."""
    active = handle.vertices[handle.weights > 0]
    P = V[active]
    centroid = P.mean(axis=0)
    bottom = centroid - ((centroid - P[np.argmin(P @ up)]) @ up) * up
    return int(active[np.argmin(np.linalg.norm(P - bottom, axis=1))])


def _rocker_vertex(V, handle, up, forward):
    """The front of the bottom of ``handle`` (within a tenth of its height of its lowest point):
    where a foot rolls onto its toe."""
    active = handle.vertices[handle.weights > 0]
    h = V[active] @ up
    bottom = active[h <= h.min() + 0.1 * np.ptp(h)]
    return int(bottom[np.argmax(V[bottom] @ forward)])


def _toe_vertex(V, handle, forward, sole):
    """The vertex of ``handle`` at full weight farthest from its ``sole`` vertex along
    ``forward``, ahead or behind: the tip of the foot, or the heel where the sole vertex lies
    under the toes (a low-poly foot whose handle is mostly its toe block: Saxon's tip is 0.001
    of the height ahead of it, beside it, so a drag of the two left the foot's pitch free)."""
    rigid = handle.vertices[handle.weights == handle.weights.max()]
    return int(rigid[np.argmax(np.abs((V[rigid] - V[sole]) @ forward))])
