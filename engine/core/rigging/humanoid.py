"""Humanoid rig: handles, joints and walk poses for an upright humanoid mesh, proposed automatically.

1. :func:`engine.core.rigging.bodyframe.detect_frame` finds up, front and left (or takes them given);
2. :func:`engine.core.rigging.joints.detect_joints` places the joints from cross-sections, of the mesh
   itself when it is one closed shell, else of its :func:`engine.core.geometry.proxy.proxy_surface`
   (eyes, clothing layers, segments and props merged into one closed surface);
3. every vertex goes to its nearest bone segment (a straight line between two joints), which
   splits the body into parts (a prop's far end goes with the part holding it); each handle
   is the core of its part, a band along the bone that stays clear of both joints, so the
   Laplacian bends the free zones between handles, and every two handles keep
   :data:`HANDLE_GAP` apart (:data:`UNJOINED_GAP` where parts that share no joint touch: the
   crotch); their rims are painted
   semi-rigid (:data:`TAPER`) so bends spread into them;
4. :func:`engine.core.rigging.walkposes.walk_poses` sculpts the example poses a walk needs, and
   :func:`engine.core.rigging.posingposes.posing_poses` the joint poses an artist poses with, each with
   the chain of poses a drag of each handle may change.

A leg built of three rigid pieces, thigh, shin and shoe as separate shells (a low-poly game
character's), gets its knee and ankle where the pieces overlap and each piece whole as its
handle (:mod:`engine.core.rigging.segments`).

A mesh whose file skin names a humanoid's joints (:mod:`engine.core.rigging.skinrig`) takes its frame,
joints and parts from the skin instead of steps 1 to 3, and joints the user gives replace
the found ones; what the skin carries rigidly (a shell on one joint, or by one part alone up
to its joint: a robot's plates) joins its part's handle whole (:func:`_skin_held`).

The result is plain handles and poses: a starting point users can repaint, edit or extend.
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from engine.core import checks
from engine.core.rigging.bodyframe import Guesses, detect_frame
from engine.core.rigging.handles import Handle
from engine.core.rigging.joints import SIDES, detect_joints
from engine.core.deformation.volume import Caps
from engine.core.geometry.mesh import Mesh, edge_uses
from engine.core.geometry.shells import PIECE_EXTENT, group_boxes, group_diagonals
from engine.core.poses.library import PoseLibrary
from engine.core.geometry.proxy import proxy_surface, surface_samples
from engine.core.geometry.sections import Slicer
from engine.core.rigging.skinrig import JOINT_NAMES, PARENTS, PARTS, body_frame, side_and_kind, skin_rig
from engine.core.rigging.posingposes import posing_poses
from engine.core.rigging.segments import blended_pieces, held_whole, rigid_leg_pieces, skinned_pieces
from engine.core.rigging.walkposes import walk_poses
from engine.errors import RigError

#: Bone segments per part, as joint-name pairs (``{s}`` is the side).
_MID_BONES = {"pelvis": [("pelvis", "spine"), ("left_hip", "right_hip")],
              "chest": [("spine", "chest"), ("chest", "neck"), ("chest", "left_shoulder"),
                        ("chest", "right_shoulder")],
              "head": [("neck", "head_top")]}
_LIMB_BONES = {"thigh": [("hip", "knee")], "shin": [("knee", "ankle")],
               "foot": [("ankle", "toe"), ("heel", "toe")],
               "upper_arm": [("shoulder", "elbow")], "forearm": [("elbow", "wrist")],
               "hand": [("wrist", "fingertip")]}
#: How far the neck may lie from the pelvis across the up axis, fraction of the height: a
#: standing humanoid's within 0.08 (a hunched warrior's 0.16); a chicken's is 0.27 in front,
#: a cyclist's seated on the bike's saddle 0.27 (both walked, at strains 0.2 and 3.7).
HEAD_OVER_HIPS = 0.2
#: Degrees the found up may lie off the up a mesh's file declares (a scan stands a few off;
#: the slicer's own tilt limit is 25).
FILE_UP_DEG = 30.0
#: A shell whose bounding box lies over this fraction of the body shell's diagonal from the
#: body's (a light card, a prop set down beside the character) is a stray: a closed body is
#: sliced without it ...
STRAY_GAP = 0.1
#: ... and without a shell whose bounding-box diagonal is under this fraction of the body's (an
#: eye, teeth, a button, a stud: SMPL with an eye of its own went to the proxy, whose union
#: of the pressed thighs put its hips 8 % of the height low); shoes, clothes, hair and props
#: are larger, and the proxy takes them in.
SMALL_SHELL = 0.1
#: A body shell's holes whose loops span under this fraction of its diagonal (an open neck or
#: cuff, a scan's missing patches) are capped by fans for its sections; a wider opening (a
#: robe's hem, a cut-away body) sends the mesh to the proxy.
SMALL_HOLE = 0.15
#: Limb handles: ``part -> (rotation centre, band of the bone parameter or None, clearance)``.
#: The handle keeps the part's vertices whose parameter along its first bone (0 at the
#: centre joint, 1 at the next) is inside the band, and whose distance from the centre
#: joint is at least ``clearance`` (a fraction of the height).
#: The free zones at hip, knee and ankle are wide (the thigh handle keeps 0.45..0.62 of the
#: thigh, the shin's 0.35..0.60 of the shin): a bend spread over a longer zone compresses the
#: inner side less (refined pose walks, biped: strain 0.28 -> 0.24; the shin's 0.40..0.70
#: before, the ankle's zone short: RobotExpressive 0.31 -> 0.22, Knight 0.39 -> 0.32,
#: Adventurer 0.33 -> 0.31, the others within 0.005).
_LIMB_HANDLES = {"thigh": ("hip", (0.45, 0.62), 0.0), "shin": ("knee", (0.35, 0.60), 0.0),
                 "foot": ("ankle", None, 0.05), "upper_arm": ("shoulder", (0.45, 0.78), 0.0),
                 "forearm": ("elbow", (0.25, 0.80), 0.0), "hand": ("wrist", None, 0.025)}
#: The upper arm's band when the walk holds the arms lowered (``arms_down``): from 0.6 of the
#: arm, so the armpit folds over a longer zone (held arms, worst of the T-posed characters,
#: Ely's underarm: 0.44 with the other band -> 0.35). Arms already down keep the other band:
#: this one's handle, lower, would sit beside the trunk as the arm swings (FAUST 0.28 -> 0.32).
LOWERED_UPPER_ARM = (0.60, 0.85)
#: Trunk handles: ``part -> (rotation centre, joints to keep clear of, clearance, (joint a,
#: joint b, low, high))``: the part's vertices at least ``clearance`` (a fraction of the
#: height) from those joints and whose height lies between ``low`` and ``high`` of the way
#: from joint a's height to joint b's (``None``: no upper bound). Fractions of each trunk
#: segment, not of the height, so a skin's hips (which sit higher, at the femur heads: the
#: pelvis to spine segment is 0.07 to 0.09 of the height instead of SMPL's 0.11) still leave
#: the pelvis a band instead of an empty one (which made the whole pelvis part, crotch
#: included, rigid: Adventurer's crotch strain 0.45); on SMPL the bands stay where they were,
#: 0.04 of the height inside each joint. The chest keeps 0.10 of the height
#: clear of the shoulders: lowering a T-pose's arms then spreads into the side and back of
#: the chest (SMPL, arms held down: shoulder strain 0.30 at 0.06 -> 0.20; refined pose walk
#: 0.32 -> 0.24).
_TRUNK_HANDLES = {"pelvis": ("pelvis", ("left_hip", "right_hip"), 0.06, ("pelvis", "spine", 0.35, 0.65)),
                  "chest": ("spine", ("left_shoulder", "right_shoulder"), 0.10, ("spine", "neck", 0.15, 0.85)),
                  "head": ("neck", (), 0.0, ("neck", "head_top", 0.2, None))}
#: A shell with this share of its vertices farther than :data:`PROP_REACH` of the height from
#: every bone is a prop (a spear, a staff, a shield): a body's surface, even a robe's hem or
#: a coat's flaps, stays closer but for a few vertices.
PROP_SHARE = 0.25
PROP_REACH = 0.2
#: The head bone's reach, fraction of its length (neck to crown), where that is more than
#: :data:`PROP_REACH`: a head is about as wide as it is tall, so a chibi's (more than half
#: the height: Kenney's) hair and face shells, 0.27 of the height from the bone, are no props.
HEAD_REACH = 0.5
#: Sample spacing on a prop's surface, fraction of the longest extent, when finding what holds
#: it: the nearest body vertex to a sample this close to the grip is the hand's.
CONTACT = 0.02
#: A limb's core leaves out another shell's vertices farther from its bone than this many
#: times the limb's radius, the given percentile of the core's distances (:func:`_loose`):
#: the limb's own surface lies within about twice its thinnest fifth ...
LOOSE_REACH = 2.0
LIMB_RADIUS_PERCENTILE = 20
#: ... and, on a limb whose joints were guessed inside a robe or the body, its own shell's
#: beyond this many: such a limb's bone runs through surface that is not the limb's own (a
#: real limb's spread fingers or ankles lie that far from its bone too, so it keeps them).
OWN_LOOSE_REACH = 4.0
#: ... and none of its vertices farther than this fraction of the height from its bones (a
#: robe's surface beside the thighs lies within 0.12, Madara's; a sculpted robe's train or
#: a cart held in a fused hand half the height away is no limb), but for its nearest ones
#: (within :data:`NEAREST_SLACK` times the nearest distance) where none is that close.
GUESSED_REACH = 0.12
NEAREST_SLACK = 1.25
#: Least distance between two handles, fraction of the height: where parts touch away from
#: a joint (the inner thighs at the crotch, the upper arm and the chest at the armpit), two
#: handles would otherwise share edges and tear them apart as they move in opposite ways.
HANDLE_GAP = 0.03
#: ... and between two parts that share no joint (the two thighs, a hand and a thigh, an upper
#: arm and the pelvis): the crotch's short edges between the thighs then bend over a wider
#: zone (4-step walks: Mannequin 0.31 -> 0.27, Michelle 0.304 -> 0.293, Madara 0.83 -> 0.70,
#: FAUST 0.28 -> 0.25). Not between a part and the next along a limb, whose free zone its
#: bands set: 0.05 there too emptied the SMPL hand down to its fingertips (hop retarget
#: 0.50 -> 0.79).
UNJOINED_GAP = 0.05
#: On a mesh too coarse for :data:`HANDLE_GAP` (a 480-vertex body), the share of a core's largest
#: distance from the other cores its vertices must keep: the half of the core farthest away.
COARSE_KEEP = 0.5
#: Width of each handle's rim, fraction of the height: weights rise from 0 at the free zone
#: to 1 across it (:func:`tapered`), so the bend spreads into the handle's edge instead of
#: piling up against a rigid border (refined walks: biped strain 0.39 -> 0.28, SMPL 0.48 -> 0.38).
#: Every handle is tapered, the root and the feet too: a foot rigid to its rim creased the
#: front of the ankle as the swinging foot stays level (Adventurer 0.38 -> 0.33, Michelle's
#: shoes 0.33 -> 0.30), a rigid pelvis the groin (Adventurer's 0.34 -> 0.31), and the feet's
#: sole and toe vertices, far from the ankle, keep weight 1, so planted feet still do not slide.
TAPER = 0.03
#: Plates the skin carries rigidly on the two sides of a leg joint (a robot's thigh and shin
#: plates, touching about 3 % of the height from the knee) bend within this fraction of the
#: height of each other, weights rising from 0 at the other plate, so that the glue keeps them
#: together as the joint turns: rigid, they part by 2 % of the height at a walk's 35 degrees
#: (the robot's walk: 2.15 -> 0.79 %; the Y Bot's pelvis and thigh plates 1.70 %, its shin
#: and foot plates 1.52 %, both -> 0.58 % with the hips and ankles rimmed too).
PLATE_BAND = 0.06
#: The joints whose plates bend at their rims, ``(parent part, child part, rims)``: both plates
#: at the knee, a hinge; only the parent's at the hip and the ankle, which turn every way: a
#: thigh plate's rim, glued to the pelvis's, tore as a Quaternius mech's run swung the thigh
#: 70 degrees (3.5; 0.29 with the pelvis's rim alone). Not at the arms: an elbow's plates also
#: twist with the forearm, and bending rims there wrung like a candy wrapper (the robot's own
#: dance retargeted: elbow section 0.92 and twist 0.93, against its skinning's 1.00 and 0.99).
PLATE_RIMS = (("thigh", "shin", "both"), ("pelvis", "thigh", "parent"), ("shin", "foot", "parent"))
#: A plate's rim bends only where its edges are fine enough to bend over the band: their median
#: length at most this share of it. Across a coarse plate's rim one edge went from weight 0.17
#: to 0.86, and a digitigrade mech's shin plate stretched 0.67 there as its ankle turned.
RIM_EDGE_SHARE = 0.5
#: How much lower than at rest a walk carries the body, fraction of the leg (``walk_options``).
CROUCH = 0.015
#: How high a swinging foot rises, fraction of the leg (``walk_options``; the gait's own
#: default is 0.1): knees still flex about 40 degrees at mid-swing, and compress less behind.
SWING_LIFT = 0.08
#: The knee flexion (degrees, on the surface, at the first mid-swing) a walk aims at
#: (``swing_knee`` of :func:`engine.core.motion.gait.walk`): above it the lift comes down, so
#: the back of the knee and the front of the ankle compress less (refined 4-step walks:
#: Adventurer 0.31 -> 0.30, Ybot 0.31 -> 0.25), well below it the lift rises where the strain
#: allows. Later swings bend 0-3 degrees more. Read from the thigh's and shin's turns
#: (:func:`engine.core.motion.walkmetrics.knee_angles`) since 2026-12-24: the walks bend 4-5
#: degrees less than when rings at the joints read it, and strain less (Mannequin 0.28 -> 0.23).
SWING_KNEE = 37.0
#: Pose weight bounds of the rig's walks, per kind of pose: hip extension and dorsiflexion are
#: negative weights of the flexion poses, and the search may overshoot an example up to twice;
#: knees only flex (a negative knee weight is the hyperextended branch past the straight leg,
#: which the search otherwise takes now and then as a trailing leg straightens: SMPL walks
#: jumped to 0.37 strain with a backward knee).
WALK_BOUNDS = {"hip_flexion": (-1.0, 2.0), "knee_flexion": (0.0, 2.0), "ankle_plantarflexion": (-1.0, 2.0)}


@dataclass
class HumanoidRig:
    """A proposed humanoid rig.

    Attributes
    ----------
    frame : engine.core.rigging.bodyframe.BodyFrame
    joints : dict of str to (3,) float64 array
        Rest joints, mesh units (see :func:`engine.core.rigging.joints.detect_joints`).
    parts : dict of str to (k,) int64 array
        Body part -> vertex ids; the parts partition the vertices.
    handles : list of engine.core.rigging.handles.Handle
        ``pelvis``, ``chest``, ``head`` and per side ``{side}_{thigh,shin,foot,upper_arm,
        forearm,hand}``, centres at their proximal joints; disjoint, :data:`HANDLE_GAP` apart
        (:data:`UNJOINED_GAP` if their parts share no joint),
        weights tapered over their rims (:func:`tapered`).
    poses : list of dict
        Example poses in the API step format: the walk's (:func:`engine.core.rigging.walkposes.walk_poses`),
        then the posing set's.
    hold : dict of str to float
        Pose weights a walk should hold throughout (``{"arms_down": 1.0}`` or ``{}``).
    source : str
        Where the joints came from: ``"skin"`` (the file's), ``"geometry"`` (sections) or
        ``"user"`` (some or all given).
    posing : engine.core.rigging.posingposes.PosingSet
        The posing poses' names, their drag chains per handle and weight bounds.
    notes : list of str
        The guesses made where the mesh did not show: up and front by glTF's convention (no
        legs on any axis: a robe to the floor), an arm hanging by proportion (none free).
    still_arms : tuple of str
        The sides (``"left"``, ``"right"``) whose arm hangs by proportion, fused to the body or
        a robe: walks do not swing it and retargets carry it with the chest (moved, it would
        tear what it is fused to).
    """

    frame: object
    joints: dict
    parts: dict
    handles: list
    poses: list
    hold: dict
    source: str = "geometry"
    posing: object = None
    notes: list = field(default_factory=list)
    still_arms: tuple = ()

    @property
    def sets(self):
        """``{"walk": names, "posing": names}``: the walk's poses and the posing set's."""
        posing = self.posing.names if self.posing else []
        return {"walk": [p["name"] for p in self.poses if p["name"] not in posing], "posing": posing}

    def library(self, centers=None):
        """The poses as a :class:`~engine.core.poses.library.PoseLibrary` (default centres: the handles')."""
        centers = centers or {h.name: h.center for h in self.handles}
        return PoseLibrary.from_steps(self.poses, centers)

    @property
    def leg_length(self):
        """Mean hip-to-ankle distance, mesh units: the leg a level foot swings on."""
        return float(np.mean([np.linalg.norm(self.joints[f"{s}_hip"] - self.joints[f"{s}_ankle"]) for s in SIDES]))

    def walk_options(self):
        """Keyword arguments for :func:`engine.core.motion.gait.walk` in pose mode (add ``library``).

        The body is carried :data:`CROUCH` of :attr:`leg_length` lower than at rest, so the
        planted knee never straightens (it keeps 10 to 20 degrees, as in human stance), and
        swinging feet rise :data:`SWING_LIFT` of it, less where that bends the knee more
        than :data:`SWING_KNEE`, more where it bends much less and the strain allows (drop
        ``swing_knee`` to walk at a lift of your own).
        """
        return {"left_foot": "left_foot", "right_foot": "right_foot", "root": "pelvis",
                "up": self.frame.up.tolist(), "direction": self.frame.front.tolist(),
                "joints": self.joints, "hold": dict(self.hold), "mode": "pose",
                "leg_length": self.leg_length, "crouch": CROUCH * self.leg_length,
                "lift": SWING_LIFT * self.leg_length, "swing_knee": SWING_KNEE,
                "bounds": {**{f"{side}_{kind}": list(pair) for side in SIDES for kind, pair in WALK_BOUNDS.items()},
                           **{name: [0.0, 0.0] for name in self.sets["posing"]}}}   # posing poses stay at rest

    def to_dict(self):
        """Plain data for the protocol: axes, joints, handles and poses."""
        return {"up": self.frame.up.tolist(), "front": self.frame.front.tolist(),
                "left": self.frame.left.tolist(), "height": self.frame.height,
                "joints": {k: v.tolist() for k, v in self.joints.items()},
                "handles": [h.to_dict() for h in self.handles], "poses": self.poses, "hold": self.hold,
                "source": self.source, "sets": self.sets,
                "posing": self.posing.to_dict() if self.posing else None, "notes": list(self.notes),
                "still_arms": list(self.still_arms)}


def rig_humanoid(mesh, up=None, front=None, amplitudes=None, joints=None, use_skin=True):
    """Propose handles, joints and walk poses for an upright humanoid.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
        A humanoid standing upright, arms in a T- or A-pose or held down clear of the body,
        in any unit and orientation; of any number of shells (eyes, clothing layers, segments,
        props in the hands), open or closed, in a robe or not, of a few hundred vertices or more.
    up, front : (3,) array_like, optional
        The character's up axis and facing direction; detected when omitted.
    amplitudes : dict, optional
        Pose amplitudes in degrees (see :data:`engine.core.rigging.walkposes.AMPLITUDES`).
    joints : dict of str to (3,) array_like, optional
        Rest joints (mesh units) to use instead of the found ones, any of
        :data:`engine.core.rigging.skinrig.JOINT_NAMES`; given them all, nothing is detected and the
        frame comes from them (:func:`engine.core.rigging.skinrig.body_frame`).
    use_skin : bool
        Take the frame, joints and parts from the mesh's file skin (``mesh.skin``) when its
        names give a humanoid (:func:`engine.core.rigging.skinrig.skin_rig`); ``False`` places them
        from the geometry.

    Returns
    -------
    HumanoidRig

    Raises
    ------
    engine.errors.RigError
        ``rig_not_humanoid``, ``rig_bad_axis`` (see :mod:`engine.core.rigging.bodyframe`
        and :mod:`engine.core.rigging.joints`; ``rig_not_humanoid`` too when the found neck
        lies more than :data:`HEAD_OVER_HIPS` of the height off the pelvis across up, or, with no
        ``up`` given, the legs found stand more than :data:`FILE_UP_DEG` off the up the mesh's
        file declares, ``mesh.file_up``), ``rig_bad_joints`` (an unknown joint name or a point
        that is not 3 finite numbers), or ``rig_empty_handle`` if a handle would get no vertex.
    """
    if mesh.report.unreferenced_vertices:   # an upload keeps them: loose points take no part in the rig
        return _with_loose_points(mesh, rig_humanoid(_referenced(mesh), up, front, amplitudes, joints, use_skin))
    given, guesses = _given_joints(joints), Guesses()
    skinned = (skin_rig(mesh.vertices, mesh.skin, up, front, mesh.component_labels, mesh.parts)
               if use_skin else None)
    if skinned is not None:
        frame, joints = skinned.frame, {**skinned.joints, **given}
        parts, rigid = _skin_parts(mesh, skinned.parts, joints, guesses), {}
        params = _along_first_bones(mesh.vertices, joints, parts)
        held = _skin_held(mesh, parts, params, skinned.held)
    else:
        frame, joints = _placed(mesh, given, up, front, guesses)
        shells = mesh.component_labels
        pieces = skinned_pieces(mesh.skin, shells)
        parts, _ = segment(mesh.vertices, {**joints, **given}, mesh.faces, shells, pieces)
        joints, parts, legs = rigid_leg_pieces(mesh.vertices, {**joints, **given}, parts, shells, frame.up)
        joints = {**joints, **given}                    # given knees and ankles over the pieces' overlaps
        rigid, held = held_whole(parts, shells, np.union1d(pieces, legs)), {}
        params = _along_first_bones(mesh.vertices, joints, parts)
    if not given:
        _check_upright(joints, frame)
    poses, hold = walk_poses(joints, frame, amplitudes, still=guesses.hanging_arms)   # a fused arm's swing would tear it
    handles = propose_handles(mesh.vertices, joints, parts, params, frame, mesh.edges, lowered="arms_down" in hold,
                              shells=mesh.component_labels, rigid=rigid, guessed=guesses.parts(), held=held,
                              blended=blended_pieces(mesh.skin, mesh.component_labels))
    posing = posing_poses(joints, frame)
    source = "user" if given else "skin" if skinned is not None else "geometry"
    return HumanoidRig(frame, joints, parts, handles, poses + posing.poses, hold, source, posing, guesses.lines,
                       tuple(sorted(guesses.hanging_arms)))


def _referenced(mesh):
    """``mesh`` without the vertices no face uses (its skin and parts follow)."""
    return Mesh(mesh.vertices, mesh.faces, name=mesh.name, skin=mesh.skin, parts=mesh.parts,
                drop_unreferenced=True, file_up=mesh.file_up)


def _with_loose_points(mesh, rig):
    """``rig`` of :func:`_referenced` ``(mesh)`` in ``mesh``'s vertex ids: each vertex no face
    uses joins the part of the nearest one a face uses, and no handle."""
    used = np.unique(mesh.faces)
    loose = np.setdiff1d(np.arange(mesh.n_vertices), used)
    part = np.empty(mesh.n_vertices, dtype=np.int64)
    for k, ids in enumerate(rig.parts.values()):
        part[used[ids]] = k
    part[loose] = part[used[cKDTree(mesh.vertices[used]).query(mesh.vertices[loose])[1]]]
    parts = {name: np.flatnonzero(part == k) for k, name in enumerate(rig.parts)}
    handles = [Handle(h.name, used[h.vertices], h.weights, h.center, h.parent) for h in rig.handles]
    return replace(rig, parts=parts, handles=handles)


def _skin_held(mesh, parts, params, held):
    """Part -> the vertex ids its handle holds rigid, joined after the gaps are kept
    (:func:`propose_handles`' ``held``): the shells the skin carries wholly by one joint of the
    part (:func:`engine.core.rigging.segments.skinned_pieces`: a robot's plate, an eye) and the
    vertices the skin rig found ``held`` (:func:`engine.core.rigging.skinrig.skin_rig`) that are
    still in the part (``parts`` may have come from the geometry, :func:`_skin_parts`) and, on a
    shell that runs on into the child part, not past the handle's band (``params``: each part's
    vertices along its first bone, :data:`_LIMB_HANDLES`), so the far joint still bends clear of
    it (a boot skinned to the shin and the foot, held by the shin down to the ankle, creased
    there: a Quaternius king's walk 0.37 -> 0.52); but no shell that rests on a surface that
    deforms (:func:`_off_the_surface`)."""
    shells = mesh.component_labels
    pieces = held_whole(parts, shells, skinned_pieces(mesh.skin, shells))
    child = {parent: kind for kind, parent in PARENTS.items()}
    out = {}
    for name, ids in parts.items():
        side, kind = side_and_kind(name)
        band = _LIMB_HANDLES.get(kind, (None, None))[1]
        inside = ids
        if band is not None and kind in child:   # on a shell running on into the child part
            on = np.isin(shells[ids], shells[parts[f"{side}_{child[kind]}"]])
            inside = ids[~on | (params[name] <= band[1])]
        kept = np.union1d(pieces.get(name, ids[:0]), np.intersect1d(held.get(name, ids[:0]), inside))
        if len(kept):
            out[name] = kept
    return _off_the_surface(out, shells, mesh.touching)


def _off_the_surface(held, shells, glue):
    """``held`` (part -> vertex ids) without the shells of ``shells (n,)`` whose held vertices
    are glued at rest (``glue (g,2)``) more to other shells' vertices that nothing holds than to
    held ones: such a shell rests on a surface that deforms, and follows it by the glue (shoulder pads
    skinned to the clavicles and held by the chest pinned the skin of the shoulders they rest on
    as the arms swung, a Quaternius king's walk 0.37 -> 0.90; an alien's helmet held by the head
    pinned its shoulders, 0.30 -> 0.51), until none does. Pieces glued mostly to held pieces
    stay held: a robot's plates (let go at a single free contact, a cascade freed the left arm of
    RobotExpressive but not the right)."""
    across = glue[shells[glue[:, 0]] != shells[glue[:, 1]]]
    ends = np.vstack([across, across[:, ::-1]])           # (vertex, its partner on another shell)
    count = shells.max() + 1
    while True:       # a shell let go frees the vertices glued to it: its neighbours may rest on it
        mask = np.zeros(len(shells), dtype=bool)
        mask[np.concatenate([np.zeros(0, dtype=np.int64), *held.values()])] = True
        mine = ends[mask[ends[:, 0]]]
        free = np.bincount(shells[mine[:, 0]], weights=~mask[mine[:, 1]], minlength=count)
        fixed = np.bincount(shells[mine[:, 0]], weights=mask[mine[:, 1]], minlength=count)
        resting = np.flatnonzero(free > fixed)
        if not len(resting):
            return held
        held = {name: kept for name, ids in held.items() if len(kept := ids[~np.isin(shells[ids], resting)])}


def _skin_parts(mesh, parts, joints, guesses):
    """The skin's ``parts``, or, where it leaves a part empty (a long dress weighted to its own
    bones hides the shins, and a VRM chibi was refused with ``rig_empty_handle``), every part
    segmented from the geometry about the skin's ``joints`` (:func:`segment`), said in
    ``guesses``: a limb inside the dress then holds the cloth round it, as a robe's legs do."""
    empty = [name for name in PARTS if not len(parts.get(name, ()))]
    if not empty:
        return parts
    shells = mesh.component_labels
    found, _ = segment(mesh.vertices, joints, mesh.faces, shells, skinned_pieces(mesh.skin, shells))
    guesses.lines.append(f"the skin weights no vertex to the {', '.join(p.replace('_', ' ') for p in empty)} "
                         "(a dress or robe over it?): every part taken from the geometry about the skin's joints")
    return found


def _check_upright(joints, frame):
    """Raise ``rig_not_humanoid`` unless the neck stands over the pelvis: within
    :data:`HEAD_OVER_HIPS` of the height of it, level (across ``frame.up``)."""
    lean = joints["neck"] - joints["pelvis"]
    level = float(np.linalg.norm(lean - (lean @ frame.up) * frame.up)) / frame.height
    if level > HEAD_OVER_HIPS:
        raise RigError(f"the neck lies {level:.2f} of the height off the pelvis across up "
                       f"{np.round(frame.up, 3).tolist()}, not over it (a standing humanoid's within "
                       f"{HEAD_OVER_HIPS}): a bird, a four-legged animal, or a character seated or crouching at "
                       "rest is refused; pass up= and front= if they are wrong, or every joint with joints=",
                       code="rig_not_humanoid", lean=round(level, 3))


def _given_joints(joints):
    """The user's joints ``{name: (3,) float64}``, names checked against the rig's."""
    unknown = sorted(set(joints or {}) - set(JOINT_NAMES))
    if unknown:
        raise RigError(f"unknown joint name(s) {', '.join(map(repr, unknown))}; the rig's joints are "
                       f"{', '.join(JOINT_NAMES)}", code="rig_bad_joints", unknown=unknown)
    return {name: checks.vector(p, f"joint '{name}'", RigError, "rig_bad_joints") for name, p in (joints or {}).items()}


def _placed(mesh, given, up, front, guesses):
    """``(frame, joints)`` from the geometry (:func:`place_joints`, what it guessed into ``guesses``),
    or from the given joints when they are all there (front signed by the toes)."""
    if set(given) != set(JOINT_NAMES):
        frame, joints = place_joints(mesh, up, front, guesses)
        if up is None:
            _check_file_up(mesh, frame)
        return frame, joints
    forward = sum(given[f"{side}_toe"] - given[f"{side}_ankle"] for side in SIDES)
    return body_frame(mesh.vertices, given, forward, up, front), dict(given)


def _check_file_up(mesh, frame):
    """Raise ``rig_not_humanoid`` where the legs stand on another axis than the up the mesh's
    file declares (``mesh.file_up``, glTF's +Y), by more than :data:`FILE_UP_DEG`: a glTF
    character stands on +Y as every viewer shows it, and a pair of legs along another axis is
    a four-legged animal's along its body, or thighs of a figure seated or lying at rest."""
    if mesh.file_up is None:
        return
    off = float(np.degrees(np.arccos(np.clip(frame.up @ mesh.file_up, -1.0, 1.0))))
    if off > FILE_UP_DEG:
        raise RigError(f"the only upright pair of legs found stands on {np.round(frame.up, 3).tolist()}, "
                       f"{off:.0f} degrees off the {np.round(mesh.file_up, 3).tolist()} up its file declares: "
                       "a four-legged animal, or a character seated or lying at rest, is refused; pass up= "
                       "(and front=) if it does stand on that axis", code="rig_not_humanoid", file_up_off=round(off, 1))


def _along_first_bones(V, joints, parts):
    """Per part, its vertices' parameter along the part's first bone, as :func:`segment` gives it."""
    first = {}
    for part, a, b in _bones():
        first.setdefault(part, (joints[a], joints[b] - joints[a]))
    return {part: (V[ids] - first[part][0]) @ first[part][1] / (first[part][1] @ first[part][1])
            for part, ids in parts.items()}


def place_joints(mesh, up=None, front=None, guesses=None):
    """The body frame and joints of ``mesh`` from plane sections (see :func:`rig_humanoid`);
    ``guesses`` (a :class:`~engine.core.rigging.bodyframe.Guesses`, optional) gets what was taken
    where the mesh did not show it (axes by convention, arms by proportion).

    A mesh that is one closed manifold shell is sliced as it is, and so is such a shell with
    others far from it or small (:func:`_closed_body`: strays such as a light card or a prop set
    aside, eyes and teeth, and unused vertices take no part); any other mesh, or one whose own sections show
    no humanoid, is sliced through its :func:`~engine.core.geometry.proxy.proxy_surface`
    (all shells merged into one closed surface). The proxy is the fallback, not the rule: its
    union also fuses parts that only touch, such as pressed-together thighs, which sections of
    the clean surface keep apart.

    Returns
    -------
    frame : engine.core.rigging.bodyframe.BodyFrame
    joints : dict of str to (3,) float64 array
    """
    body = _closed_body(mesh)
    if body is not None:
        try:
            return _frame_and_joints(Slicer(*body), up, front, guesses)
        except RigError:
            pass
    return _frame_and_joints(Slicer(*proxy_surface(mesh.vertices, mesh.faces)), up, front, guesses)


def _frame_and_joints(slicer, up, front, guesses):
    """:func:`place_joints` on one surface; ``guesses`` gets this surface's only if it succeeds."""
    found = Guesses()
    frame = detect_frame(slicer, up, front, found)
    joints = detect_joints(slicer, frame, found)
    if guesses is not None:
        guesses.add(found)
    return frame, joints


def _closed_body(mesh):
    """``(V (k,3), F (m,3))`` of the shell of ``mesh`` with the most faces, its vertices alone
    and its holes capped, if that shell is manifold (no edge on three faces), its holes span
    under :data:`SMALL_HOLE` of its diagonal, and every other shell's
    bounding box lies over :data:`STRAY_GAP` of its diagonal from its own or is under
    :data:`SMALL_SHELL` of it across; else None."""
    shell = mesh.component_labels[mesh.faces[:, 0]]
    mine = shell == np.argmax(np.bincount(shell))
    used, F = np.unique(mesh.faces[mine], return_inverse=True)
    V, F = mesh.vertices[used], F.reshape(-1, 3)
    size = np.linalg.norm(np.ptp(V, axis=0))
    uses = edge_uses(F)[1]
    if (uses > 2).any():
        return None
    if (uses == 1).any():                               # holes: small ones are capped
        caps = Caps(F, len(V))
        if (caps.loop_sizes(V) >= SMALL_HOLE * size).any():
            return None
        V, F = caps.closed(V), caps.faces
        if (edge_uses(F)[1] != 2).any():                 # a pinched hole's fan is no closed surface
            return None
    if not mine.all():
        others = np.unique(shell[~mine], return_inverse=True)[1]       # the other faces' shells
        lo, hi = group_boxes(mesh.vertices[mesh.faces[~mine]].reshape(-1, 3), np.repeat(others, 3))
        apart = np.maximum(lo - V.max(axis=0), V.min(axis=0) - hi).max(axis=1)
        if ((apart <= STRAY_GAP * size) & (np.linalg.norm(hi - lo, axis=1) >= SMALL_SHELL * size)).any():
            return None
    return V, F


def _bones():
    """``[(part, joint a, joint b)]`` of every bone segment, midline first."""
    out = [(part, a, b) for part, bones in _MID_BONES.items() for a, b in bones]
    for side in SIDES:
        out += [(f"{side}_{part}", f"{side}_{a}", f"{side}_{b}")
                for part, bones in _LIMB_BONES.items() for a, b in bones]
    return out


def segment(V, joints, F, shells, pieces=()):
    """Split the vertices by nearest bone segment; a part that no vertex is nearest to (a short
    bone on a coarse mesh) takes the vertex nearest its first bone's middle.

    With the faces ``F (m,3)`` and each vertex's shell ``shells (n,)`` (``mesh.component_labels``)
    a prop rides with the part it is held by: a separate shell with :data:`PROP_SHARE` of its
    vertices farther than :data:`PROP_REACH` of the height from every bone (from the head's,
    :data:`HEAD_REACH` of its length if more) such as a spear, a staff or a shield goes whole
    to the part of the body vertex nearest to its surface (a coat, whose flaps alone reach
    that far, is split by bones like the body). The shells labelled ``pieces`` go whole to the
    part most of their vertices are nearest to.

    Returns
    -------
    parts : dict of str to (k,) int64 array
        Part -> vertex ids.
    params : dict of str to (k,) float array
        Per part, each of its vertices' parameter along the part's first bone (0 at its first
        joint, 1 at its second).
    """
    bones = _bones()
    A = np.array([joints[a] for _, a, _ in bones])
    B = np.array([joints[b] for _, _, b in bones])
    AB = B - A
    t = np.einsum("nbk,bk->nb", V[:, None, :] - A[None], AB) / np.maximum(np.einsum("bk,bk->b", AB, AB), 1e-300)
    closest = A[None] + np.clip(t, 0, 1)[..., None] * AB[None]
    distance = np.linalg.norm(V[:, None, :] - closest, axis=2)
    nearest = np.argmin(distance, axis=1)
    names = list(dict.fromkeys(part for part, _, _ in bones))
    first = {part: next(i for i, (p, _, _) in enumerate(bones) if p == part) for part in names}
    label = np.array([names.index(part) for part, _, _ in bones])[nearest]
    height = np.linalg.norm(joints["head_top"] - 0.5 * (joints["left_heel"] + joints["right_heel"]))
    allowed = np.full(len(bones), PROP_REACH * height)
    head = [k for k, (part, _, _) in enumerate(bones) if part == "head"]
    allowed[head] = np.maximum(allowed[head], HEAD_REACH * np.linalg.norm(AB[head], axis=1))
    _props_ride(V, F, shells, label, (distance / allowed).min(axis=1))
    for k in pieces:
        mine = shells == k
        label[mine] = np.argmax(np.bincount(label[mine]))
    for k, part in enumerate(names):
        if not (label == k).any():      # a coarse mesh may have no vertex nearest a short bone
            label[np.argmin(np.linalg.norm(V - 0.5 * (A[first[part]] + B[first[part]]), axis=1))] = k
    parts = {part: np.flatnonzero(label == k) for k, part in enumerate(names)}
    params = {part: t[parts[part], first[part]] for part in names}
    return parts, params


def _props_ride(V, F, shell, label, reach):
    """Relabel in place (``label (n,)``) the vertices of props, whole shells of ``shell (n,)``
    under half the vertices (see :func:`segment`; a one-shell sculpt pushing a cart, with its
    eyes apart, rode whole on an eye); ``reach (n,)`` is each vertex's distance to its nearest
    bone, as a fraction of that bone's reach (:data:`PROP_REACH`, :data:`HEAD_REACH`)."""
    far = reach > 1.0
    if not far.any():
        return
    counts = np.bincount(shell)
    props = np.flatnonzero((np.bincount(shell, weights=far) >= PROP_SHARE * counts) & (counts < 0.5 * len(shell)))
    held = np.isin(shell, props)
    if held.all():
        return
    body = np.flatnonzero(~held)
    tree = cKDTree(V[body])
    spacing = CONTACT * float(np.ptp(V, axis=0).max())
    for k in props:
        samples = surface_samples(V, F[shell[F[:, 0]] == k], spacing)
        d, j = tree.query(samples if len(samples) else V[shell == k])      # a lone vertex has no surface
        label[shell == k] = label[body[j[np.argmin(d)]]]


def propose_handles(V, joints, parts, params, frame, edges, shells, lowered=False, rigid=None, guessed=(), held=None,
                    blended=()):
    """Handles as part cores clear of the joints (see :data:`_TRUNK_HANDLES`, :data:`_LIMB_HANDLES`)
    and at least :data:`HANDLE_GAP` apart, :data:`UNJOINED_GAP` where their parts share no joint.

    A low-poly mesh may have no vertex in a core's band: the core is then the ring of its part
    nearest the band (:func:`_nearest_band`); and where the gap would leave a core empty, it
    keeps its vertices at least :data:`COARSE_KEEP` of its farthest distance from the other
    cores (each distance over the gap it must keep from that core). No edge of the mesh's ``edges (e,2)`` joins two handles either: on a mesh whose
    edges are longer than the gap (Saxon's crotch, Knight's toes: 3 to 6 % of the height) such
    an edge is stretched by whatever the two handles do, so each handle drops its ends of them
    unless that leaves it empty. ``lowered`` arms (held down through a walk) get the upper-arm
    band :data:`LOWERED_UPPER_ARM`. A shell of the vertices' ``shells (n,)`` labels that a handle
    holds whole is rigid in it (:func:`tapered`). ``rigid`` (part -> vertex ids: the pieces of
    :mod:`engine.core.rigging.segments`) join those parts' handles whole, gap or joining edges
    or not; the other handles keep the gap from them. ``held`` (part -> vertex ids: what the
    skin carries by that part alone, :func:`engine.core.rigging.skinrig.skin_rig`) joins those
    handles rigid after the gaps are kept: it lies on shells of its own, and the gap kept from
    an armband skinned to Ely's forearm, reaching to her shoulder, took a third of her head
    handle. A small shell a handle would hold only in part is left out of it, to ride whole as
    a rigid piece, and so is one of the ``blended`` shells (labels, skinned uniformly over two
    joints) (:func:`_without_split_pieces`).
    """
    rigid = rigid or {}
    cores = _cores(V, joints, parts, params, frame, shells, lowered, guessed)
    cores.update({name: (np.union1d(cores[name][0], ids), cores[name][1]) for name, ids in rigid.items()})
    whole = np.zeros(len(V), dtype=bool)
    whole[np.concatenate([np.zeros(0, dtype=np.int64), *rigid.values()])] = True
    names = list(cores)
    ids = np.concatenate([cores[name][0] for name in names])
    label = np.repeat(np.arange(len(names)), [len(cores[name][0]) for name in names])
    joined = _sharing_a_joint(names)
    apart = np.minimum(_other_distance(V[ids], label, ~np.eye(len(names), dtype=bool)) / HANDLE_GAP,
                       _other_distance(V[ids], label, ~joined, _alone(shells[ids], label)) / UNJOINED_GAP) / frame.height
    kept = {}
    for k, name in enumerate(names):
        mine = label == k
        keep = mine & ((apart >= 1.0) | whole[ids])
        if mine.any() and not keep.any():
            keep = mine & (apart >= COARSE_KEEP * apart[mine].max())
        kept[name] = ids[keep]
    firm = np.zeros(len(V), dtype=bool)
    for name, ids in (held or {}).items():
        kept[name] = np.union1d(kept[name], ids)
        firm[ids] = True
    whole |= firm
    kept = _without_split_pieces(_unjoined(kept, edges, whole), V, shells, whole, blended)
    rims = _plate_rims(kept, firm, V, edges, PLATE_BAND * frame.height)
    return [_handle(name, kept[name], cores[name][1], V, TAPER * frame.height, shells, firm, rims) for name in names]


def _plate_rims(kept, firm, V, edges, band):
    """``(n,)`` weights of what the skin carries rigidly (``firm (n,)`` bool): 1, but on the
    rims of the plates of a leg joint (:data:`PLATE_RIMS`; ``kept``: handle -> vertex ids):
    ``d / band`` at distance ``d`` from the other plate, up to ``band`` (mesh units,
    :data:`PLATE_BAND`), where the rim's ``edges (e,2)`` are fine enough
    (:data:`RIM_EDGE_SHARE`)."""
    weights = np.ones(len(firm))
    edges = edges[firm[edges].all(axis=1)]       # a rim's edges lie on its plate
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    for parent, child, rims in PLATE_RIMS:
        for side in SIDES:
            plates = [kept[part if part == "pelvis" else f"{side}_{part}"] for part in (parent, child)]
            plates = [ids[firm[ids]] for ids in plates]
            if not all(len(ids) for ids in plates):
                continue
            pairs = [(plates[0], plates[1])] + ([(plates[1], plates[0])] if rims == "both" else [])
            for mine, other in pairs:
                d = cKDTree(V[other]).query(V[mine], distance_upper_bound=band)[0]
                rim, plate = np.zeros(len(V), dtype=bool), np.zeros(len(V), dtype=bool)
                rim[mine[d < band]], plate[mine] = True, True
                rim_edges = rim[edges].any(axis=1) & plate[edges].all(axis=1)
                if rim_edges.any() and np.median(length[rim_edges]) <= RIM_EDGE_SHARE * band:
                    weights[mine] = np.minimum(weights[mine], np.minimum(d / band, 1.0))
    return weights


def _unjoined(kept, edges, whole):
    """``kept`` (handle -> vertex ids) without the ends of edges ``(e,2)`` that join two handles,
    a handle keeping them all when it would otherwise be left empty, and every vertex flagged
    ``whole (n,)`` (a rigid piece's) kept."""
    label = np.full(len(whole), -1)
    for k, ids in enumerate(kept.values()):
        label[ids] = k
    a, b = label[edges[:, 0]], label[edges[:, 1]]
    joined = (a >= 0) & (b >= 0) & (a != b)
    ends = np.zeros(len(whole), dtype=bool)
    ends[edges[joined].ravel()] = True
    ends &= ~whole
    return {name: ids if ends[ids].all() else ids[~ends[ids]] for name, ids in kept.items()}


def _without_split_pieces(kept, V, shells, whole, blended=()):
    """``kept`` (handle -> vertex ids) without the vertices of small shells (bounding-box diagonal
    under :data:`engine.core.geometry.shells.PIECE_EXTENT` of the mesh's) and of ``blended``
    shells (labels: :func:`engine.core.rigging.segments.blended_pieces`) that a handle holds only
    in part, unless they are flagged ``whole (n,)``: such a shell (a belt knot, a button, a
    mech's joint ball) is then carried whole (small, as a rigid piece:
    :class:`engine.core.geometry.shells.Pieces`), where the handle's border would split it and
    tear its free half (Madara's belt knots, half in the pelvis handle, stretched 1.65 as the hip
    bent; 4-step walk strain 0.65 -> 0.46 with :data:`engine.core.geometry.shells.PIECE_SLACK`
    at 0.005; a Quaternius mech's shoulder ball, half in the chest handle, 0.58 -> 0.27). A
    handle left empty keeps its blended shells, then its small ones too."""
    counts = np.bincount(shells)
    small = group_diagonals(V, shells) < PIECE_EXTENT * float(np.linalg.norm(np.ptp(V, axis=0)))
    even = np.zeros(len(counts), dtype=bool)
    even[np.asarray(blended, dtype=np.int64)] = True
    trimmed = {}
    for name, ids in kept.items():
        held = np.bincount(shells[ids], minlength=len(counts))
        split = ((held > 0) & (held < counts))[shells[ids]] & ~whole[ids]
        tiny, uniform = split & small[shells[ids]], split & even[shells[ids]]
        trimmed[name] = next((ids[keep] for keep in (~(tiny | uniform), ~tiny) if keep.any()), ids)
    return trimmed


def tapered(V, ids, width, shells=None):
    """``(k,)`` weights of the handle ``ids (k,)``: ``min(1, d / w)`` with ``d`` each vertex's
    distance (mesh units) to the nearest vertex outside the handle and ``w`` the smaller of
    ``width`` and half the largest ``d``, so a thin handle keeps a rigid core.

    With ``shells (n,)`` (each vertex's shell label) a shell the handle holds whole stays
    rigid: an armour plate or a button lying on a limb is not the limb's rim (Madara's hip
    plates, wholly in the thigh handles, took weights from the skin beneath them and
    stretched 1.05 as the hip bent)."""
    outside = np.ones(len(V), dtype=bool)
    outside[ids] = False
    if not outside.any():
        return np.ones(len(ids))
    d = _outside_distance(V, ids, outside)
    weights = np.minimum(1.0, d / min(width, 0.5 * d.max()))
    if shells is not None:
        weights[~np.isin(shells[ids], shells[outside])] = 1.0
    return weights


def _outside_distance(V, ids, outside):
    """``(k,)`` distance from each vertex ``ids (k,)`` to the nearest vertex flagged ``outside (n,)``."""
    # a tree of the outside vertices near the handle only (its box grown by ``reach``): exact
    # whenever every distance found is within ``reach``, else the whole outside is searched
    P = V[ids]
    lo, hi = P.min(axis=0), P.max(axis=0)
    reach = 0.5 * float((hi - lo).max())
    near = outside & np.all((V >= lo - reach) & (V <= hi + reach), axis=1)
    d = cKDTree(V[near]).query(P)[0] if near.any() else np.full(len(P), np.inf)
    if d.max() > reach:
        d = cKDTree(V[outside]).query(P)[0]
    return d


def _sharing_a_joint(names):
    """``(p,p)`` bool: which of the parts ``names`` have a joint in common in their bones
    (:func:`_bones`; a part shares its own)."""
    joints = {name: set() for name in names}
    for part, a, b in _bones():
        if part in joints:
            joints[part] |= {a, b}
    return np.array([[bool(joints[p] & joints[q]) for q in names] for p in names])


def _alone(shells, label):
    """``(k,)`` bool over core points on ``shells (k,)`` with core ``label (k,)``: those on a
    shell that no other core has a point on (a segment: a segmented character's foot)."""
    pairs = np.unique(np.stack([shells, label]), axis=1)
    holders = np.bincount(pairs[0], minlength=shells.max() + 1)
    return holders[shells] == 1


def _other_distance(P, label, others, alone=None):
    """``(k,)`` distance from each point of ``P (k,3)`` to the nearest point whose label is one
    of its own label's ``others`` (``(p,p)`` bool over the labels ``0..p-1``; one tree per
    label, so memory stays linear in the points; inf if none). Points flagged ``alone (k,)``
    (:func:`_alone`) do not see each other: two segments side by side share no edge to tear,
    and the deformer glues them only if their handles are kin (the segmented dummy's feet,
    0.01 of its height apart, kept 58 vertices of 138 in their handles instead of 29)."""
    alone = np.zeros(len(P), dtype=bool) if alone is None else alone
    apart = np.full(len(P), np.inf)
    for k in np.unique(label):
        own = label == k
        for mine, unseen in (own & alone, alone), (own & ~alone, np.zeros_like(alone)):
            theirs = others[k][label] & ~unseen
            if mine.any() and theirs.any():
                apart[mine] = cKDTree(P[theirs]).query(P[mine])[0]
    return apart


def _cores(V, joints, parts, params, frame, shells, lowered=False, guessed=()):
    """``{handle name: (vertex ids, rotation centre)}`` before the handles are set apart; a core
    whose band holds no vertex (a coarse mesh) keeps its part's vertices nearest the band's
    middle (:func:`_nearest_band`), one with no band its whole part. A limb's core leaves out
    what hangs loose around it (:func:`_loose`)."""
    height = frame.height
    h = V @ frame.up
    cores = {}
    for part, (centre, avoid, clearance, (a, b, low, high)) in _TRUNK_HANDLES.items():
        ids = parts[part]
        keep = np.ones(len(ids), dtype=bool)
        for j in avoid:
            keep &= np.linalg.norm(V[ids] - joints[j], axis=1) >= clearance * height
        ha, hb = joints[a] @ frame.up, joints[b] @ frame.up
        u = (h[ids] - ha) / (hb - ha)
        keep &= (u >= low) & (u <= (np.inf if high is None else high))
        if len(u) and not keep.any() and high is not None:
            keep = _nearest_band(u, low, high)
        cores[part] = ids[keep if keep.any() else slice(None)], joints[centre]
    for side in SIDES:
        for part, (centre, band, clearance) in _LIMB_HANDLES.items():
            band = LOWERED_UPPER_ARM if lowered and part == "upper_arm" else band
            name = f"{side}_{part}"
            ids, t = parts[name], params[name]
            keep = np.linalg.norm(V[ids] - joints[f"{side}_{centre}"], axis=1) >= clearance * height
            if band is not None:
                keep &= (t >= band[0]) & (t <= band[1])
                if len(t) and not keep.any():
                    keep = _nearest_band(t, *band)
            ids = ids[keep if keep.any() else slice(None)]
            loose = _loose(V, ids, parts[name], shells, [(joints[f"{side}_{a}"], joints[f"{side}_{b}"])
                                                         for a, b in _LIMB_BONES[part]],
                           GUESSED_REACH * height if name in guessed else None)
            cores[name] = ids[~loose if not loose.all() else slice(None)], joints[f"{side}_{centre}"]
    return cores


def _loose(V, ids, part, shells, bones, guessed_reach=None):
    """``(k,)`` bool over a limb core's vertices ``ids (k,)``: those farther from its ``bones``
    (``[(a (3,), b (3,))]`` segments) than :data:`LOOSE_REACH` times the limb's own radius (the
    :data:`LIMB_RADIUS_PERCENTILE` of the core's distances) on another shell than the one
    holding most of the limb's ``part``, or, if the limb was guessed (legs placed by
    proportion in a robe, an arm hanging fused to it: ``guessed_reach`` given, mesh units),
    :data:`OWN_LOOSE_REACH` times on that one, and any farther than ``guessed_reach`` but
    the nearest (:data:`GUESSED_REACH`). A dress's hem beside the feet, a robe's skirt round the shins, a wide sleeve, or the
    robe and the cart of a one-shell sculpt far from the legs inside is then no part of the
    limb's rigid core: the limbs move inside it, and the Laplacian and its glue carry it (a walk
    of the biped in an open dress to the floor: strain 2.02 -> 0.22; Farmer 2.52 -> 2.07, its
    knee 24 -> 38; with :data:`GUESSED_REACH`, its train out of the feet's handles and its cart
    out of the thighs', 2.00 -> 1.00)."""
    if not len(ids) or not len(part):
        return np.zeros(len(ids), dtype=bool)
    distance = np.min([_to_segment(V[ids], a, b) for a, b in bones], axis=0)
    own = np.argmax(np.bincount(shells[part]))
    guessed = guessed_reach is not None
    reach = np.where(shells[ids] != own, LOOSE_REACH, OWN_LOOSE_REACH if guessed else np.inf)
    radius = np.percentile(distance, LIMB_RADIUS_PERCENTILE)      # 0 on a core lying on its bone
    loose = distance > np.multiply(reach, radius, out=np.full(len(ids), np.inf), where=np.isfinite(reach))
    if guessed:
        far = distance > guessed_reach
        if (loose | far).all():          # nothing that close: its nearest
            far = distance > NEAREST_SLACK * distance.min()
        loose |= far
    return loose


def _to_segment(P, a, b):
    """``(k,)`` distance from each point of ``P (k,3)`` to the segment from ``a`` to ``b`` ``(3,)``."""
    ab = b - a
    t = np.clip((P - a) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(P - (a + t[:, None] * ab), axis=1)


def _nearest_band(t, low, high):
    """``(k,)`` bool: the parameters ``t (k,)`` within half the band's width of the one nearest
    its middle, for a coarse part with none inside ``[low, high]`` (a ring of a low-poly
    upper arm, instead of the whole part up to the armpit)."""
    nearest = t[np.argmin(np.abs(t - 0.5 * (low + high)))]
    return np.abs(t - nearest) <= 0.5 * (high - low)


def _handle(name, ids, centre, V, taper, shells, firm, rims):
    """The rig's handle ``name`` over ``ids``, tapered (:func:`tapered`) but on the vertices
    flagged ``firm (n,)`` (what the skin carries rigidly) weighted ``rims (n,)`` (1, less at the
    rims of a leg joint's plates: :func:`_plate_rims`)."""
    if not len(ids):
        raise RigError(f"handle '{name}' would have no vertex: the body part is too small "
                       "or a joint was misplaced; place the joints about it with joints={name: (x, y, z)} "
                       "(rig.joints lists the found ones), or rig from the geometry with use_skin=False "
                       "if the file's skin gave them", code="rig_empty_handle", handle=name)
    weights = np.where(firm[ids], rims[ids], tapered(V, ids, taper, shells))
    return Handle(name, ids, weights=weights, center=centre, parent=_parent(name))


def _parent(name):
    """The handle that the rig's handle ``name`` hangs from (:data:`PARENTS`), ``None`` for the pelvis."""
    side, part = side_and_kind(name)
    parent = PARENTS[part]
    return None if parent is None else parent if parent in _TRUNK_HANDLES else f"{side}_{parent}"
