"""The joint poses an artist poses a humanoid with, sculpted as ordinary stored handle transforms.

Like :mod:`engine.core.rigging.walkposes`, every pose is plain data in the API's step format (see
:meth:`engine.core.poses.library.PoseLibrary.from_steps`): a rotation of a set of handles about a rest
joint, editable like any sculpted pose. One pose per degree of freedom, uncoupled, so a drag
moves one chain (:attr:`PosingSet.chains`). A weight of 1 is the joint turned by its amplitude
(:data:`AMPLITUDES`, degrees); joints that go both ways take negative weights for the other
direction (:data:`BOUNDS`), as the walk poses do for extension. Axes come from the character's
frame (``up``, ``front``, ``left``) and its rest limb directions; ``sign`` below is +1 on the
left and -1 on the right, so both sides turn mirror-like for the same weight.

Per side (``left``/``right``), the arm (upper arm, forearm, hand):

- ``<side>_shoulder_elevation``: the whole arm raised (a shrug) about the midline at shoulder
  height, as the collarbone turns; negative lowers it;
- ``<side>_shoulder_flexion``: the arm forward about the shoulder (axis ``arm x front``),
  negative backward (extension);
- ``<side>_shoulder_abduction``: the arm out and up in the frontal plane (axis ``sign * front``),
  negative towards the body;
- ``<side>_shoulder_rotation``: the arm about the upper arm's own axis, positive inwards;
- ``<side>_elbow_flexion``: forearm and hand forward about the elbow (flexion only);
- ``<side>_forearm_twist``: the hand about the forearm's axis, positive inwards (pronation),
  half of it taken by the forearm handle so the twist spreads over elbow and wrist;
- ``<side>_wrist_flexion``: the hand towards the palm (which faces down and towards the body in
  a T- or A-pose), negative extension;
- ``<side>_arm_fold``: the hand drawn straight towards the shoulder, the elbow bending forward
  and the shoulder turning back (:func:`_fold`): from a straight arm, elbow and shoulder alone
  move the hand across the shoulder-hand line to first order, and neither a coordinate step
  nor a Gauss-Newton step finds the way in, as with the walk's knee lift.

The leg (thigh, shin, foot):

- ``<side>_thigh_flexion``: the leg forward about the hip, negative backward (the walk's
  ``<side>_hip_flexion`` also swings the arms, and keeps the foot level);
- ``<side>_hip_abduction``: the leg out sideways, negative across;
- ``<side>_hip_rotation``: the leg about the thigh's axis, positive inwards;
- ``<side>_knee_bend``: shin and foot backward about the knee (flexion only);
- ``<side>_ankle_flexion``: the foot toe-down (plantarflexion), negative toe-up;
- ``<side>_leg_fold``: the foot drawn straight up towards the hip, the knee bending back.

The trunk: ``spine_bend`` (forward), ``spine_side_bend`` (towards the left) and ``spine_twist``
(the front turned towards the left) move the chest, the head and both arms, about the spine
joint but for the side bend, which leans over the hips (about the pelvis joint, their
midpoint): a hand lifted past its arm's reach then takes more of the way from the lean and
less from the shoulder (SMPL hand raised 30 cm: armpit strain 0.32 -> 0.27 with the tiers
below; alone, the side bend strains the waist about alike per centimetre the shoulder moves);
``neck_bend``, ``neck_side_bend`` and ``head_turn`` move the head about the neck.
"""

from dataclasses import dataclass

import numpy as np

from engine.core import checks
from engine.core.rigging.joints import SIDES
from engine.core.rigging.walkposes import ARM, LEG, _pose, _rotate
from engine.errors import ArgumentError

#: Amplitude of each kind of pose (the joint turned at weight 1), degrees.
AMPLITUDES = {"shoulder_elevation": 30.0, "shoulder_flexion": 90.0, "shoulder_abduction": 90.0,
              "shoulder_rotation": 90.0, "elbow_flexion": 140.0, "forearm_twist": 80.0, "wrist_flexion": 70.0,
              "thigh_flexion": 90.0, "hip_abduction": 45.0, "hip_rotation": 45.0, "knee_bend": 130.0,
              "ankle_flexion": 40.0, "spine_bend": 45.0, "spine_side_bend": 30.0, "spine_twist": 40.0,
              "neck_bend": 40.0, "neck_side_bend": 30.0, "head_turn": 70.0, "arm_fold": 120.0, "leg_fold": 120.0}
#: Weight bounds of each kind of pose in a drag: ``(-1, 1)`` where the joint goes both ways,
#: ``(0, 1)`` for elbow and knee, which only flex (the negative branch bends them backwards).
BOUNDS = {kind: (0.0, 1.0) if kind in ("elbow_flexion", "knee_bend", "arm_fold", "leg_fold") else (-1.0, 1.0)
          for kind in AMPLITUDES}
SPINE = ("spine_bend", "spine_side_bend", "spine_twist")
NECK = ("neck_bend", "neck_side_bend", "head_turn")
#: The tiers of a drag of an arm's handles, by kind of pose: the joints that carry the hand
#: around; those that turn it about the arm's axes, bend the wrist or fold the arm; the
#: shoulder's shrug (:func:`drag_chains` puts the spine's poses before it). A least-squares
#: step takes whichever joints move the hand most per unit of weight, so the fold, which bends
#: the elbow a long way, comes second (first, a hand raised 30 cm was folded 120 degrees at the
#: elbow rather than raised: biped edge strain 1.54 -> 0.83) and the shrug, which strains the
#: shoulder most, last (SMPL hand raised 30 cm, strain 0.90 -> 0.60; after the spine rather
#: than with it: the shrug and the shoulder's abduction stretch the same armpit edges).
ARM_TIERS = (("shoulder_flexion", "shoulder_abduction", "elbow_flexion"),
             ("shoulder_rotation", "forearm_twist", "wrist_flexion", "arm_fold"), ("shoulder_elevation",))
#: The same for a leg's handles (the pelvis, the root, stays: no spine). The ankle comes with
#: the first tier: whatever the hip turns moves the crotch, whose free zone the other thigh
#: shares, while the ankle moves the foot alone. With it second, a foot dragged 5 % of the
#: height forward and up took the fold (hip 38, knee 58 degrees) where the hip's 6 and the
#: ankle's 20 do (SMPL: the other leg's inner thigh moved 4.9 -> 0.7 % of the height, crotch
#: strain 4.8 -> 0.32 unrefined).
LEG_TIERS = (("thigh_flexion", "hip_abduction", "knee_bend", "ankle_flexion"), ("hip_rotation", "leg_fold"))


@dataclass
class PosingSet:
    """The posing poses of a humanoid rig, and which of them a drag of each handle may change.

    Attributes
    ----------
    poses : list of dict
        The poses in the API step format, trunk first, then per side arm and leg, each chain
        parent first (the library order blends them as forward kinematics).
    chains : dict of str to list of list of str
        Handle -> tiers of pose names (:func:`drag_chains`).
    bounds : dict of str to [float, float]
        Pose name -> weight bounds (:func:`drag_bounds`).
    """

    poses: list
    chains: dict
    bounds: dict

    @property
    def names(self):
        return [p["name"] for p in self.poses]

    def to_dict(self):
        return {"poses": self.names, "chains": self.chains, "bounds": self.bounds}


def posing_poses(joints, frame, amplitudes=None):
    """The posing poses of a humanoid (see the module docstring).

    Parameters
    ----------
    joints : dict of str to (3,) array
        Rest joints as from :func:`engine.core.rigging.joints.detect_joints`, mesh units.
    frame : engine.core.rigging.bodyframe.BodyFrame
    amplitudes : dict, optional
        Overrides of :data:`AMPLITUDES` (degrees); unknown names raise ``ArgumentError``
        (``rig_bad_amplitudes``).

    Returns
    -------
    PosingSet
    """
    amp = {**AMPLITUDES, **checks.number_map(amplitudes or {}, "amplitudes", ArgumentError, "rig_bad_amplitudes",
                                             known=AMPLITUDES)}
    up, front, left = frame.up, frame.front, frame.left
    upper = [f"{side}_{p}" for side in SIDES for p in ARM]
    poses = [_pose("spine_bend", [_rotate(["chest", "head"] + upper, left, amp["spine_bend"], joints["spine"])]),
             _pose("spine_side_bend", [_rotate(["chest", "head"] + upper, -front, amp["spine_side_bend"],
                                               joints["pelvis"])]),
             _pose("spine_twist", [_rotate(["chest", "head"] + upper, up, amp["spine_twist"], joints["spine"])]),
             _pose("neck_bend", [_rotate(["head"], left, amp["neck_bend"], joints["neck"])]),
             _pose("neck_side_bend", [_rotate(["head"], -front, amp["neck_side_bend"], joints["neck"])]),
             _pose("head_turn", [_rotate(["head"], up, amp["head_turn"], joints["neck"])])]
    for side, sign in SIDES.items():
        poses += _arm(joints, frame, side, sign, amp) + _leg(joints, frame, side, sign, amp)
    names = [p["name"] for p in poses]
    return PosingSet(poses, drag_chains(names), drag_bounds(names))


def drag_chains(names):
    """The chains of the posing poses among ``names`` (a library's): which a drag of each
    handle may change, in tiers for :meth:`engine.core.poses.posespace.DragSearch.solve`'s ``poses``.

    A hand, forearm or upper arm gets its arm's :data:`ARM_TIERS`, the spine's poses a tier
    of their own before the last; a foot, shin or thigh its leg's :data:`LEG_TIERS`; the head the neck's poses,
    then the spine's; the chest the spine's. The pelvis, the root, has no chain, nor has a
    handle none of whose poses is in ``names``.

    Returns
    -------
    dict of str to list of list of str
        Handle -> non-empty tiers of pose names.
    """
    have = set(names)

    def tier(kinds, side=None):
        return [n for n in (f"{side}_{k}" if side else k for k in kinds) if n in have]

    spine = tier(SPINE)
    chains = {"chest": [spine], "head": [tier(NECK), spine]}
    for side in SIDES:
        arm = [tier(kinds, side) for kinds in ARM_TIERS]
        arm[-1:-1] = [spine]
        chains.update({f"{side}_{p}": arm for p in ARM})
        chains.update({f"{side}_{p}": [tier(kinds, side) for kinds in LEG_TIERS] for p in LEG})
    chains = {h: [t for t in tiers if t] for h, tiers in chains.items()}
    return {h: tiers for h, tiers in chains.items() if tiers}


def drag_bounds(names):
    """``{name: [lo, hi]}``: the weight bounds (:data:`BOUNDS`) of the posing poses among ``names``."""
    trunk = set(SPINE + NECK)
    limbs = {f"{side}_{k}" for side in SIDES for tiers in (ARM_TIERS, LEG_TIERS) for t in tiers for k in t}
    return {n: list(BOUNDS[_kind(n)]) for n in names if n in trunk or n in limbs}


def _arm(joints, frame, side, sign, amp):
    """The arm's poses, parent first."""
    shoulder, elbow, wrist = (joints[f"{side}_{j}"] for j in ("shoulder", "elbow", "wrist"))
    arm, upper, fore = (_unit(b - a) for a, b in ((shoulder, wrist), (shoulder, elbow), (elbow, wrist)))
    # the palm of a T- or A-posed arm faces down and in: "down and in" off the forearm's axis
    palm = _unit(_reject(-frame.up - sign * frame.left, fore))
    handles = [f"{side}_{p}" for p in ARM]
    twist = 0.5 * amp["forearm_twist"]
    clavicle = joints["neck"] + ((shoulder - joints["neck"]) @ frame.up) * frame.up   # the midline at shoulder height
    return [_pose(f"{side}_shoulder_elevation", [_rotate(handles, sign * frame.front, amp["shoulder_elevation"],
                                                         clavicle)]),
            _pose(f"{side}_shoulder_flexion", [_rotate(handles, np.cross(arm, frame.front),
                                                       amp["shoulder_flexion"], shoulder)]),
            _pose(f"{side}_shoulder_abduction", [_rotate(handles, sign * frame.front, amp["shoulder_abduction"],
                                                         shoulder)]),
            _pose(f"{side}_shoulder_rotation", [_rotate(handles, sign * upper, amp["shoulder_rotation"], shoulder)]),
            _pose(f"{side}_elbow_flexion", [_rotate(handles[1:], np.cross(fore, frame.front), amp["elbow_flexion"],
                                                    elbow)]),
            _pose(f"{side}_forearm_twist", [_rotate(handles[1:], sign * fore, twist, elbow),
                                            _rotate(handles[2:], sign * fore, twist, wrist)]),
            _pose(f"{side}_wrist_flexion", [_rotate(handles[2:], np.cross(fore, palm), amp["wrist_flexion"], wrist)]),
            _fold(f"{side}_arm_fold", handles, (shoulder, elbow, wrist), -np.cross(arm, frame.front),
                  np.cross(fore, frame.front), amp["arm_fold"])]


def _leg(joints, frame, side, sign, amp):
    """The leg's poses, parent first."""
    hip, knee, ankle = (joints[f"{side}_{j}"] for j in ("hip", "knee", "ankle"))
    leg, thigh, shin = (_unit(b - a) for a, b in ((hip, ankle), (hip, knee), (knee, ankle)))
    handles = [f"{side}_{p}" for p in LEG]
    return [_pose(f"{side}_thigh_flexion", [_rotate(handles, np.cross(leg, frame.front), amp["thigh_flexion"], hip)]),
            _pose(f"{side}_hip_abduction", [_rotate(handles, sign * frame.front, amp["hip_abduction"], hip)]),
            _pose(f"{side}_hip_rotation", [_rotate(handles, sign * thigh, amp["hip_rotation"], hip)]),
            _pose(f"{side}_knee_bend", [_rotate(handles[1:], np.cross(frame.front, shin), amp["knee_bend"], knee)]),
            _pose(f"{side}_ankle_flexion", [_rotate(handles[2:], frame.left, amp["ankle_flexion"], ankle)]),
            _fold(f"{side}_leg_fold", handles, (hip, knee, ankle), np.cross(leg, frame.front),
                  np.cross(frame.front, shin), amp["leg_fold"])]


def _fold(name, handles, joints, root_axis, mid_axis, bend):
    """A pose drawing a limb's end straight towards its root joint: the middle joint bends by
    ``bend`` degrees about ``mid_axis`` and the root turns back about ``root_axis`` by the angle
    that keeps the end on the root-end line (as the walk's knee lift does)."""
    root, mid, end = joints
    upper, lower = np.linalg.norm(mid - root), np.linalg.norm(end - mid)
    # the triangle root-mid-end: the end stays on the line when the angle at the end, gamma,
    # satisfies upper sin(alpha) = lower sin(gamma) with alpha + gamma = bend
    alpha = np.degrees(np.arctan2(lower * np.sin(np.radians(bend)), upper + lower * np.cos(np.radians(bend))))
    return _pose(name, [_rotate(handles, root_axis, alpha, root), _rotate(handles[1:], mid_axis, bend, mid)])


def _kind(name):
    """``"left_elbow_flexion" -> "elbow_flexion"``; trunk names are their own kind."""
    side, _, rest = name.partition("_")
    return rest if side in SIDES else name


def _unit(v):
    return v / np.linalg.norm(v)


def _reject(v, axis):
    """``v`` without its component along the unit ``axis``."""
    return v - (v @ axis) * axis
