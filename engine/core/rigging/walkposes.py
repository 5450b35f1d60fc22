"""The example poses a humanoid walk needs, sculpted as ordinary stored handle transforms.

Every pose is plain data in the API's step format (``[{"name", "steps": [{"handles",
"rotate": {"axis", "angle", "center"}}]}]``, see :meth:`engine.core.poses.library.PoseLibrary.from_steps`),
so users can edit, extend or delete them. Angles are degrees; rotation centres are the rest
joints; axes are the character's ``left`` (sagittal rotations) or built from the rest limb
directions. Per side (``left``/``right``):

- ``<side>_hip_flexion``: the leg (thigh, shin, foot) forward about the hip, the foot turned
  back at the ankle so it stays level, with a counter-phase arm swing (the opposite arm
  forward, the same-side arm back); a negative weight is hip extension (leg back, arms the
  other way);
- ``<side>_knee_flexion``: a knee lift: the hip flexes by ``knee_flexion / 2`` and the knee by
  the angle that keeps the ankle below the hip, the foot turned level again, so the foot
  rises straight up;
- ``<side>_ankle_plantarflexion``: the foot toe-down about the ankle, negative weights toe-up
  (the ankle roll of push-off and heel strike).

Each pose thus moves a dragged foot along one direction of its own (forward, up, pitch),
which is what lets the drag search's coordinate steps (section 4.1) converge in a few passes:
plain joint rotations all move the foot forward *and* up, and the search stalls between
them. Extension and dorsiflexion are negative weights of one pose rather than poses of
their own for the same reason: two poses rotating the same handles about the same centre
and opposite axes cancel along a ridge of equal-looking weights.

``arms_down`` lowers both arms towards the body and bends the elbows a little: a pose meant
to be *held* through a walk (``walk(..., hold={"arms_down": 1})``) and blended first, so the
arm swings of the hip poses act on lowered arms. It is only made when the rest arms are
further than :data:`LOWER_FROM_DEG` from hanging (T-poses), and lowers them to
:data:`HANG_DEG`.
"""

import numpy as np

from engine.core import checks
from engine.core.rigging.joints import SIDES
from engine.errors import ArgumentError

LEG = ("thigh", "shin", "foot")
ARM = ("upper_arm", "forearm", "hand")
#: Angle of the held arms from hanging straight down, degrees. Lowering a T-pose further
#: crushes the armpit, whose short free zone between chest and upper arm folds by more than
#: the Laplacian can take: armpit strain held at rest, refined, over the T-posed characters
#: (Ely, Knight, Mannequin, Michelle, RobotExpressive, Saxon, SMPL), worst of them 0.80 at 50
#: degrees (Mannequin's), 0.35 at 60 (Ely's); SMPL's 0.25 -> 0.19. Walking, Ely's shoulder
#: with the arm swing: 0.41 at 60, 0.32 at 65, 0.29 at 70 (the others' worst edges elsewhere).
HANG_DEG = 70.0
#: The held arms turn about a point this fraction of the upper arm's length below the shoulder
#: joint (square to the arm, on its underside): the armpit, whose free zone to the chest is
#: short, then moves less and the top of the shoulder, with a long zone to the neck, stretches
#: more (worst armpit strain held, as for :data:`HANG_DEG`: 0.56 about the joint, 0.35 at 0.1).
PIVOT_BELOW = 0.1
#: Arms further than this from hanging (degrees) get an ``arms_down`` pose (T-poses); never
#: below :data:`HANG_DEG`, so the pose only lowers arms.
LOWER_FROM_DEG = HANG_DEG
#: Elbow bend of the held arms, degrees.
ELBOW_BEND_DEG = 15.0
#: Default amplitudes, degrees.
AMPLITUDES = {"hip_flexion": 30.0, "knee_flexion": 60.0, "ankle_plantarflexion": 30.0, "arm_swing": 20.0}


def walk_poses(joints, frame, amplitudes=None, still=()):
    """Example poses for walking and, when the arms need lowering, the held ``arms_down``.

    Parameters
    ----------
    joints : dict of str to (3,) array
        Rest joints as from :func:`engine.core.rigging.joints.detect_joints`.
    frame : engine.core.rigging.bodyframe.BodyFrame
    amplitudes : dict, optional
        Overrides of :data:`AMPLITUDES` (degrees); ``arm_swing=0`` leaves the arms out of the
        hip poses. Unknown names raise ``ArgumentError`` (``rig_bad_amplitudes``).
    still : collection of str
        Sides (``"left"``, ``"right"``) whose arm does not swing (one fused to the body).

    Returns
    -------
    (poses, hold) : (list of dict, dict)
        Poses in the API step format, and the weights to hold through a walk (``{}`` or
        ``{"arms_down": 1.0}``).
    """
    amp = {**AMPLITUDES, **checks.number_map(amplitudes or {}, "amplitudes", ArgumentError, "rig_bad_amplitudes",
                                             known=AMPLITUDES)}
    left = frame.left
    poses = []
    sides = tuple(SIDES)
    for side, other in (sides, sides[::-1]):
        leg = [f"{side}_{p}" for p in LEG]
        hip, knee, ankle = (joints[f"{side}_{j}"] for j in ("hip", "knee", "ankle"))
        swing = 0.5 * amp["arm_swing"]   # each hip pose swings the arms half the way
        level = [_rotate(leg[2:], left, amp["hip_flexion"], ankle)]
        poses.append(_pose(f"{side}_hip_flexion", [_rotate(leg, -left, amp["hip_flexion"], hip)] + level
                           + _swing(joints, other, swing, left, still) + _swing(joints, side, -swing, left, still)))
        thigh, shin = (np.linalg.norm(joints[f"{side}_{a}"] - joints[f"{side}_{b}"])
                       for a, b in (("hip", "knee"), ("knee", "ankle")))
        hip_deg = 0.5 * amp["knee_flexion"]
        knee_deg = hip_deg + np.degrees(np.arcsin(min(1.0, thigh / shin * np.sin(np.radians(hip_deg)))))
        poses.append(_pose(f"{side}_knee_flexion", [_rotate(leg, -left, hip_deg, hip),
                                                    _rotate(leg[1:], left, knee_deg, knee),
                                                    _rotate(leg[2:], -left, knee_deg - hip_deg, ankle)]))
        poses.append(_pose(f"{side}_ankle_plantarflexion",
                           [_rotate(leg[2:], left, amp["ankle_plantarflexion"], ankle)]))
    down = _arms_down(joints, frame)
    return (poses + [down], {"arms_down": 1.0}) if down else (poses, {})


def _arms_down(joints, frame):
    """The held pose lowering both arms to :data:`HANG_DEG` from vertical (about a point
    :data:`PIVOT_BELOW` under each shoulder), or ``None``."""
    steps = []
    for side in SIDES:
        shoulder, elbow, wrist = (joints[f"{side}_{j}"] for j in ("shoulder", "elbow", "wrist"))
        arm = (wrist - shoulder) / np.linalg.norm(wrist - shoulder)
        from_down = np.degrees(np.arccos(np.clip(arm @ -frame.up, -1, 1)))
        if from_down <= LOWER_FROM_DEG:
            return None
        axis = np.cross(arm, -frame.up)
        below = -frame.up - (-frame.up @ arm) * arm
        pivot = shoulder + PIVOT_BELOW * np.linalg.norm(elbow - shoulder) * below / np.linalg.norm(below)
        forearm = (wrist - elbow) / np.linalg.norm(wrist - elbow)
        arm_handles = [f"{side}_{p}" for p in ARM]
        steps.append(_rotate(arm_handles, axis, from_down - HANG_DEG, pivot))
        steps.append(_rotate(arm_handles[1:], np.cross(forearm, frame.front), ELBOW_BEND_DEG, elbow))
    return _pose("arms_down", steps)


def _swing(joints, side, angle, left, still=()):
    """Steps swinging one arm forward by ``angle`` degrees (backward if negative) about the
    shoulder; none for a side in ``still``."""
    if angle == 0 or side in still:
        return []
    arm = [f"{side}_{p}" for p in ARM]
    return [_rotate(arm, -left, angle, joints[f"{side}_shoulder"])]


def _rotate(handles, axis, angle, center):
    """A step turning ``handles`` by ``angle`` degrees about ``axis (3,)`` through ``center (3,)``."""
    axis = np.asarray(axis, dtype=np.float64)
    return {"handles": list(handles), "rotate": {"axis": _point(axis / np.linalg.norm(axis)),
                                                 "angle": round(float(angle), 4), "center": _point(center)}}


def _pose(name, steps):
    return {"name": name, "steps": steps}


def _point(p):
    return [round(float(c), 6) for c in p]
