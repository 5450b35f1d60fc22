"""Which way is up and which way is front on an upright humanoid mesh, found by slicing.

Up: the candidate axes are the mesh's coordinate axes and its principal axes (within
:data:`MAX_TILT_DEG` of a coordinate axis), both signs, among those along which the mesh
extends at least :data:`MIN_EXTENT` of its longest extent
(a body's depth never qualifies). Sliced across an axis from its low end, a standing
humanoid shows two similar loops (the legs, :func:`leg_pair`; a staff planted beside them
may show too) for a long stretch before they merge at the crotch; a T-pose's arm span or a head-down body does not. The axis with the longest such
two-leg stretch is up, provided that stretch covers at least :data:`MIN_LEG_RUN` of the
height; a coordinate axis wins over a principal axis within :data:`TIE` of its score.

Front: the feet point forward. The left-right axis joins the two shin sections; front is
perpendicular to it and to up, signed so that the soles reach further forward than the
ankles and the shins above them; a detected front within :data:`SNAP_DEG` of a coordinate axis is snapped
onto it (meshes are usually modelled axis-aligned, and shins are rarely exactly symmetric).
Left is ``up x front`` (the character's left when it faces front).

A robe or dress to the floor shows no legs on any axis: the character is then taken to stand
as a convention has it (:data:`CONVENTIONS`): glTF's +Y up facing +Z (Blender's, Maya's and
most other exporters write OBJ and FBX so too), else Blender's and 3ds Max's own +Z up facing
-Y (a scan or sculpt saved in a Z-up scene), the first on whose up the mesh is tall and narrows
to a head at its top (:func:`has_head`). Whenever the shins do not show (feet peeping from
under a hem are too short to tell), the front is that of the convention whose up lies nearest
(a given ``up`` too); an up across both needs ``front=``.
Every threshold is a fraction of the height, so any unit works.
"""

from dataclasses import dataclass, field

import numpy as np

from engine.core import checks
from engine.errors import RigError

#: Loops shorter than this fraction of the height (ears, fingers, toes, a shoe's buckle or
#: heel tab) are ignored; an adult's ankle is 0.12 of the height around, a wrist 0.09.
SMALL_LOOP = 0.05
#: Two leg sections are similar when the shorter is at least this fraction of the longer.
LEG_SIMILAR = 0.5
#: Slice spacing when scoring a candidate up axis, fraction of its extent.
SCORE_STEP = 0.01
#: The legs must stay apart for at least this fraction of the height: an adult's for 0.45, a
#: chibi game character's (head a third of the height) for about 0.2.
MIN_LEG_RUN = 0.15
#: Candidate up axes must span at least this fraction of the mesh's longest extent ...
MIN_EXTENT = 0.6
#: ... both measured between these quantiles of the vertices at either end, so a spear or
#: staff held across the body (a few percent of the surface) does not make its axis the longest.
EXTENT_TAIL = 0.02
#: A detected axis this close to a coordinate axis (degrees) is snapped onto it.
SNAP_DEG = 3.0
#: A principal axis tilted more than this from every coordinate axis (degrees) is no candidate:
#: a scan stands a few degrees off, but a four-legged animal shows a pair of legs along a
#: slanted axis (a horse's hind legs at 32 degrees, Spot the cow's at 43); a character that
#: really stands so needs ``up=``.
MAX_TILT_DEG = 25.0
#: Leg-run margin within which an exact coordinate axis is preferred to a principal axis.
TIE = 0.02
#: The trunk and head stand within this fraction of the height of the midline (the middle of
#: the feet); the top of the body is the highest point there, so a spear or staff raised in a
#: hand beside the body does not count in the height.
TRUNK_HALF_WIDTH = 0.15
#: The feet: what lies this fraction of the height above the floor.
FEET = 0.05
#: Up and front when no axis shows legs, ``(name, up, front)`` in the order tried: glTF's (+Y
#: up, facing +Z), then Blender's and 3ds Max's (+Z up, facing -Y).
CONVENTIONS = (("glTF", np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
               ("Blender", np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])))
#: ... each taken only if the mesh's extent along its up is at least this many times its width and
#: depth (between the quantiles of :data:`EXTENT_TAIL`): a robed figure is taller than wide, a
#: T-pose in a robe nearly as wide (arm span about the height), a lying one much less ...
CONVENTION_TALL = 0.9
#: ... and it has a head (:func:`has_head`): in its top 40 % (a chibi's head is a third of its
#: height) its girth widens again by this share above a neck.
HEAD_TOP, HEAD_WIDER = 0.4, 0.1


@dataclass
class BodyFrame:
    """A humanoid's axes and extent.

    ``up``, ``front``, ``left`` ``(3,)`` orthonormal, ``left = up x front``; ``floor`` the
    lowest ``x . up`` over the mesh and ``height`` the extent along ``up`` (mesh units).
    """

    up: np.ndarray
    front: np.ndarray
    left: np.ndarray
    floor: float
    height: float

    def coords(self, P):
        """``(k,3)`` body coordinates ``[left, height above the floor, front]`` of points ``P (k,3)``."""
        P = np.atleast_2d(P)
        return np.stack([P @ self.left, P @ self.up - self.floor, P @ self.front], axis=1)

    def point(self, q):
        """Points ``(k,3)`` (or ``(3,)``) from body coordinates ``q`` as returned by :meth:`coords`."""
        q = np.asarray(q, dtype=np.float64)
        return (q[..., :1] * self.left + (q[..., 1:2] + self.floor) * self.up + q[..., 2:3] * self.front)


@dataclass
class Guesses:
    """What the rig took by convention or proportion where the mesh did not show it.

    ``lines``: one sentence each, for the user; ``hanging_arms``: the sides (``"left"``,
    ``"right"``) whose arm shows no free sections and hangs by proportion; ``robed_legs``:
    whether a robe or skirt hides where the legs join, the crotch placed by proportion.
    """

    lines: list = field(default_factory=list)
    hanging_arms: set = field(default_factory=set)
    robed_legs: bool = False

    def add(self, other):
        """Take in another :class:`Guesses`' lines and flags."""
        self.lines.extend(other.lines)
        self.hanging_arms |= other.hanging_arms
        self.robed_legs |= other.robed_legs

    def parts(self):
        """The limb parts whose joints were guessed inside the body or a robe."""
        legs = [f"{side}_{p}" for side in ("left", "right") for p in ("thigh", "shin", "foot")] if self.robed_legs else []
        return set(legs) | {f"{side}_{p}" for side in self.hanging_arms for p in ("upper_arm", "forearm", "hand")}


def big_loops(section, height):
    """Indices of a section's outer loops at least :data:`SMALL_LOOP` of ``height`` long (holes,
    such as the inside of a shoe or of a robe, have negative areas and never count)."""
    return np.flatnonzero(big_mask(section, height))


def big_mask(section, height, small=SMALL_LOOP):
    """``(k,)`` bool over a section's loops: the outer ones at least ``small`` of ``height``
    long (by default those :func:`big_loops` keeps)."""
    return (section.lengths >= small * height) & (section.areas > 0)


def leg_pair(section, height):
    """Indices ``(2,)`` of a section's pair of legs, or None: its two longest large loops, if
    the shorter is at least :data:`LEG_SIMILAR` of the longer and any other large loop (a staff
    planted beside the feet) lies farther from both than they lie from each other."""
    big = big_loops(section, height)
    if len(big) < 2 or section.lengths[big[1]] < LEG_SIMILAR * section.lengths[big[0]]:
        return None
    legs, others = section.centroids[big[:2]], section.centroids[big[2:]]
    apart = np.linalg.norm(legs[0] - legs[1])
    if (np.linalg.norm(others[:, None] - legs[None], axis=2) <= apart).any():
        return None
    return big[:2]


def leg_run(slicer, axis, low, extent):
    """Fraction of ``extent`` from the low end along ``axis`` over which sections stay two-legged."""
    offsets = low + extent * np.arange(SCORE_STEP, 0.7, SCORE_STEP)
    flags = [leg_pair(s, extent) is not None for s in slicer.sections(axis, offsets)]
    first = next((i for i, f in enumerate(flags[:5]) if f), None)
    if first is None:
        return 0.0
    run = next((i for i, f in enumerate(flags[first:]) if not f), len(flags) - first)
    return run * SCORE_STEP


def given_front(front, up):
    """A given ``front (3,)`` as a unit vector perpendicular to the unit ``up (3,)``, or a coded
    ``rig_bad_axis`` (not a vector, or parallel to up)."""
    front = checks.unit_vector(front, "front", RigError, "rig_bad_axis")
    front = front - (front @ up) * up
    if np.linalg.norm(front) < 1e-6:
        raise RigError("front is parallel to up", code="rig_bad_axis")
    return front / np.linalg.norm(front)


def detect_up(slicer, guesses=None):
    """The up axis ``(3,)`` of the mesh in ``slicer``: the candidate with the longest leg run,
    else (no legs to see) the up of the first of :data:`CONVENTIONS` on which the mesh is tall
    and has a head, with a line in ``guesses`` (a :class:`Guesses`, optional) saying so.

    Raises
    ------
    engine.errors.RigError
        ``rig_not_humanoid`` when no axis shows two legs over :data:`MIN_LEG_RUN` of its extent.
    """
    V = slicer.V
    _, _, axes = np.linalg.svd(V - V.mean(axis=0), full_matrices=False)
    axes = axes[np.abs(axes).max(axis=1) >= np.cos(np.radians(MAX_TILT_DEG))]
    candidates = np.vstack([np.eye(3), -np.eye(3), axes, -axes])
    along = V @ candidates.T
    extents = np.ptp(along, axis=0)
    spans = np.diff(np.quantile(along, [EXTENT_TAIL, 1 - EXTENT_TAIL], axis=0), axis=0)[0]
    runs = np.array([leg_run(slicer, a, (V @ a).min(), e) if d >= MIN_EXTENT * spans.max() else 0.0
                     for a, e, d in zip(candidates, extents, spans)])
    score = runs.max()
    best = candidates[np.flatnonzero(runs >= score - TIE)[0]] if score > 0 else None
    if score >= MIN_LEG_RUN:
        return best
    tall = []
    for name, up, _ in CONVENTIONS:                                 # a robe to the floor
        k = int(np.argmax(up))
        if spans[k] >= CONVENTION_TALL * np.delete(spans[:3], k).max():
            tall.append(_axis_name(up))
            if has_head(slicer, up):
                if guesses is not None:
                    guesses.lines.append(f"no pair of legs on any axis (best run {score:.0%} of the height): "
                                         f"standing on {_axis_name(up)}, as {name} has it; pass up= and front= "
                                         "if it does not")
                return up
    why = (f"no head tops it on {' or '.join(tall)} (its girth never widens again above a neck)" if tall else
           f"the mesh is tall on neither {' nor '.join(_axis_name(up) for _, up, _ in CONVENTIONS)}")
    raise RigError(
        "no upright pair of legs found: sliced along every candidate axis, no end shows two "
        f"separate legs over {MIN_LEG_RUN:.0%} of the height (best {score:.0%}), and {why}; pass up= if "
        "the character stands on a tilted axis, up= and front= if a robe to the floor hides its legs, "
        "or every joint with joints=", code="rig_not_humanoid", leg_run=round(score, 3))


def _axis_name(axis):
    """``"+Y"``, ``"-Y"``...: the name of the coordinate axis ``axis (3,)`` lies along."""
    k = int(np.argmax(np.abs(axis)))
    return ("+" if axis[k] > 0 else "-") + "XYZ"[k]


def has_head(slicer, up):
    """Whether the mesh in ``slicer`` has a head at its top along ``up (3,)``: going up through
    its top :data:`HEAD_TOP`, the longest section loop widens again by :data:`HEAD_WIDER` over
    the narrowest below it (a head above a neck; a blob, a sphere, a box or a tube only narrows
    or keeps its girth)."""
    h = slicer.V @ up
    floor, height = float(h.min()), float(np.ptp(h))
    levels = floor + height * np.linspace(1 - HEAD_TOP, 0.98, 16)
    girth = np.array([s.lengths.max() if len(s.lengths) else 0.0 for s in slicer.sections(up, levels)])
    narrowest = np.minimum.accumulate(girth)
    return bool((girth[1:] > (1 + HEAD_WIDER) * narrowest[:-1]).any())


def leg_sections(slicer, up, floor, height, at):
    """The two leg loops' centroids ``(2,3)`` at ``at`` (fraction of the height), or raise."""
    s = slicer.section(up, floor + at * height)
    pair = leg_pair(s, height)
    if pair is None:
        raise RigError(f"expected two legs at {at:.0%} of the height, found {len(big_loops(s, height))} "
                       "large sections: is up right? pass up= and front=", code="rig_not_humanoid")
    return s.centroids[pair]


def detect_front(slicer, up, floor, height, guesses=None):
    """The front ``(3,)``: across the shins and up, signed so the feet point forward; with no
    shins to see (a robe to the floor), the front of the convention whose up lies nearest the
    line of up (:data:`CONVENTIONS`; glTF's for +Y or -Y) made perpendicular to it (if up is not near that front), with a line in
    ``guesses`` (a :class:`Guesses`, optional)."""
    if leg_pair(slicer.section(up, floor + 0.15 * height), height) is None:
        name, _, front = max(CONVENTIONS, key=lambda c: abs(float(c[1] @ up)))
        if abs(front @ up) >= 0.5:
            raise RigError(f"no shins show the feet's direction, and {_axis_name(front)} ({name}'s front) lies "
                           "along up: pass front= (and up= if that is not up)", code="rig_not_humanoid")
        if guesses is not None:
            guesses.lines.append(f"no shins to show the feet's direction: facing {_axis_name(front)}, as {name} "
                                 "has it; pass front= if not")
        return given_front(front, up)
    shins = leg_sections(slicer, up, floor, height, 0.15)
    across = shins[0] - shins[1]
    across -= (across @ up) * up
    front = np.cross(across, up)
    front /= np.linalg.norm(front)
    V = slicer.V
    sole = V[V @ up < floor + 0.03 * height]
    ankles = slicer.section(up, floor + 0.08 * height)
    pair = leg_pair(ankles, height)
    levels = [shins] if pair is None else [shins, ankles.centroids[pair]]   # feet together at the ankles
    reach = sum(_reach(sole, legs, front) for legs in levels)
    return snapped(front if reach > 0 else -front, SNAP_DEG, normal=up)


def _reach(sole, legs, front):
    """How far along ``front (3,)`` the ``sole (k,3)`` points reach beyond the leg sections'
    centroids ``legs (2,3)`` above them, each sole point taken by its nearer leg, mean of the two
    legs (a box shoe's sole reaches no further than its ankle's section, but beyond the shin's)."""
    side = np.argmin(np.linalg.norm(sole[:, None, :] - legs[None], axis=2), axis=1)
    return float(np.mean([(sole[side == k] @ front).mean() - legs[k] @ front for k in range(2) if (side == k).any()]))


def snapped(axis, degrees, normal=None):
    """The unit ``axis (3,)`` snapped onto the coordinate axis nearest it if that lies within
    ``degrees`` (and is perpendicular to the unit ``normal (3,)``, if given), else ``axis``."""
    k = int(np.argmax(np.abs(axis)))
    near = np.sign(axis[k]) * np.eye(3)[k]
    fits = normal is None or abs(near @ normal) < 1e-9
    return near if fits and near @ axis > np.cos(np.radians(degrees)) else axis


def detect_frame(slicer, up=None, front=None, guesses=None):
    """The :class:`BodyFrame` of the upright humanoid in ``slicer``.

    Parameters
    ----------
    slicer : engine.core.geometry.sections.Slicer
        Built on the mesh's vertices and faces.
    up, front : (3,) array_like, optional
        Given axes; ``front`` is made perpendicular to ``up``. Detected when omitted.
    guesses : Guesses, optional
        Gets a line for each axis taken by convention (:data:`CONVENTIONS`).

    Raises
    ------
    engine.errors.RigError
        ``rig_not_humanoid`` (no legs found), ``rig_bad_axis`` (a given axis is zero, not
        finite, or front parallel to up).
    """
    up = detect_up(slicer, guesses) if up is None else checks.unit_vector(up, "up", RigError, "rig_bad_axis")
    h = slicer.V @ up
    floor, height = float(h.min()), float(np.ptp(h))
    if front is None:
        front = detect_front(slicer, up, floor, height, guesses)
    else:
        front = given_front(front, up)
    left = np.cross(up, front)
    return BodyFrame(up, front, left, floor, body_top(slicer.V, up, left, floor, height) - floor)


def body_top(V, up, left, floor, extent):
    """Height ``x . up`` of the top of the head: the highest of the points ``V (n,3)`` within
    :data:`TRUNK_HALF_WIDTH` of ``extent`` (the whole extent along ``up``) of the midline."""
    h, x = V @ up, V @ left
    mid = np.median(x[h <= floor + FEET * extent])
    band = np.abs(x - mid) <= TRUNK_HALF_WIDTH * extent
    return float(h[band].max()) if band.any() else floor + extent
