"""A humanoid's joints, axes and body parts read from its file's skin, by the joints' names.

A skinned character carries its artist's joints: the hip at the head of the thigh bone, the
knee at the shin's, and so on, with every vertex weighted to them. Tools name them
differently, so each name is normalised (:func:`bone_kind`): the part after the last ``:``
(``mixamorig:LeftUpLeg``) is split into words at separators and case changes (``UpperArmL``
-> upper, arm, L), leading tool prefixes are dropped (``mixamorig_``, ``Armature_``, ``DEF-``,
``Bip01``, ``J_Bip_``), the side is read from a ``left``/``l``/``right``/``r`` word wherever it
stands (``LeftArm``, ``thigh.L``, ``L_hand``, ``lShin``, ``leg-left``, ``hand_r``, or glued to an
all-lowercase name, CMU's ``lfemur``), and the
remaining words are looked up in :data:`KINDS`. A VRM file's humanoid map names its bones
outright; those names go through the same lookup. Words such as ``end``, ``ik`` or ``twist``
(:data:`NOT_BONES`) mark helpers, which are no joint of the rig.

Rig joints come from the bones' heads: hip, knee, ankle, shoulder, elbow and wrist from the
thigh, shin, foot, upper arm, forearm and hand bones, the neck from the neck bone (or the
head's), the pelvis between the hips, spine and chest along the skin's spine at 30 % and 55 %
of the way from the pelvis to the neck (as :func:`engine.core.rigging.joints.detect_joints` places
them). The joints a skin lacks come from the vertices each part's bones dominate: the toe
and heel are the foot's extreme points forward and back, the fingertip the hand's vertex
farthest from the wrist, the head top the head's highest vertex above the neck.

Up runs from the ankles to the neck, snapped onto a coordinate axis within :data:`SKIN_SNAP_DEG`
(not made perpendicular to the hips: an artist's hips may sit a few degrees askew, as
Knight's do); front is perpendicular to up and to the hips' left-right axis, signed so the
feet reach forward of the ankles (also snapped). A file whose ``left`` joints then lie on the
character's right (``left = up x front``) has its sides swapped. The floor is the lowest vertex along up, the height reaches the head top (a spear
held up beside the body does not stretch the rig's proportions).

Each vertex belongs to the part of its dominant joint; joints that are no rig bone (hair,
eyes, a weapon, twist bones) lend their vertices to the nearest recognised joint up their
parent chain, and a vertex without weights goes to the nearest bone. The trunk's vertices
go to the pelvis below the spine joint and to the chest above it; clavicles belong to the
chest, the neck and face to the head, fingers to their hand and toes to their foot.

Some joints are read from where they hang rather than by name (:func:`bone_kinds`): a skeleton
with no hips by name has its hips where both thighs hang from, one whose trunk above the
chest is unnamed (Blender's default ``Bone.001``, ...) its neck and head in the chain above the
joint the clavicles hang from, and a thigh joint above the one the shin hangs from, named as
another bone, is a hip bone of the pelvis.
"""

import re
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from engine.core import checks
from engine.core.rigging.bodyframe import BodyFrame, given_front, snapped
from engine.core.rigging.joints import CHEST_ALONG, SIDES, SPINE_ALONG
from engine.core.rigging.segments import RIGID_WEIGHT
from engine.errors import RigError

#: Normalised bone words -> kind of bone. ``shoulder`` is the clavicle where the side also
#: has an upper arm (Mixamo's ``LeftShoulder``), else the upper arm (``LeftShoulder``,
#: ``LeftElbow``, ``LeftWrist`` rigs); a sided ``leg`` is the shin where the side also has a
#: thigh (Mixamo's ``LeftLeg``), else the whole leg (which then has no knee); a sided
#: ``hip`` is the thigh (``LeftHip``), an unsided one the hips (Poser's ``hip``).
KINDS = {
    **dict.fromkeys(("hips", "hip", "pelvis"), "hips"),
    **dict.fromkeys(("spine", "abdomen", "torso", "chest", "upperchest", "waist", "belly", "stomach", "thorax",
                     "lowerback", "upperback", "abdomenlower", "abdomenupper", "chestlower", "chestupper"),
                    "spine"),
    **dict.fromkeys(("neck", "necklower", "neckupper", "lowerneck", "upperneck"), "neck"), "head": "head", "skull": "head",
    **dict.fromkeys(("eye", "eyes", "eyeball", "jaw", "hair", "tongue", "teeth", "tooth", "brow", "eyebrow",
                     "ear", "nose", "lip", "lips", "mouth", "chin", "cheek", "eyelid", "lid", "face",
                     "forehead"), "face"),
    **dict.fromkeys(("clavicle", "collar", "collarbone"), "clavicle"),
    "shoulder": "shoulder",
    **dict.fromkeys(("arm", "upperarm", "armupper", "uparm", "shldr", "humerus"), "upper_arm"),
    **dict.fromkeys(("forearm", "lowerarm", "armlower", "lowarm", "loarm", "elbow", "radius", "ulna"), "forearm"),
    **dict.fromkeys(("hand", "wrist", "palm", "fist"), "hand"),
    **dict.fromkeys(("upleg", "upperleg", "legupper", "thigh", "femur"), "thigh"),
    "leg": "leg",
    **dict.fromkeys(("lowerleg", "leglower", "lowleg", "loleg", "shin", "shank", "tibia", "calf", "knee"),
                    "shin"),
    **dict.fromkeys(("foot", "ankle"), "foot"),
    **dict.fromkeys(("toe", "toes", "toebase", "ball", "forefoot"), "toe"),
}
#: Bone words that start a finger's name (after an optional ``hand``: ``LeftHandIndex1``).
FINGERS = ("thumb", "index", "middle", "ring", "pinky", "pinkie", "little", "finger", "digit")
#: Words of helper joints, never a rig bone: chain ends, IK and pole targets, controls, twists.
NOT_BONES = {"end", "nub", "tip", "top", "ik", "fk", "pole", "target", "control", "ctrl", "twist", "roll",
             "helper", "socket", "offset"}
#: Words that qualify a bone without changing its kind, dropped (DAZ Genesis's deforming
#: halves: ``lThighBend``, ``lShldrBend``, ``lForearmBend``; their ``Twist`` halves are helpers).
QUALIFIERS = {"bend"}
#: Tool prefixes dropped from the front of a name (with any digits among them: ``Bip01``).
PREFIXES = {"mixamorig", "armature", "bip", "biped", "valve", "def", "org", "mch", "rig", "skeleton", "j",
            "jnt", "joint", "bn", "character", "root"}
#: Of those, the ones only a rigging tool writes: whatever comes before one is a further prefix
#: (a Blender action's name, ``idle_Bip01_L_Thigh``, as ``idle_mixamorig:LeftUpLeg``'s before its colon).
TOOL_PREFIXES = {"mixamorig", "bip", "biped", "valve", "def", "org", "mch"}
#: A side glued to the front of an all-lowercase name (the CMU ASF skeleton's ``lfemur``,
#: ``rtibia``, ``lhumerus``, ``rradius``), read only where the rest names a sided bone.
GLUED_SIDES = {"l": "left", "r": "right"}
SIDE_WORDS = {"left": "left", "l": "left", "lf": "left", "lft": "left",
              "right": "right", "r": "right", "rt": "right", "rgt": "right"}
#: A side lacking a ``kind`` by name takes the unnamed joints hanging from its ``above`` (only
#: when there is ``one``): Quaternius' mech's hand is PalmP.L, PalmI.L, ... one per finger, from
#: LowerArm.L; an r3f game's skin spells its foot ``foor.L``.
_UNNAMED_BELOW = (("hand", "forearm", False), ("foot", "shin", True))
#: Kinds of bone with a side; the others lie on the midline (``face`` may have either).
SIDED = {"clavicle", "hip_bone", "shoulder", "upper_arm", "forearm", "hand", "finger", "thigh", "leg", "shin", "foot", "toe"}
#: Kind -> ``(rig joint at the bone's head or None, rig part of its vertices)``; ``trunk`` is
#: the pelvis or the chest by height.
ROLES = {"hips": (None, "trunk"), "hip_bone": (None, "trunk"), "spine": (None, "trunk"), "neck": ("neck", "head"), "head": (None, "head"),
         "face": (None, "head"), "clavicle": (None, "chest"), "upper_arm": ("shoulder", "upper_arm"),
         "forearm": ("elbow", "forearm"), "hand": ("wrist", "hand"), "finger": (None, "hand"),
         "thigh": ("hip", "thigh"), "shin": ("knee", "shin"), "foot": ("ankle", "foot"), "toe": (None, "foot")}
#: Kinds a skin must have per side to rig a humanoid, besides hips and a neck or head.
REQUIRED = ("thigh", "shin", "foot", "upper_arm", "forearm", "hand")
#: An up or front axis this close to a coordinate axis (degrees) is snapped onto it ...
SNAP_DEG = 5.0
#: ... and a skin's up from this close: the file's tool declares its axes, and a
#: rest pose may lean on them (three.js' hunched Warrior: neck over the ankles 19 degrees off +Y,
#: which tilted its walk's floor).
SKIN_SNAP_DEG = 25.0
#: Required joints must lie within the vertices' box grown by this fraction of its diagonal
#: (a skin bound in another space than its mesh is not read).
BOX_MARGIN = 0.1
#: A foot that its skin gives no vertex takes its shin's vertices up to this fraction of the
#: hip-to-ankle height above the ankle (a shoe's collar, where such a skin's foot bone starts
#: at the floor, rises about 0.1 of the leg).
FOOT_FILL = 0.1
#: Limb bones between the rig's joints at bone heads: part -> (joint, joint).
_LIMB_BONES = {"thigh": ("hip", "knee"), "shin": ("knee", "ankle"), "upper_arm": ("shoulder", "elbow"),
               "forearm": ("elbow", "wrist")}
#: Points sampled along each skin bone to find the bone nearest an unweighted vertex.
BONE_SAMPLES = 9
_WORDS = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")
PARTS = ["pelvis", "chest", "head"] + [f"{side}_{part}" for side in SIDES
                                       for part in ("thigh", "shin", "foot", "upper_arm", "forearm", "hand")]
#: Each part's parent part (:attr:`engine.core.rigging.handles.Handle.parent` of the rig's
#: handles), a limb's on its own side.
PARENTS = {"pelvis": None, "chest": "pelvis", "head": "chest", "thigh": "pelvis", "shin": "thigh",
           "foot": "shin", "upper_arm": "chest", "forearm": "upper_arm", "hand": "forearm"}
#: Each limb part's and the head's bone, from its joint with the parent (a limb's on its side).
_BONES = {**_LIMB_BONES, "head": ("neck", "head_top"), "foot": ("ankle", "toe"), "hand": ("wrist", "fingertip")}
#: A shell reaching back from a part's joint over its parent by more than this share of the
#: part's bone is no piece of the part (:func:`_held_by_skin`): Ely's armbands, skinned to the
#: forearm alone, run up to the shoulder (held, they pulled the upper arm: stretch 1.007 ->
#: 1.022 at p99.9 in her own take); RobotExpressive's forearm pieces reach 0.14 behind the elbow.
REACH_BACK = 0.25
#: The rig's joint names, as :func:`engine.core.rigging.joints.detect_joints` returns them.
JOINT_NAMES = ["pelvis", "spine", "chest", "neck", "head_top"] + [
    f"{side}_{j}" for side in SIDES
    for j in ("hip", "knee", "ankle", "heel", "toe", "shoulder", "elbow", "wrist", "fingertip")]


@dataclass
class SkinRig:
    """What a skin says of a humanoid.

    Attributes
    ----------
    frame : engine.core.rigging.bodyframe.BodyFrame
    joints : dict of str to (3,) float64 array
        Every name of :data:`JOINT_NAMES`, mesh units, in the vertices' pose.
    parts : dict of str to (k,) int64 array
        Part (:data:`PARTS`) -> vertex ids; the parts partition the vertices.
    bones : dict of str to str
        Rig joint -> the name of the skin joint at whose head it is (per side hip, knee,
        ankle, shoulder, elbow, wrist; the neck).
    swapped : bool
        Whether the file's ``left`` joints were on the character's right.
    held : dict of str to (k,) int64 array
        Part -> the vertices its handle holds whatever its bands (:func:`_held_by_skin`).
    """

    frame: BodyFrame
    joints: dict
    parts: dict
    bones: dict
    swapped: bool
    held: dict = field(default_factory=dict)


def bone_kind(name):
    """The kind of bone a joint's name names, and its side.

    Parameters
    ----------
    name : str
        As a file gives it (``mixamorig:LeftUpLeg``, ``thigh.L``, ``lShin``, ``leg-left``).

    Returns
    -------
    (kind, side) : (str or None, str or None)
        ``kind`` a value of :data:`KINDS` or ``"finger"``, ``None`` for no rig bone; ``side``
        ``"left"``, ``"right"`` or ``None`` (midline), as the name says it.

    Examples
    --------
    >>> bone_kind("mixamorig:LeftUpLeg"), bone_kind("UpperArmL"), bone_kind("Spine2")
    (('thigh', 'left'), ('upper_arm', 'left'), ('spine', None))
    """
    return _kind_of(_words(name))


def _kind_of(words):
    """:func:`bone_kind` of a name's words (:func:`_words`)."""
    sides = {SIDE_WORDS[w] for w in words if w in SIDE_WORDS}
    if len(sides) > 1 or NOT_BONES & set(words):
        return None, None
    side = sides.pop() if sides else None
    stem = _stem(words)
    kind = _stem_kind(stem)
    if kind is None and side is None and stem[:1] in GLUED_SIDES and _stem_kind(stem[1:]) in SIDED:
        kind, side = _stem_kind(stem[1:]), GLUED_SIDES[stem[0]]     # CMU's ASF names: lfemur, rhumerus
    if kind == "hips" and side is not None:
        kind = "thigh"
    if kind is None or (kind != "face" and (kind in SIDED) != (side is not None)):
        return None, None
    return kind, side


def _words(name):
    """A joint name's lowercase words after its last ``:``, qualifiers and tool prefixes dropped."""
    words = [w.lower() for w in _WORDS.findall(name.rsplit(":", 1)[-1])]
    words = [w for w in words if w not in QUALIFIERS] or words
    tool = [i for i, w in enumerate(words[:-1]) if w in TOOL_PREFIXES]
    words = words[tool[0]:] if tool else words
    while len(words) > 1 and (words[0] in PREFIXES or words[0].isdigit()):
        words.pop(0)
    return words


def _stem(words):
    """A name's words (:func:`_words`) joined without their side and numbers: its bone, whichever
    segment (Rigify's ``DEF-thigh.L`` and ``DEF-thigh.L.001``: ``thigh``)."""
    return "".join(w for w in words if w not in SIDE_WORDS and not w.isdigit())


def _stem_kind(stem):
    """The kind of bone a name's words, joined without their side, name (or None)."""
    finger = stem[4:] if stem.startswith("hand") else stem
    return "finger" if finger.startswith(FINGERS) else KINDS.get(stem)


def skin_rig(V, skin, up=None, front=None, shells=None, pieces=None):
    """Joints, axes and parts of the humanoid whose skin is ``skin``, or ``None`` if it is none.

    Parameters
    ----------
    V : (n,3) float array
        The mesh's vertices, in the pose of the skin's :attr:`~engine.core.geometry.skin.Skin.rest`
        joints (bind or node, as the file was loaded).
    skin : engine.core.geometry.skin.Skin or None
    up, front : (3,) array_like, optional
        Given axes, used instead of the skin's (``front`` made perpendicular to ``up``).
    shells : (n,) int array, optional
        Each vertex's shell (``mesh.component_labels``): a shell with no weighted vertex is a
        rigid piece (a robot's segment, a prop) and goes whole to one part, so no bone boundary
        splits and stretches it (RobotExpressive's unweighted segments: strain 1.8 with them
        split): the part its name in ``pieces`` names (``FootL_1``: the left foot), else the
        part of its vertex nearest its centroid (a robot's ``LegL`` piece, a thigh whose
        rounded end reaches past the knee, goes with the thigh).
    pieces : dict of str to (k,) int array, optional
        The mesh's named parts (``mesh.parts``).

    Returns
    -------
    SkinRig or None
        ``None`` unless the names give hips, a neck or head and, per side, a thigh, shin,
        foot, upper arm, forearm and hand whose heads lie in the mesh's box.

    Raises
    ------
    engine.errors.RigError
        ``rig_bad_axis`` for a zero or non-finite given axis, a front parallel to up or an up
        along the hips' axis (see :func:`body_frame`).
    """
    if skin is None or not len(skin.joint_names):
        return None
    kinds, sides = bone_kinds(skin)
    bones = _bones(skin, kinds, sides)
    J = skin.rest[:, :3, 3].astype(np.float64)   # the joints where the vertices are posed
    if bones is None or not _inside(V, J[list(bones.values())]):
        return None
    joints = {name: J[j] for name, j in bones.items()}
    joint_part = _joint_parts(skin, kinds, sides)
    label, weighted = _labels(V, J, skin, joint_part, bones)
    rigid = np.zeros(len(V), dtype=bool)
    if shells is not None:
        shells = np.asarray(shells)
        rigid = _rigid_pieces_whole(V, label, weighted, shells, _named(len(V), pieces or {}))
    _fill_feet(V, label, joints, rigid)
    reach = sum((V[label == PARTS.index(f"{side}_foot")] - joints[f"{side}_ankle"]).sum(axis=0) for side in SIDES)
    frame = body_frame(V, joints, reach, up, front, snap=SKIN_SNAP_DEG)
    swapped = bool((joints["left_hip"] - joints["right_hip"]) @ frame.left < 0)
    if swapped:
        bones, joints = ({_mirrored(k): v for k, v in d.items()} for d in (bones, joints))
        mirror = np.array([PARTS.index(_mirrored(p)) for p in PARTS] + [len(PARTS)])
        label, joint_part = mirror[label], np.where(joint_part >= 0, mirror[joint_part], -1)
    joints.update(_trunk(J[np.isin(kinds, ("hips", "spine"))], joints, frame))
    trunk = label == len(PARTS)
    h = V @ frame.up
    if rigid.any():    # a rigid piece of the trunk goes to the pelvis or the chest whole, by its centroid
        count = np.bincount(shells[rigid])
        h[rigid] = (np.bincount(shells[rigid], weights=h[rigid]) / np.maximum(count, 1))[shells[rigid]]
    label[trunk] = np.where(h[trunk] < joints["spine"] @ frame.up, 0, 1)
    parts = {name: np.flatnonzero(label == k) for k, name in enumerate(PARTS)}
    joints.update(_extremes(V, parts, weighted, joints, frame))
    frame = replace(frame, height=float(joints["head_top"] @ frame.up - frame.floor))
    held = {} if shells is None else _held_by_skin(V, skin, label, joint_part, shells, joints)
    return SkinRig(frame, {k: joints[k] for k in JOINT_NAMES}, parts,
                   {name: skin.joint_names[j] for name, j in bones.items()}, swapped, held)


def _held_by_skin(V, skin, label, joint_part, shells, joints):
    """``{part: (k,) vertex ids}``: the vertices of ``V (n,3)`` in each limb or head part
    (``label (n,)``, as :func:`_labels`, the trunk's split) that the skin carries by that part's
    joints alone (:data:`engine.core.rigging.segments.RIGID_WEIGHT` of their weight; ``joint_part
    (k,)`` each joint's part) on a shell of ``shells (n,)`` that no joint of the part's parent
    weighs and that reaches back over the parent at most :data:`REACH_BACK` of the part's bone
    (:data:`_BONES`, between ``joints``): the shell does not run across the joint to the
    parent, so nothing there bends.

    Such a shell's end at the joint (a robot's forearm piece at its elbow, a kneepad) moves as
    the part, where a band clear of the joint would leave it free, and glue to the neighbouring
    piece would pull it (RobotExpressive's dance: the elbow's free end stretched by 69 %)."""
    W = skin.weights.tocoo()
    trunk = len(PARTS)
    own = np.where(label <= PARTS.index("chest"), trunk, label)     # the skin's joints have one trunk
    total = np.bincount(W.row, weights=W.data, minlength=len(label))
    carried = np.bincount(W.row, weights=W.data * (joint_part[W.col] == own[W.row]), minlength=len(label))
    parent = np.full(trunk + 1, -1)
    for k, (side, kind) in enumerate(map(side_and_kind, PARTS)):
        if kind in _BONES:     # a limb part or the head (the trunk's parts are one trunk here)
            up = PARENTS[kind]
            parent[k] = trunk if up in ("pelvis", "chest") else PARTS.index(f"{side}_{up}")
    present = np.zeros((shells.max() + 1, trunk + 1), dtype=bool)    # shell x part weighted on it
    weighs = (W.data > 1.0 - RIGID_WEIGHT) & (joint_part[W.col] >= 0)
    present[shells[W.row[weighs]], joint_part[W.col[weighs]]] = True
    up = parent[label]
    held = (total > 0) & (carried >= RIGID_WEIGHT * total) & (up >= 0) & ~present[shells, np.maximum(up, 0)]
    out = {}
    for k in np.unique(label[held]):
        side, kind = side_and_kind(PARTS[k])
        a, b = (joints[f"{side}_{j}" if side else j] for j in _BONES[kind])
        mine = np.flatnonzero(label == k)
        back = np.zeros(shells.max() + 1)     # how far each shell reaches back over the parent
        np.maximum.at(back, shells[mine], (a - V[mine]) @ (b - a) / float((b - a) @ (b - a)))
        ids = mine[held[mine] & (back[shells[mine]] <= REACH_BACK)]
        if len(ids):
            out[PARTS[k]] = ids
    return out


def side_and_kind(part):
    """``("left", "forearm")`` for the part ``"left_forearm"``, ``("", "head")`` for ``"head"``."""
    return tuple(part.partition("_")[::2]) if part.startswith(tuple(SIDES)) else ("", part)


def _fill_feet(V, label, joints, rigid):
    """Give a foot that no vertex is weighted to (a skin whose shin bone carries the shoe and
    whose foot bone starts at the floor: Quaternius' characters) its shin's vertices lower than
    :data:`FOOT_FILL` of the leg above its ankle, in place in ``label (n,)``, before the feet
    sign the body's front. Heights run along the legs (hips' middle minus ankles' middle); a
    rigid piece (``rigid (n,)``) stays whole with the shin."""
    hips = 0.5 * (joints["left_hip"] + joints["right_hip"])
    up = hips - 0.5 * (joints["left_ankle"] + joints["right_ankle"])
    up /= max(float(np.linalg.norm(up)), 1e-300)
    h = V @ up
    for side in SIDES:
        foot, shin = PARTS.index(f"{side}_foot"), PARTS.index(f"{side}_shin")
        if (label == foot).any():
            continue
        ankle = joints[f"{side}_ankle"] @ up
        label[(label == shin) & ~rigid & (h <= ankle + FOOT_FILL * (hips @ up - ankle))] = foot


def _mirrored(name):
    """``name`` with its ``left_``/``right_`` prefix swapped."""
    side, _, rest = name.partition("_")
    return {"left": f"right_{rest}", "right": f"left_{rest}"}.get(side, name)


def bone_kinds(skin, heads=None):
    """``(kinds (k,) object, sides (k,) object)`` per skin joint, ambiguous words resolved;
    ``heads (k,3)``: the joints' positions (default the skin's rest joints).

    A VRM humanoid map's bone names classify the joints it names; the others go by their own.
    A side with a forearm but no hand by name takes the unnamed joints hanging from its
    forearm for its hand (or, with fingers hanging from the forearm itself, the finger nearest
    the forearm's line: Quaternius' space-pack astronaut has no hand bone), one with a shin but
    no foot the one unnamed joint hanging from its shin for its foot, and a skeleton with no
    hips by name the joint both thighs hang from.
    A spine chain named only ``spine`` (Rigify's ``DEF-spine`` to ``DEF-spine.006``) is read
    from what hangs from it (:func:`_spine_chain`).
    """
    named = {joint: bone for bone, joint in skin.humanoid.items()}
    words = [_words(named.get(n, n)) for n in skin.joint_names]
    kinds, sides = zip(*(_kind_of(w) for w in words))
    kinds, sides = np.array(kinds, dtype=object), np.array(sides, dtype=object)
    for side in SIDES:
        mine = sides == side
        has = set(kinds[mine])
        kinds[mine & (kinds == "shoulder")] = "clavicle" if "upper_arm" in has else "upper_arm"
        kinds[mine & (kinds == "leg")] = "shin" if "thigh" in has else "thigh"
    parents = np.asarray(skin.parents)
    for side in SIDES:
        for kind, above, one in _UNNAMED_BELOW:
            if kind not in set(kinds[sides == side]):
                holders = np.flatnonzero((kinds == above) & (sides == side))
                below = np.isin(parents, holders) & (kinds == None)   # noqa: E711 (an object array)
                if not one or below.sum() == 1:
                    kinds[below], sides[below] = kind, side
        _finger_for_hand(skin.rest[:, :3, 3] if heads is None else heads, parents, kinds, sides == side)
    _spine_chain(kinds, parents)
    depth = joint_depths(parents)
    thighs = [ids[np.argmin(depth[ids])] for ids in (np.flatnonzero((kinds == "thigh") & (sides == side)) for side in SIDES)
              if len(ids)]
    if "hips" not in set(kinds) and len(thighs) == 2:
        chains = [_unnamed_above(t, parents, kinds) for t in thighs]
        common = [j for j in chains[0] if j in chains[1]]
        if common:   # what both thighs hang from (Kenney's root, Quaternius' mech's Body, CMU's root
            kinds[common[0]] = "hips"      # through its unnamed lhipjoint and rhipjoint)
    _unnamed_neck(kinds, parents, np.array([bool(NOT_BONES & set(w)) for w in words], dtype=bool))
    _hip_bones(kinds, sides, parents, depth, [_stem(w) for w in words])
    return kinds, sides


def _unnamed_neck(kinds, parents, helpers):
    """Name, in place in ``kinds (k,)``, the trunk of a skeleton with no neck or head by name
    whose joints above the chest are unnamed (Blender's default ``Bone``, ``Bone.001``, ...):
    the joint the clavicles (else the upper arms) hang from is the chest; of the chain of
    unnamed joints above it, one child each (``helpers (k,)`` bool skipped), the first is the
    neck and the second the head (the first the head, when alone; a hat's or a ponytail's
    bone above the head is none of them); the unnamed joints from the hips up to the chest are
    the spine. (Clavicles hanging from an unnamed neck, as a Biped-like skeleton's, make that
    neck the chest: the head joint is then the neck.)"""
    if {"neck", "head"} & set(kinds):
        return
    unnamed = (kinds == None) & ~helpers   # noqa: E711 (an object array)
    holders = [parents[i] for kind in ("clavicle", "upper_arm") for i in np.flatnonzero(kinds == kind)
               if parents[i] >= 0]
    if not holders:
        return
    chest = holders[0]
    chain = []
    while True:
        above = np.flatnonzero(unnamed & (parents == (chain[-1] if chain else chest)))
        if len(above) != 1:
            break
        chain.append(int(above[0]))
    if not chain:
        return
    if len(chain) > 1:
        kinds[chain[0]] = "neck"
    kinds[chain[min(1, len(chain) - 1)]] = "head"
    spine = ([chest] if unnamed[chest] else []) + _unnamed_above(chest, parents, kinds)
    if spine and parents[spine[-1]] >= 0 and kinds[parents[spine[-1]]] == "hips":
        kinds[spine] = "spine"


def _hip_bones(kinds, sides, parents, depth, stems):
    """Name ``hip_bone``, in place in ``kinds (k,)``, a side's thigh joints above the thigh its
    shallowest shin (``depth (k,)``: :func:`joint_depths`) hangs from that another bone's name
    names (``stems (k,)``, :func:`_stem`): a robed
    wizard's ``Thigh.L`` from the hips to its ``UpperLeg.L``, MakeHuman's ``pelvis.L`` over its
    ``upperleg01.L`` and ``upperleg02.L``. The rig's thigh is the leg's upper bone, and a bone
    above it turns with the pelvis; segments of one bone (Rigify's ``DEF-thigh.L`` and
    ``DEF-thigh.L.001``) stay the thigh."""
    for side in SIDES:
        thighs = np.flatnonzero((kinds == "thigh") & (sides == side))
        shins = np.flatnonzero((kinds == "shin") & (sides == side))
        if len(thighs) < 2 or not len(shins):
            continue
        line, j = [], int(parents[shins[np.argmin(depth[shins])]])
        while j >= 0:
            line.append(j)
            j = int(parents[j])
        above = [j for j in line if kinds[j] == "thigh"]
        kinds[[j for j in above[1:] if stems[j] != stems[above[0]]]] = "hip_bone"


def _finger_for_hand(J, parents, kinds, mine):
    """Name ``hand``, in place in ``kinds (k,)``, the finger joint hanging from a forearm of
    the side ``mine (k,)`` whose head lies nearest the forearm's line (from the elbow to the
    mean of those fingers' heads, of joints at ``J (k,3)``), when the side has no hand."""
    if "hand" in set(kinds[mine]):
        return
    forearms = np.flatnonzero((kinds == "forearm") & mine)
    roots = np.flatnonzero(np.isin(parents, forearms) & (kinds == "finger") & mine)
    if not len(roots):
        return
    elbow = J[parents[roots]]
    along = J[roots].mean(axis=0) - elbow
    along /= np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-300)
    out = J[roots] - elbow
    off = np.linalg.norm(out - np.sum(out * along, axis=1, keepdims=True) * along, axis=1)
    kinds[roots[np.argmin(off)]] = "hand"


def _unnamed_above(joint, parents, kinds):
    """The joints above ``joint``, nearest first, while they name no bone."""
    out, j = [], int(parents[joint])
    while j >= 0 and kinds[j] is None:
        out.append(j)
        j = int(parents[j])
    return out


def _spine_chain(kinds, parents):
    """Name, in place in ``kinds (k,)``, the trunk of a skeleton whose trunk joints are all
    ``spine`` (no hips, neck or head by name): the spine joint the thighs hang from is the
    hips, those after the joint the clavicles (else the upper arms) hang from are the neck,
    and the last of the chain the head (Rigify: ``spine`` the hips, ``spine.004`` and
    ``spine.005`` the neck, ``spine.006`` the head)."""
    if {"hips", "neck", "head"} & set(kinds):
        return
    spine = kinds == "spine"

    def spine_parent(kind):
        ids = np.flatnonzero(kinds == kind)
        found = [parents[i] for i in ids if parents[i] >= 0 and spine[parents[i]]]
        return found[0] if found else None

    hips, chest = spine_parent("thigh"), spine_parent("clavicle")
    chest = spine_parent("upper_arm") if chest is None else chest
    if hips is None or chest is None:
        return
    chain = [chest]                                          # the chest, then the joints above it
    while True:
        above = np.flatnonzero(spine & (parents == chain[-1]))
        if not len(above):
            break
        chain.append(int(above[0]))
    kinds[hips] = "hips"
    if len(chain) >= 3:
        kinds[chain[1:-1]], kinds[chain[-1]] = "neck", "head"


def joint_depths(parents):
    """``(k,)`` int: each joint's number of ancestors."""
    parents = np.asarray(parents)
    depth = np.zeros(len(parents), dtype=np.int64)
    p = parents.copy()
    while (p >= 0).any():
        depth += p >= 0
        p = np.where(p >= 0, parents[np.maximum(p, 0)], -1)
    return depth


def _bones(skin, kinds, sides):
    """Rig joint -> index of the skin joint at whose head it is, or ``None`` if one is missing.

    Of several joints of one kind and side, the one nearest the root counts; without a neck
    bone the head bone's head is the neck. A humanoid also needs a hips joint.
    """
    depth = joint_depths(skin.parents)
    out = {}
    for kind, side in [(k, s) for k in REQUIRED for s in SIDES] + [("head", None), ("neck", None)]:
        ids = np.flatnonzero((kinds == kind) & (sides == side))
        if len(ids):
            out[f"{side}_{ROLES[kind][0]}" if side else "neck"] = int(ids[np.argmin(depth[ids])])
    need = [f"{s}_{ROLES[k][0]}" for k in REQUIRED for s in SIDES] + ["neck"]
    return out if all(n in out for n in need) and (kinds == "hips").any() else None


def _inside(V, P):
    """Whether the points ``P (k,3)`` lie in the box of ``V (n,3)`` grown by :data:`BOX_MARGIN`."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    margin = BOX_MARGIN * np.linalg.norm(hi - lo)
    return bool(((P >= lo - margin) & (P <= hi + margin)).all())


def body_frame(V, joints, forward, up=None, front=None, snap=SNAP_DEG):
    """The :class:`BodyFrame` of a humanoid from its joints (see the module docstring).

    Parameters
    ----------
    V : (n,3) float array
        The mesh's vertices (floor and height).
    joints : dict of str to (3,) array
        At least ``left_hip``, ``right_hip``, ``left_ankle``, ``right_ankle`` and ``neck``;
        the height reaches ``head_top`` if there is one, else the highest vertex (a spear
        raised beside the body is no part of the body's height).
    forward : (3,) float array
        Any vector with a positive component along the front (the feet's reach past the ankles).
    up, front : (3,) array_like, optional
        Given axes, used instead (``front`` made perpendicular to ``up``).
    snap : float
        Degrees within which the found up is snapped onto a coordinate axis (front: :data:`SNAP_DEG`).

    Raises
    ------
    engine.errors.RigError
        ``rig_bad_axis`` for a zero or non-finite given axis, a front parallel to up or an up
        along the hips' axis; ``rig_bad_joints`` for coinciding hips, or a neck at the ankles' midpoint.
    """
    tiny = 1e-9 * np.ptp(V, axis=0).max()
    across = joints["left_hip"] - joints["right_hip"]
    if np.linalg.norm(across) <= tiny:
        raise RigError("the two hip joints coincide", code="rig_bad_joints")
    across = across / np.linalg.norm(across)
    if up is None:
        up = joints["neck"] - 0.5 * (joints["left_ankle"] + joints["right_ankle"])
        if np.linalg.norm(up) <= tiny:
            raise RigError("the neck joint is at the ankles' midpoint", code="rig_bad_joints")
        up = snapped(up / np.linalg.norm(up), snap)
    else:
        up = checks.unit_vector(up, "up", RigError, "rig_bad_axis")
    if front is None:
        front = np.cross(across, up)
        if np.linalg.norm(front) < 1e-6:
            raise RigError("up runs along the hips' left-right axis", code="rig_bad_axis")
        front = front if front @ forward >= 0 else -front
        front = snapped(front / np.linalg.norm(front), SNAP_DEG, normal=up)
    else:
        front = given_front(front, up)
    h = V @ up
    top = joints["head_top"] @ up if "head_top" in joints else h.max()
    return BodyFrame(up, front, np.cross(up, front), float(h.min()), float(top - h.min()))


def _labels(V, J, skin, part, bones):
    """``(n,)`` int per vertex of ``V (n,3)`` (joints ``J (k,3)``, their parts ``part (k,)``,
    :func:`_joint_parts`): its part's index in :data:`PARTS`, ``len(PARTS)`` for the trunk;
    and ``(n,)`` bool, whether the skin's weights decided it.

    A vertex takes its dominant joint's part; a vertex without weights (a prop, or a rigid
    piece a file hangs under a joint node), or whose joint lies outside every recognised
    chain, takes the part of the nearest bone: the skin's, from each parent's head to its
    child's and the parent's, and the limbs' from joint to joint (their chains may be broken
    by IK targets), each sampled at :data:`BONE_SAMPLES` points.
    """
    dominant = skin.dominant()
    label = np.where(dominant >= 0, part[np.maximum(dominant, 0)], -1)
    weighted = label >= 0
    if not weighted.all():
        parents = np.asarray(skin.parents)
        child = np.flatnonzero(parents >= 0)
        a, b, owner = [J[parents[child]], J], [J[child], J], [part[parents[child]], part]
        for side in SIDES:
            for name, (first, second) in _LIMB_BONES.items():
                a.append(J[[bones[f"{side}_{first}"]]])
                b.append(J[[bones[f"{side}_{second}"]]])
                owner.append([PARTS.index(f"{side}_{name}")])
        a, b, owner = np.vstack(a), np.vstack(b), np.concatenate(owner)
        t = np.linspace(0.0, 1.0, BONE_SAMPLES)[:, None, None]
        P, owner = (a + t * (b - a)).reshape(-1, 3), np.tile(owner, BONE_SAMPLES)
        label[~weighted] = owner[owner >= 0][cKDTree(P[owner >= 0]).query(V[~weighted])[1]]
    return label, weighted


def _named(n, pieces):
    """``(n,)`` int: the part (as :func:`_labels`) that each vertex's piece's name names, ``-1``
    for none; ``shoulder`` and ``leg``, which name different bones in different rigs (a
    clavicle or an upper arm, a shin or a thigh), name none."""
    out = np.full(n, -1)
    for name, ids in pieces.items():
        kind, side = bone_kind(name)
        if kind is not None and kind not in ("shoulder", "leg") and not (kind == "face" and side is not None):
            out[np.asarray(ids)] = _part_index(kind, side)
    return out


def _part_index(kind, side):
    """The index in :data:`PARTS` of the part a bone of ``kind`` and ``side`` belongs to
    (:data:`ROLES`), ``len(PARTS)`` for the trunk."""
    part = ROLES[kind][1]
    return len(PARTS) if part == "trunk" else PARTS.index(part if part in PARTS else f"{side}_{part}")


def _rigid_pieces_whole(V, label, weighted, shells, named):
    """Relabel in place (``label (n,)``) every shell of ``shells (n,)`` without a ``weighted``
    vertex with the part all of its vertices' ``named (n,)`` give, else with the label of its
    vertex of ``V (n,3)`` nearest its centroid; returns ``(n,)`` bool, those shells' vertices."""
    loose = np.flatnonzero(np.bincount(shells, weights=weighted) == 0)
    for k in loose:
        mine = np.flatnonzero(shells == k)
        if named[mine].min() >= 0 and (named[mine] == named[mine[0]]).all():
            label[mine] = named[mine[0]]
        else:
            label[mine] = label[mine[np.argmin(np.linalg.norm(V[mine] - V[mine].mean(axis=0), axis=1))]]
    return np.isin(shells, loose)


def _joint_parts(skin, kinds, sides):
    """``(k,)`` int per skin joint: its part's index (as :func:`_labels`), ``-1`` for none.

    A joint that is no rig bone takes the part of its nearest recognised ancestor; fingers and
    toes take their hand's or foot's, so a file's mislabelled thumb stays on its own hand: the
    hand or foot of the side their ancestor is on, when that is a forearm or a shin
    (RobotExpressive's thumbs hang from the forearm bone).
    """
    own = np.array([-1 if k is None else _part_index(k, s) for k, s in zip(kinds, sides)])
    parents = np.asarray(skin.parents)
    inherit = np.isin(kinds, ("finger", "toe"))
    base = np.where(inherit, -1, own)
    part, p = base.copy(), parents.copy()
    while ((part < 0) & (p >= 0)).any():   # climb each joint without a part of its own one step
        climb = (part < 0) & (p >= 0)
        part[climb] = base[p[climb]]
        p = np.where(climb, parents[np.maximum(p, 0)], -1)
    ends = np.arange(len(PARTS) + 1)     # forearm -> hand, shin -> foot
    for side in SIDES:
        for limb, end in (("forearm", "hand"), ("shin", "foot")):
            ends[PARTS.index(f"{side}_{limb}")] = PARTS.index(f"{side}_{end}")
    part[inherit & (part >= 0)] = ends[part[inherit & (part >= 0)]]
    return np.where(part >= 0, part, own)


def _trunk(P, joints, frame):
    """Pelvis between the hips; spine and chest along the line from it through the skin's
    hips and spine joints ``P (k,3)`` to the neck, by height."""
    pelvis = 0.5 * (joints["left_hip"] + joints["right_hip"])
    neck = joints["neck"]
    lo, hi = pelvis @ frame.up, neck @ frame.up
    line = np.vstack([pelvis, P[(P @ frame.up > lo) & (P @ frame.up < hi)], neck])
    line = line[np.argsort(line @ frame.up, kind="stable")]
    h = line @ frame.up

    def along(t):
        return np.array([np.interp(lo + t * (hi - lo), h, line[:, c]) for c in range(3)])

    return {"pelvis": pelvis, "spine": along(SPINE_ALONG), "chest": along(CHEST_ALONG)}


def _extremes(V, parts, weighted, joints, frame):
    """Toes, heels, fingertips and the head top from the parts' vertices; a hand's weighted
    ones where it has any (a sword held in it is no fingertip)."""

    def points(part, default, skinned=False):
        ids = parts[part]
        ids = ids[weighted[ids]] if skinned and weighted[ids].any() else ids
        return V[ids] if len(ids) else default[None]

    neck = joints["neck"]
    out = {"head_top": neck + ((points("head", neck) @ frame.up).max() - neck @ frame.up) * frame.up}
    for side in SIDES:
        ankle = frame.coords(joints[f"{side}_ankle"])[0]
        foot = frame.coords(points(f"{side}_foot", joints[f"{side}_ankle"]))
        for name, k in (("toe", np.argmax(foot[:, 2])), ("heel", np.argmin(foot[:, 2]))):
            out[f"{side}_{name}"] = frame.point(foot[k] * (1, 0, 1) + (0, 0.5 * ankle[1], 0))
        wrist = joints[f"{side}_wrist"]
        hand = points(f"{side}_hand", wrist, skinned=True)
        out[f"{side}_fingertip"] = hand[np.argmax(np.linalg.norm(hand - wrist, axis=1))]
    return out
