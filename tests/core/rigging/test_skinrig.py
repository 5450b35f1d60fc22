"""Rigging a humanoid from its file's skin: joint names of every convention, sides, parts (issue #27)."""

import numpy as np
import pytest
import scipy.sparse as sp

from engine.core.rigging.characters import biped
from engine.core.rigging.humanoid import rig_humanoid
from engine.core.geometry.mesh import Mesh
from engine.core.geometry.skin import Skin
from engine.core.rigging.skinrig import JOINT_NAMES, PARTS, bone_kind, skin_rig
from engine.core.poses.transforms import rotation_matrix
from engine.errors import RigError
from tests.helpers import needs_fbx, shared_character_path

HEADS = ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")

NAMES = [
    # Mixamo, with the namespace, as Godot exports it, and under an armature prefix
    ("mixamorig:Hips", ("hips", None)), ("mixamorig:LeftUpLeg", ("thigh", "left")),
    ("mixamorig:RightLeg", ("leg", "right")), ("mixamorig:LeftToeBase", ("toe", "left")),
    ("mixamorig:LeftHandIndex1", ("finger", "left")), ("mixamorig:Spine2", ("spine", None)),
    ("mixamorig:LeftShoulder", ("shoulder", "left")), ("mixamorig:HeadTop_End", (None, None)),
    ("mixamorig_LeftForeArm", ("forearm", "left")), ("mixamorig1:RightHand", ("hand", "right")),
    ("Armature_LeftArm", ("upper_arm", "left")), ("Armature_mixamorig_Neck", ("neck", None)),
    # VRM humanoid bone names
    ("leftUpperLeg", ("thigh", "left")), ("rightLowerLeg", ("shin", "right")), ("leftToes", ("toe", "left")),
    ("upperChest", ("spine", None)), ("leftLowerArm", ("forearm", "left")), ("leftThumbProximal", ("finger", "left")),
    ("leftEye", ("face", "left")), ("jaw", ("face", None)),
    # common, joint-named and Ready Player Me
    ("LeftUpLeg", ("thigh", "left")), ("LeftFoot", ("foot", "left")), ("Spine1", ("spine", None)),
    ("LeftHip", ("thigh", "left")), ("LeftKnee", ("shin", "left")), ("RightAnkle", ("foot", "right")),
    ("LeftElbow", ("forearm", "left")), ("RightWrist", ("hand", "right")),
    # Blender, Rigify, UE, VRoid, 3ds Max
    ("thigh.L", ("thigh", "left")), ("shin.R", ("shin", "right")), ("upper_arm.L", ("upper_arm", "left")),
    ("forearm.R", ("forearm", "right")), ("hand.L", ("hand", "left")), ("foot.L", ("foot", "left")),
    ("DEF-thigh.L.001", ("thigh", "left")), ("calf_r", ("shin", "right")), ("upperarm_l", ("upper_arm", "left")),
    ("lowerarm_twist_01_l", (None, None)), ("spine_03", ("spine", None)), ("L_Hand", ("hand", "left")),
    ("J_Bip_R_UpperLeg", ("thigh", "right")), ("Bip01 L Thigh", ("thigh", "left")),
    # Poser, Kenney, RobotExpressive, Knight, Saxon
    ("hip", ("hips", None)), ("lThigh", ("thigh", "left")), ("rShin", ("shin", "right")),
    ("lShldr", ("upper_arm", "left")), ("rForeArm", ("forearm", "right")), ("lCollar", ("clavicle", "left")),
    ("leg-left", ("leg", "left")), ("arm-right", ("upper_arm", "right")), ("torso", ("spine", None)),
    ("UpperArmL", ("upper_arm", "left")), ("LowerLegR", ("shin", "right")), ("Palm2L", ("hand", "left")),
    ("Torso_1", ("spine", None)), ("UpperLeg.L", ("thigh", "left")), ("Collar.R", ("clavicle", "right")),
    ("MiddleHand.L", ("finger", "left")), ("Pelvis", ("hips", None)),
    # Quaternius
    ("LowerArm.R", ("forearm", "right")), ("Fist.L", ("hand", "left")), ("Abdomen", ("spine", None)),
    # BVH exporters' Up/Low limbs (Olympe's sprint and ballet clips), anatomical words
    ("LeftUpLeg", ("thigh", "left")), ("RightLowLeg", ("shin", "right")), ("LeftUpArm", ("upper_arm", "left")),
    ("RightLowArm", ("forearm", "right")), ("l_tibia", ("shin", "left")), ("ShankR", ("shin", "right")),
    # Axis Neuron (Perception Neuron) BVH
    ("LeftForeFoot", ("toe", "left")), ("RightForeFoot", ("toe", "right")),
    # limb words in the other order (an r3f game's skin), a Blender action's name before a tool's
    ("leg_upper.L", ("thigh", "left")), ("arm_upper.R", ("upper_arm", "right")), ("leg_lower.L", ("shin", "left")),
    ("idle_Bip01_L_Thigh", ("thigh", "left")), ("running_Bip01_Spine1", ("spine", None)),
    # helpers and no bone at all
    ("IKLegPole.L", (None, None)), ("FootControl.R", (None, None)), ("PoleTargetL", (None, None)),
    ("Foot.L_end", (None, None)), ("Bone", (None, None)), ("root", (None, None)), ("Sword", (None, None)),
]


@pytest.mark.parametrize("name, expected", NAMES)
def test_bone_names_of_every_convention_normalise(name, expected):
    assert bone_kind(name) == expected


# -- a synthetic skinned biped -------------------------------------------------------------

def _mixamo(J):
    """``[(name, parent, position, biped region or None)]`` of a Mixamo skeleton on the biped's joints."""
    pelvis, neck, top = J["pelvis"], J["neck"], J["head_top"]
    out = [("Hips", None, pelvis + (0, 0.03, 0), "pelvis"), ("Spine", "Hips", pelvis + 0.25 * (neck - pelvis), None),
           ("Spine1", "Spine", pelvis + 0.5 * (neck - pelvis), "torso"),
           ("Spine2", "Spine1", pelvis + 0.75 * (neck - pelvis), None), ("Neck", "Spine2", neck, "neck"),
           ("Head", "Neck", neck + 0.3 * (top - neck), "head"), ("HeadTop_End", "Head", top, None)]
    for side, s in (("left", "Left"), ("right", "Right")):
        j = {k: J[f"{side}_{k}"] for k in ("shoulder", "elbow", "wrist", "fingertip", "hip", "knee", "ankle", "toe")}
        out += [(f"{s}Shoulder", "Spine2", 0.5 * (neck + j["shoulder"]), None),
                (f"{s}Arm", f"{s}Shoulder", j["shoulder"], f"{side}_upper_arm"),
                (f"{s}ForeArm", f"{s}Arm", j["elbow"], f"{side}_forearm"),
                (f"{s}Hand", f"{s}ForeArm", j["wrist"], f"{side}_hand"),
                (f"{s}HandIndex1", f"{s}Hand", 0.5 * (j["wrist"] + j["fingertip"]), None),
                (f"{s}UpLeg", "Hips", j["hip"], f"{side}_thigh"), (f"{s}Leg", f"{s}UpLeg", j["knee"], f"{side}_shin"),
                (f"{s}Foot", f"{s}Leg", j["ankle"], f"{side}_foot"),
                (f"{s}ToeBase", f"{s}Foot", 0.4 * j["ankle"] + 0.6 * j["toe"], None)]
    return out


def _skin(character, names=lambda n: f"mixamorig:{n}", humanoid=None):
    """The biped's skin: each region weighted wholly to its joint, the fingers beyond the
    index joint to it, the toes to the toe base, and the top of the head left unweighted."""
    V, J = character.mesh.vertices, character.joints
    table = _mixamo(J)
    order = [row[0] for row in table]
    dominant = np.full(len(V), -1)
    for k, (_, _, _, region) in enumerate(table):
        if region:
            dominant[character.regions[region]] = k
    for side, s in (("left", "Left"), ("right", "Right")):
        hand = character.regions[f"{side}_hand"]
        far = np.linalg.norm(V[hand] - J[f"{side}_wrist"], axis=1) > 0.5 * np.linalg.norm(
            J[f"{side}_fingertip"] - J[f"{side}_wrist"])
        dominant[hand[far]] = order.index(f"{s}HandIndex1")
        foot = character.regions[f"{side}_foot"]
        dominant[foot[V[foot, 2] > table[order.index(f"{s}ToeBase")][2][2]]] = order.index(f"{s}ToeBase")
    dominant[V[:, 1] > J["head_top"][1] - 0.05] = -1
    rows = np.flatnonzero(dominant >= 0)
    W = sp.csr_matrix((np.ones(len(rows)), (rows, dominant[rows])), shape=(len(V), len(table)))
    bind = np.tile(np.eye(4), (len(table), 1, 1))
    bind[:, :3, 3] = [row[2] for row in table]
    parents = np.array([-1 if row[1] is None else order.index(row[1]) for row in table])
    return Skin([names(n) for n in order], parents, bind, bind.copy(), W, humanoid or {})


def _skinned(character, skin, R=np.eye(3)):
    """A copy of the biped's mesh carrying ``skin``, both turned by ``R (3,3)``."""
    M = np.eye(4)
    M[:3, :3] = R
    turned = Skin(skin.joint_names, skin.parents, M @ skin.bind, M @ skin.node, skin.weights, skin.humanoid)
    return Mesh(character.mesh.vertices @ R.T, character.mesh.faces, name="skinned", skin=turned)


@pytest.fixture(scope="module")
def character():
    return biped()


@pytest.fixture(scope="module")
def skin(character):
    return _skin(character)


def _expected(character, R=np.eye(3)):
    return {f"{side}_{j}": R @ character.joints[f"{side}_{j}"] for side in ("left", "right") for j in HEADS}


def test_a_mixamo_skinned_biped_rigs_from_its_skin_joints(character, skin):
    found = skin_rig(character.mesh.vertices, skin)
    for name, p in _expected(character).items():
        np.testing.assert_allclose(found.joints[name], p, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(found.joints["neck"], character.joints["neck"], atol=1e-12)
    hips = character.joints["left_hip"] + character.joints["right_hip"]
    np.testing.assert_allclose(found.joints["pelvis"], 0.5 * hips)
    assert set(found.joints) == set(JOINT_NAMES)
    np.testing.assert_allclose([found.frame.up, found.frame.front, found.frame.left], np.eye(3)[[1, 2, 0]], atol=1e-12)
    assert not found.swapped and found.bones["left_knee"] == "mixamorig:LeftLeg"
    for side in ("left", "right"):   # the joints the skin lacks, from the parts' vertices
        assert np.linalg.norm(found.joints[f"{side}_toe"] - character.joints[f"{side}_toe"]) < 0.03
        assert np.linalg.norm(found.joints[f"{side}_fingertip"] - character.joints[f"{side}_fingertip"]) < 0.03
    assert abs(found.joints["head_top"][1] - character.mesh.vertices[:, 1].max()) < 1e-12

    rig = rig_humanoid(_skinned(character, skin))
    assert rig.source == "skin" and rig.to_dict()["source"] == "skin"
    for name, p in _expected(character).items():
        np.testing.assert_allclose(rig.joints[name], p, atol=1e-12, err_msg=name)


#: Quaternius' mech names: no hips by name (the thighs hang from ``Body``), no hand by name
#: (a palm joint per finger hangs from the forearm).
MECH = {"Hips": "Body", "Spine": "Torso", "Spine1": "Torso1", "Spine2": "Chest", "HeadTop_End": "Head_end",
        **{f"{s}{part}": f"{mech}.{s[0]}" for s in ("Left", "Right") for part, mech in (
            ("Shoulder", "Shoulder"), ("Arm", "UpperArm"), ("ForeArm", "LowerArm"), ("Hand", "PalmI"),
            ("HandIndex1", "Index1"), ("UpLeg", "UpperLeg"), ("Leg", "LowerLeg"), ("Foot", "Foot"), ("ToeBase", "Toe"))}}


def test_a_skin_with_no_hips_or_hands_by_name_takes_them_from_what_hangs_where(character):
    mech = _skin(character, names=lambda n: MECH.get(n, n))
    found = skin_rig(character.mesh.vertices, mech)
    assert found is not None and found.bones["left_wrist"] == "PalmI.L"
    for name, p in _expected(character).items():
        np.testing.assert_allclose(found.joints[name], p, atol=1e-12, err_msg=name)
    assert rig_humanoid(_skinned(character, mech)).source == "skin"


#: Blender's default bone names for the trunk (an artist who named only the limbs).
DEFAULT_TRUNK = {"Hips": "Bone", "Spine": "Bone.001", "Spine1": "Bone.002", "Spine2": "Bone.003", "Neck": "Bone.004",
                 "Head": "Bone.005", "HeadTop_End": "Bone.005_end"}


def test_a_trunk_left_with_blenders_default_names_is_read_from_what_hangs_where(character):
    """No hips, neck or head by name: the joint the thighs hang from is the hips, the unnamed
    chain above the one the clavicles hang from the neck, its last the head (the helper at its
    end is none), and the unnamed joints between the spine."""
    from engine.core.rigging.skinrig import bone_kinds

    unnamed = _skin(character, names=lambda n: DEFAULT_TRUNK.get(n, f"mixamorig:{n}"))
    kinds, _ = bone_kinds(unnamed)
    assert dict(zip(unnamed.joint_names, kinds[:7])) == {
        "Bone": "hips", "Bone.001": "spine", "Bone.002": "spine", "Bone.003": "spine", "Bone.004": "neck",
        "Bone.005": "head", "Bone.005_end": None}
    found = skin_rig(character.mesh.vertices, unnamed)
    assert found is not None and found.bones["neck"] == "Bone.004"
    np.testing.assert_allclose(found.joints["neck"], character.joints["neck"], atol=1e-12)
    for name, p in _expected(character).items():
        np.testing.assert_allclose(found.joints[name], p, atol=1e-12, err_msg=name)
    assert rig_humanoid(_skinned(character, unnamed)).source == "skin"


def test_a_thigh_bone_above_the_one_the_shin_hangs_from_turns_with_the_pelvis(character, skin):
    """A robed character's legs hang from a ``Thigh.L`` bone under the hips, above its
    ``UpperLeg.L``: the hip is the head of the bone the shin hangs from, and the vertices of
    the bone above go to the pelvis."""
    from engine.core.rigging.skinrig import bone_kinds

    order = list(skin.joint_names)
    parents, bind, W = skin.parents.copy(), skin.bind.copy(), skin.weights.tolil()
    names = [n.replace("mixamorig:LeftUpLeg", "UpperLeg.L").replace("mixamorig:LeftLeg", "LowerLeg.L") for n in order]
    upper, hips = order.index("mixamorig:LeftUpLeg"), order.index("mixamorig:Hips")
    V = character.mesh.vertices
    top = np.flatnonzero(np.asarray(W[:, upper].todense()).ravel() > 0)
    top = top[V[top, 1] > character.joints["left_hip"][1] - 0.02]    # the thigh's top, now the hip bone's
    W.resize(len(V), len(order) + 1)
    W[top, len(order)], W[top, upper] = 1.0, 0.0
    bone = np.eye(4)
    bone[:3, 3] = character.joints["left_hip"] + (0, 0.08, 0)
    parents = np.append(parents, hips)
    parents[upper] = len(order)
    bind = np.concatenate([bind, bone[None]])
    robed = Skin(names + ["Thigh.L"], parents, bind, bind.copy(), W.tocsr(), skin.humanoid)
    kinds, sides = bone_kinds(robed)
    assert kinds[-1] == "hip_bone" and sides[-1] == "left" and kinds[upper] == "thigh"
    found = skin_rig(V, robed)
    assert found.bones["left_hip"] == "UpperLeg.L"
    np.testing.assert_allclose(found.joints["left_hip"], character.joints["left_hip"], atol=1e-12)
    assert np.isin(top, found.parts["pelvis"]).all()
    assert rig_humanoid(_skinned(character, robed)).source == "skin"


def test_a_skin_whose_fingers_hang_from_the_forearm_takes_the_one_in_line_for_the_hand(character):
    """No hand bone (Quaternius' space-pack astronaut): the fingers hang from the forearm, and the
    one whose head lies on the forearm's line heads the hand."""
    handless = _skin(character, names=lambda n: f"mixamorig:{n.replace('Hand', 'HandMiddle1') if n.endswith('Hand') else n}")
    found = skin_rig(character.mesh.vertices, handless)
    assert found is not None and found.bones["left_wrist"] == "mixamorig:LeftHandMiddle1"
    np.testing.assert_allclose(found.joints["right_wrist"], character.joints["right_wrist"], atol=1e-12)
    assert rig_humanoid(_skinned(character, handless)).source == "skin"


def test_a_foot_its_skin_weights_nothing_to_takes_its_shins_lowest_vertices(character, skin):
    """Quaternius' skins give the shoe to the shin bone: the foot then takes the shin's
    vertices up to FOOT_FILL of the leg above the ankle, and the rig has a foot handle."""
    from engine.core.rigging.skinrig import FOOT_FILL

    order = list(skin.joint_names)
    W = skin.weights.tolil()
    for s in ("Left", "Right"):
        foot, toe, shin = (order.index(f"mixamorig:{s}{n}") for n in ("Foot", "ToeBase", "Leg"))
        for column in (foot, toe):
            rows = W[:, column].nonzero()[0]
            W[rows, shin] = 1.0
            W[rows, column] = 0.0
    shod = Skin(skin.joint_names, skin.parents, skin.bind, skin.node, W.tocsr(), skin.humanoid)
    V = character.mesh.vertices
    found = skin_rig(V, shod)
    for side in ("left", "right"):
        foot = found.parts[f"{side}_foot"]
        ankle, hip = found.joints[f"{side}_ankle"][1], found.joints[f"{side}_hip"][1]
        assert len(foot) and (V[foot, 1] <= ankle + FOOT_FILL * (hip - ankle) + 1e-3).all()
    rig = rig_humanoid(_skinned(character, shod))
    assert rig.source == "skin" and len(next(h for h in rig.handles if h.name == "left_foot").vertices)


def test_a_part_its_skin_weights_nothing_to_is_taken_from_the_geometry_about_the_skins_joints(character, skin):
    """A long dress weighted to its own bones leaves the skin's shins empty (a VRM chibi was
    refused with rig_empty_handle 'left_shin'): the parts then come from the geometry about the
    skin's joints, said in the notes, and the shin handle lies between the knee and the ankle."""
    order = list(skin.joint_names)
    W = skin.weights.tolil()
    shin, thigh = order.index("mixamorig:LeftLeg"), order.index("mixamorig:LeftUpLeg")
    rows = W[:, shin].nonzero()[0]
    W[rows, thigh] = 1.0
    W[rows, shin] = 0.0
    dressed = Skin(skin.joint_names, skin.parents, skin.bind, skin.node, W.tocsr(), skin.humanoid)
    assert not len(skin_rig(character.mesh.vertices, dressed).parts["left_shin"])
    rig = rig_humanoid(_skinned(character, dressed))
    assert rig.source == "skin" and any("left shin" in line for line in rig.notes)
    held = character.mesh.vertices[next(h for h in rig.handles if h.name == "left_shin").vertices, 1]
    assert len(held) and (held < rig.joints["left_knee"][1]).all() and (held > rig.joints["left_ankle"][1]).all()


def test_a_vrm_humanoid_map_names_bones_whatever_the_joints_are_called(character, skin):
    vrm = {"Hips": "hips", "Spine": "spine", "Spine1": "chest", "Spine2": "upperChest", "Neck": "neck",
           "Head": "head"}
    for s, side in (("Left", "left"), ("Right", "right")):
        vrm.update({f"{s}Shoulder": f"{side}Shoulder", f"{s}Arm": f"{side}UpperArm", f"{s}ForeArm": f"{side}LowerArm",
                    f"{s}Hand": f"{side}Hand", f"{s}HandIndex1": f"{side}IndexProximal", f"{s}UpLeg": f"{side}UpperLeg",
                    f"{s}Leg": f"{side}LowerLeg", f"{s}Foot": f"{side}Foot", f"{s}ToeBase": f"{side}Toes"})
    code = {n: f"bone{k:02d}" for k, n in enumerate(n.split(":")[-1] for n in skin.joint_names)}
    anonymous = _skin(character, names=code.get, humanoid={bone: code[n] for n, bone in vrm.items()})
    assert skin_rig(character.mesh.vertices, _skin(character, names=code.get)) is None
    found = skin_rig(character.mesh.vertices, anonymous)
    for name, p in _expected(character).items():
        np.testing.assert_allclose(found.joints[name], p, atol=1e-12, err_msg=name)
    assert found.bones["left_hip"] == code["LeftUpLeg"]


def test_parts_partition_the_vertices_and_follow_the_weights(character, skin):
    parts = skin_rig(character.mesh.vertices, skin).parts
    assert list(parts) == PARTS
    ids = np.concatenate(list(parts.values()))
    assert len(ids) == character.mesh.n_vertices and len(np.unique(ids)) == len(ids)
    for side in ("left", "right"):   # fingers join the hand, toes the foot
        for part in ("hand", "foot", "thigh", "forearm"):
            assert set(character.regions[f"{side}_{part}"]) == set(parts[f"{side}_{part}"]), f"{side}_{part}"
    top = np.flatnonzero(character.mesh.vertices[:, 1] > character.joints["head_top"][1] - 0.05)
    assert set(top) <= set(parts["head"])   # unweighted, by the nearest bone
    assert set(character.regions["pelvis"]) <= set(parts["pelvis"]) | set(parts["chest"])


@pytest.mark.parametrize("axis, deg", [((1, 0, 0), 90), ((0, 1, 0), 90), ((0, 0, 1), -90), ((1, 1, 0), 50)])
def test_sides_and_axes_follow_the_body_when_the_file_is_turned(character, skin, axis, deg):
    R = rotation_matrix(np.asarray(axis) / np.linalg.norm(axis), np.radians(deg))
    found = skin_rig(character.mesh.vertices @ R.T, _skinned(character, skin, R).skin)
    # a quarter turn keeps the axes on coordinate axes, where they snap; the biped's neck
    # leans 0.6 degrees off its ankles' vertical otherwise
    tol = 1e-9 if deg == 90 or deg == -90 else 1e-2
    np.testing.assert_allclose(found.frame.up, R @ (0, 1, 0), atol=tol)
    np.testing.assert_allclose(found.frame.front, R @ (0, 0, 1), atol=tol)
    for name, p in _expected(character, R).items():
        np.testing.assert_allclose(found.joints[name], p, atol=1e-9, err_msg=name)
        assert (p @ found.frame.left > 0) == name.startswith("left"), name


def test_a_file_naming_its_sides_mirrored_is_read_by_the_body(character):
    mirrored = _skin(character, names=lambda n: n.replace("Left", "@").replace("Right", "Left").replace("@", "Right"))
    found = skin_rig(character.mesh.vertices, mirrored)
    assert found.swapped and found.bones["left_hip"] == "RightUpLeg"
    for name, p in _expected(character).items():
        np.testing.assert_allclose(found.joints[name], p, atol=1e-12, err_msg=name)
    assert set(found.parts["left_hand"]) == set(character.regions["left_hand"])


def test_given_axes_replace_the_skins_and_bad_ones_are_refused(character, skin):
    V = character.mesh.vertices
    backwards = skin_rig(V, skin, up=(0, 2, 0), front=(0, 0.1, -1))   # facing -z, its left is -x
    np.testing.assert_allclose([backwards.frame.up, backwards.frame.front], [[0, 1, 0], [0, 0, -1]], atol=1e-12)
    assert backwards.swapped
    np.testing.assert_allclose(backwards.joints["left_hip"], character.joints["right_hip"], atol=1e-12)
    for axes in ({"up": (1, 0, 0)}, {"up": (0, 0, 0)}, {"front": (0, 1, 0)}, {"front": (np.nan, 0, 1)}):
        with pytest.raises(RigError) as e:
            skin_rig(V, skin, **axes)
        assert e.value.code == "rig_bad_axis", axes


def test_a_skin_without_a_humanoid_skeleton_is_not_read(character):
    V = character.mesh.vertices
    names = ["root", "leg-left", "leg-right", "torso", "arm-left", "arm-right", "head"]   # Kenney's: no knees
    bind = np.tile(np.eye(4), (len(names), 1, 1))
    kenney = Skin(names, np.array([-1, 0, 0, 0, 3, 3, 3]), bind, bind, sp.csr_matrix((len(V), len(names))))
    assert skin_rig(V, kenney) is None
    far = _skin(character)
    far.bind[:, :3, 3] += 10.0   # bound in another space than the mesh
    assert skin_rig(V, far) is None


def test_user_joints_override_the_skin_and_the_geometry(character, skin):
    knee = character.joints["left_knee"] + (0, 0.02, 0.01)
    rig = rig_humanoid(_skinned(character, skin), joints={"left_knee": knee.tolist()})
    assert rig.source == "user" and rig.to_dict()["source"] == "user"
    np.testing.assert_allclose(rig.joints["left_knee"], knee)
    np.testing.assert_allclose(rig.joints["left_hip"], character.joints["left_hip"], atol=1e-12)
    shin = next(h for h in rig.handles if h.name == "left_shin")
    np.testing.assert_allclose(shin.center, knee)

    everything = {k: v.tolist() for k, v in rig.joints.items()}
    alone = rig_humanoid(character.mesh, joints=everything)   # no skin, nothing detected
    assert alone.source == "user"
    np.testing.assert_allclose(alone.frame.up, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(alone.frame.front, [0, 0, 1], atol=1e-12)
    assert all(np.allclose(alone.joints[k], everything[k]) for k in JOINT_NAMES)


@pytest.mark.parametrize("joints", [{"left_kneecap": [0, 0, 0]}, {"left_knee": [0, 0]}, {"neck": [0, float("nan"), 0]}])
def test_bad_user_joints_are_refused(character, joints):
    with pytest.raises(RigError) as e:
        rig_humanoid(character.mesh, joints=joints)
    assert e.value.code == "rig_bad_joints"


@pytest.mark.parametrize("moved, onto", [("right_hip", ["left_hip"]), ("neck", ["left_ankle", "right_ankle"])])
def test_a_full_set_of_joints_without_a_body_frame_is_refused(character, moved, onto):
    joints = {**character.joints, "spine": character.joints["pelvis"], "chest": character.joints["neck"]}
    joints[moved] = np.mean([joints[j] for j in onto], axis=0)   # hips together, the neck at the feet
    with pytest.raises(RigError) as e:
        rig_humanoid(character.mesh, joints=joints)
    assert e.value.code == "rig_bad_joints"


# -- real skinned characters ---------------------------------------------------------------

REAL = ["Mannequin.glb", "Michelle.glb", "Ely.glb", "Adventurer.glb", "Saxon.glb", "RobotExpressive.glb", "Knight.glb",
        pytest.param("Ybot.fbx", marks=needs_fbx)]


@pytest.mark.parametrize("name", REAL)
def test_real_skinned_characters_rig_from_their_skin_with_plausible_joints(name):
    mesh = Mesh.load(shared_character_path(name))
    rig = rig_humanoid(mesh)
    assert rig.source == "skin"
    f, J = rig.frame, rig.joints
    np.testing.assert_allclose([f.up, f.front], [[0, 1, 0], [0, 0, 1]], atol=1e-12)   # as the files stand
    q = {k: f.coords(v)[0] / f.height for k, v in J.items()}   # [left, height, front], fractions of the height
    for side, sign in (("left", 1), ("right", -1)):
        hip, knee, ankle = (J[f"{side}_{j}"] for j in ("hip", "knee", "ankle"))
        along = (knee - hip) @ (ankle - hip) / ((ankle - hip) @ (ankle - hip))
        assert 0.3 < along < 0.7, f"{side} knee {along:.2f} of the way from hip to ankle"
        assert q[f"{side}_hip"][1] > q[f"{side}_knee"][1] > q[f"{side}_ankle"][1]
        for j in ("hip", "shoulder", "elbow", "wrist"):
            assert sign * (q[f"{side}_{j}"][0] - q["pelvis"][0]) > 0.02, f"{side}_{j} on its side"
        assert q[f"{side}_toe"][2] > q[f"{side}_heel"][2]
    assert q["head_top"][1] > q["neck"][1] > q["chest"][1] > q["spine"][1] > q["pelvis"][1]
    ids = np.concatenate(list(rig.parts.values()))
    assert len(ids) == mesh.n_vertices == len(np.unique(ids))


def test_use_skin_false_places_the_joints_from_the_geometry(character, skin):
    rig = rig_humanoid(_skinned(character, skin), use_skin=False)
    assert rig.source == "geometry"
    assert np.linalg.norm(rig.joints["left_knee"] - character.joints["left_knee"]) > 1e-6


@pytest.mark.parametrize("deg, snapped", [(15.0, True), (35.0, False)])
def test_a_skinned_rest_pose_leaning_up_to_25_degrees_stands_on_the_files_up(character, skin, deg, snapped):
    """A skin's up (ankles to neck) snaps onto the file's axis within ``SKIN_SNAP_DEG``: a
    hunched warrior's neck sits 19 degrees off +Y over its ankles, and its walk's floor tilted."""
    R = rotation_matrix(np.array([1.0, 0.0, 0.0]), np.radians(deg))
    rig = rig_humanoid(_skinned(character, skin, R))
    if snapped:
        np.testing.assert_allclose(rig.frame.up, [0.0, 1.0, 0.0], atol=1e-12)
    else:          # the body's own up (the biped's neck sits a fraction of a degree off its ankles)
        assert np.degrees(np.arccos(rig.frame.up @ R @ [0.0, 1.0, 0.0])) < 1.0


def _gloved(character, skin, elbow_weight=0.0):
    """The biped skinned by ``skin`` wearing a glove: a second shell over its left forearm and
    hand (their faces copied 3 % out from the bones), weighted as the skin weights the skin
    beneath it, the glove's elbow end (within 0.3 of the forearm from the elbow) ``elbow_weight``
    on the upper arm; and the glove's vertex ids."""
    V, F, J = character.mesh.vertices, character.mesh.faces, character.joints
    regions = np.union1d(character.regions["left_forearm"], character.regions["left_hand"])
    faces = F[np.isin(F, regions).all(axis=1)]
    ids = np.unique(faces)
    elbow, wrist = J["left_elbow"], J["left_wrist"]
    axis = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    along = (V[ids] - elbow) @ axis
    out = V[ids] - elbow - np.outer(along, axis)
    glove = V[ids] + 0.03 * out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
    new = len(V) + np.arange(len(ids))
    remap = np.zeros(len(V), dtype=np.int64)
    remap[ids] = new
    W = sp.vstack([skin.weights, skin.weights[ids]]).tolil()
    near = new[along < 0.3 * np.linalg.norm(wrist - elbow)]
    upper = skin.joint_names.index("mixamorig:LeftArm")
    if elbow_weight:
        W[near, :] = W[near, :] * (1.0 - elbow_weight)
        W[near, upper] = elbow_weight
    worn = Skin(skin.joint_names, skin.parents, skin.bind, skin.node, W.tocsr(), skin.humanoid)
    mesh = Mesh(np.vstack([V, glove]), np.vstack([F, remap[faces]]), name="gloved", skin=worn)
    return mesh, new, near


def test_a_shell_that_does_not_reach_its_parts_parent_is_held_by_its_part_up_to_the_joint(character, skin):
    """A glove weighted to the forearm and the hand, none of it to the upper arm, has nothing
    to bend at the elbow: the forearm handle holds what the skin carries by the forearm alone,
    rigidly, from its elbow end (RobotExpressive's forearm piece, left free there and glued to
    the upper arm's plate, stretched 69 % in its dance) to the end of the handle's band. A glove
    whose elbow end the skin blends with the upper arm is a sleeve that bends there: its end
    stays free."""
    mesh, glove, near = _gloved(character, skin)
    rig = rig_humanoid(mesh)
    forearm = next(h for h in rig.handles if h.name == "left_forearm")
    weight = np.zeros(mesh.n_vertices)
    weight[forearm.vertices] = forearm.weights
    carried = glove[mesh.skin.dominant()[glove] == mesh.skin.joint_names.index("mixamorig:LeftForeArm")]
    elbow, wrist = rig.joints["left_elbow"], rig.joints["left_wrist"]
    along = (mesh.vertices[carried] - elbow) @ (wrist - elbow) / ((wrist - elbow) @ (wrist - elbow))
    assert (along < 0.25).any() and (weight[carried[along < 0.75]] == 1.0).all()   # from the elbow on
    assert (weight[carried[along > 0.85]] < 1.0).all()       # the wrist still bends clear of its band
    hand = next(h for h in rig.handles if h.name == "left_hand")
    assert not np.isin(carried, hand.vertices).any()

    mesh, glove, near = _gloved(character, skin, elbow_weight=0.5)
    forearm = next(h for h in rig_humanoid(mesh).handles if h.name == "left_forearm")
    weight = np.zeros(mesh.n_vertices)
    weight[forearm.vertices] = forearm.weights
    assert (weight[near] < 1.0).any()


def test_fingers_hanging_from_the_forearm_belong_to_the_hand(character, skin):
    """RobotExpressive's thumbs hang from its forearm bone: they go to the hand of that side,
    not to the forearm, which the wrist would then bend away from them."""
    order = list(skin.joint_names)
    parents = skin.parents.copy()
    parents[order.index("mixamorig:LeftHandIndex1")] = order.index("mixamorig:LeftForeArm")
    moved = Skin(skin.joint_names, parents, skin.bind, skin.node, skin.weights, skin.humanoid)
    found = skin_rig(character.mesh.vertices, moved)
    finger = np.flatnonzero(skin.dominant() == order.index("mixamorig:LeftHandIndex1"))
    assert len(finger) and np.isin(finger, found.parts["left_hand"]).all()


def test_a_held_piece_resting_on_a_surface_that_deforms_is_let_go_and_one_among_held_pieces_kept():
    """A shoulder pad held by the chest and glued mostly to free skin would pin it: let go, it
    follows the skin by the glue. A plate glued mostly to held plates stays held; letting one go
    frees its contacts, so a plate resting on it is let go in turn."""
    from engine.core.rigging.humanoid import _off_the_surface

    shells = np.repeat([0, 1, 2], 3)            # the body (free), then two pieces
    pad = {"chest": np.array([3, 4, 5])}
    assert _off_the_surface(pad, shells, np.array([[3, 0], [4, 1]])) == {}
    plates = {"left_upper_arm": np.array([3, 4, 5]), "left_forearm": np.array([6, 7, 8])}
    kept = _off_the_surface(plates, shells, np.array([[5, 6], [4, 7], [3, 0]]))
    assert sorted(kept) == sorted(plates)
    assert _off_the_surface(plates, shells, np.array([[3, 0], [4, 1], [5, 6]])) == {}


def test_shells_skinned_uniformly_over_two_joints_are_blended_pieces():
    """Skinning moves a shell whose every vertex has the same weights by one blended
    transform, whole; one weighted wholly to one joint is a rigidly skinned piece instead,
    and a shell whose weights vary, or that has none, is neither."""
    from engine.core.rigging.segments import blended_pieces

    shells = np.repeat([0, 1, 2, 3, 4, 5], [20, 3, 3, 3, 3, 3])     # the body, then five small shells
    rows = {1: [(0, 0.5), (1, 0.5)], 2: [(0, 1.0)], 4: [(0, 0.7), (2, 0.3)], 5: [(0, 0.5), (1, 0.5)]}
    W = sp.lil_matrix((len(shells), 3))
    W[:20, 0] = 1.0
    for shell, weights in rows.items():
        for joint, w in weights:
            W[shells == shell, joint] = w
    W[np.flatnonzero(shells == 4)[0], 2] = 0.2                 # one vertex of shell 4 weighs otherwise
    W[np.flatnonzero(shells == 4)[0], 0] = 0.8
    W[np.flatnonzero(shells == 5)[0], 1] = 0.0                 # shell 5: one vertex lacks joint 1's weight
    W[np.flatnonzero(shells == 5)[0], 2] = 0.5
    skin = Skin(["a", "b", "c"], np.array([-1, 0, 1]), np.tile(np.eye(4), (3, 1, 1)), np.tile(np.eye(4), (3, 1, 1)),
                W.tocsr(), {})
    assert blended_pieces(skin, shells).tolist() == [1]
    assert blended_pieces(None, shells).tolist() == []


def test_a_joint_ball_skinned_half_to_each_bone_is_never_split_between_handles(character, skin):
    """A mech's joint ball, a shell around the elbow weighted 0.5 to the upper arm and 0.5 to
    the forearm: the upper arm's handle held part of it, the forearm turned the rest and the
    ball stretched (a Quaternius mech's shoulder ball, half in the chest handle: walk 0.27 ->
    0.58). It is no part of a handle now, and rides whole; weighted unevenly (a sleeve), the
    two handles hold their ends of it."""
    V, F = character.mesh.vertices, character.mesh.faces
    centre = character.joints["left_elbow"]
    u, v = np.meshgrid(np.linspace(0.2, np.pi - 0.2, 8), np.linspace(0, 2 * np.pi, 12, endpoint=False))
    ball = centre + 0.1 * np.stack([np.sin(u) * np.cos(v), np.cos(u), np.sin(u) * np.sin(v)], axis=-1).reshape(-1, 3)
    from scipy.spatial import ConvexHull
    faces = ConvexHull(ball).simplices + len(V)
    ids = len(V) + np.arange(len(ball))
    order = list(skin.joint_names)
    upper, lower = order.index("mixamorig:LeftArm"), order.index("mixamorig:LeftForeArm")

    def rigged(share):
        W = sp.vstack([skin.weights, sp.csr_matrix((len(ball), len(order)))]).tolil()
        W[ids, upper] = 1.0 - share
        W[ids, lower] = share
        worn = Skin(skin.joint_names, skin.parents, skin.bind, skin.node, W.tocsr(), skin.humanoid)
        mesh = Mesh(np.vstack([V, ball]), np.vstack([F, faces]), name="ball", skin=worn)
        return rig_humanoid(mesh)

    held = [np.isin(ids, h.vertices).sum() for h in rigged(np.full(len(ball), 0.5)).handles]
    assert all(count in (0, len(ball)) for count in held)
    uneven = rigged(np.clip((ball[:, 0] - centre[0]) / 0.2 + 0.5, 0, 1))     # towards the hand, more to it
    assert any(0 < np.isin(ids, h.vertices).sum() < len(ball) for h in uneven.handles)


def _plated(character, skin, regions):
    """The biped skinned by ``skin`` wearing a plate over each of its ``regions`` (their faces
    copied 3 % out from the bones, weighted wholly to the region's joint, as a robot's plates);
    and each plate's vertex ids."""
    V, F = character.mesh.vertices, character.mesh.faces
    joint = {"pelvis": "Hips", "left_thigh": "LeftUpLeg", "left_shin": "LeftLeg", "left_foot": "LeftFoot",
             "left_upper_arm": "LeftArm", "left_forearm": "LeftForeArm"}
    ends = {"pelvis": ("pelvis", "neck"), "left_thigh": ("left_hip", "left_knee"), "left_shin": ("left_knee", "left_ankle"),
            "left_foot": ("left_ankle", "left_toe"), "left_upper_arm": ("left_shoulder", "left_elbow"),
            "left_forearm": ("left_elbow", "left_wrist")}
    points, faces, columns, plates, n = [V], [F], [], {}, len(V)
    for region in regions:
        inside = F[np.isin(F, character.regions[region]).all(axis=1)]
        ids = np.unique(inside)
        a, b = (character.joints[j] for j in ends[region])
        axis = (b - a) / np.linalg.norm(b - a)
        out = V[ids] - a - np.outer((V[ids] - a) @ axis, axis)
        points.append(V[ids] + 0.03 * out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9))
        remap = np.zeros(len(V), dtype=np.int64)
        remap[ids] = n + np.arange(len(ids))
        faces.append(remap[inside])
        plates[region] = n + np.arange(len(ids))
        columns.append(np.full(len(ids), skin.joint_names.index(f"mixamorig:{joint[region]}")))
        n += len(ids)
    rows, cols = np.arange(len(V), n), np.concatenate(columns)
    W = sp.vstack([skin.weights, sp.csr_matrix((np.ones(len(rows)), (rows - len(V), cols)),
                                               shape=(len(rows), len(skin.joint_names)))]).tocsr()
    worn = Skin(skin.joint_names, skin.parents, skin.bind, skin.node, W, skin.humanoid)
    return Mesh(np.vstack(points), np.vstack(faces), name="plated", skin=worn), plates


def _weights(rig, n):
    weight = np.zeros(n)
    for h in rig.handles:
        weight[h.vertices] = h.weights
    return weight


def _held_plate(rig, plates, name):
    """The vertices of the plate ``name`` that its own handle holds."""
    return np.intersect1d(plates[name], next(h for h in rig.handles if h.name == name).vertices)


def test_plates_on_the_two_sides_of_a_knee_bend_at_their_rims_and_an_arms_do_not(character, skin, monkeypatch):
    """A robot's thigh and shin plates, each carried by its bone alone, are held rigid but within
    PLATE_BAND of the height of each other, where their weights rise from 0 at the other
    plate: the glue keeps them together as the knee bends. The arm's plates, which the forearm
    also twists, are weighted as without the rule."""
    from scipy.spatial import cKDTree

    import engine.core.rigging.humanoid as humanoid

    mesh, plates = _plated(character, skin, ("left_thigh", "left_shin", "left_upper_arm", "left_forearm"))
    rig = rig_humanoid(mesh)
    weight = _weights(rig, mesh.n_vertices)
    V, band = mesh.vertices, humanoid.PLATE_BAND * rig.frame.height
    for mine, other in (("left_shin", "left_thigh"), ("left_thigh", "left_shin")):
        ids = _held_plate(rig, plates, mine)
        assert len(ids) > 0.5 * len(plates[mine])
        d = cKDTree(V[_held_plate(rig, plates, other)]).query(V[ids])[0]
        assert (d < 0.5 * band).any() and (d > band).any()
        np.testing.assert_allclose(weight[ids], np.minimum(d / band, 1.0), atol=1e-12)
    monkeypatch.setattr(humanoid, "_plate_rims", lambda kept, firm, V, edges, band: np.ones(len(firm)))
    rigid = _weights(rig_humanoid(mesh), mesh.n_vertices)
    legs = np.concatenate([plates["left_thigh"], plates["left_shin"]])
    assert (rigid[legs[weight[legs] > 0]] == 1.0).all()       # held rigid without the rule
    arms = np.concatenate([plates["left_upper_arm"], plates["left_forearm"]])
    np.testing.assert_array_equal(weight[arms], rigid[arms])
    np.testing.assert_array_equal(weight[:len(character.mesh.vertices)], rigid[:len(character.mesh.vertices)])


def _leg_strips(spacing):
    """``(kept, V, edges)``: flat plates down a left leg, pelvis to foot, each a grid of
    ``spacing`` (mesh units) 0.1 wide, 0.01 apart, as ``kept`` handle -> vertex ids (the right
    leg's empty)."""
    spans = {"pelvis": (0.9, 1.0), "left_thigh": (0.5, 0.89), "left_shin": (0.1, 0.49), "left_foot": (0.0, 0.09)}
    points, faces, kept, n = [], [], {}, 0
    for name, (low, high) in spans.items():
        x, y = np.meshgrid(np.linspace(0, 0.1, int(round(0.1 / spacing)) + 1),
                           np.linspace(low, high, max(int(round((high - low) / spacing)), 1) + 1))
        rows, cols = x.shape
        k = np.arange(rows * cols).reshape(rows, cols)
        quads = np.stack([k[:-1, :-1], k[:-1, 1:], k[1:, 1:], k[1:, :-1]], axis=-1).reshape(-1, 4)
        faces.append(n + np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
        points.append(np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]))
        kept[name] = n + np.arange(x.size)
        n += x.size
    kept.update({f"right_{part}": np.zeros(0, dtype=np.int64) for part in ("thigh", "shin", "foot")})
    V = np.vstack(points)
    return kept, V, Mesh(V, np.vstack(faces)).edges


def test_at_a_hip_and_an_ankle_only_the_parents_plate_bends_at_its_rim():
    """Within the band of each other, the pelvis's plate bends by the thigh's, the thigh's and the
    shin's by each other (the knee) and the shin's by the foot's, weights ``d / band``; the thigh's
    plate stays rigid by the pelvis (glued to the pelvis's, a bending thigh rim tore as a mech's
    run swung the thigh) and the foot's stays rigid whole."""
    from engine.core.rigging.humanoid import _plate_rims

    kept, V, edges = _leg_strips(0.01)
    band = 0.06
    weight = _plate_rims(kept, np.ones(len(V), dtype=bool), V, edges, band)
    y = V[:, 1]

    def rising(ids, start):
        np.testing.assert_allclose(weight[ids], np.minimum(np.abs(y[ids] - start) / band, 1.0), atol=1e-12)

    rising(kept["pelvis"], 0.89)
    thigh = kept["left_thigh"]
    np.testing.assert_array_equal(weight[thigh[y[thigh] > 0.6]], 1.0)      # by the pelvis: rigid
    rising(thigh[y[thigh] <= 0.6], 0.49)
    shin = kept["left_shin"]
    np.testing.assert_allclose(weight[shin], np.minimum(np.minimum(y[shin] - 0.09, 0.5 - y[shin]) / band, 1.0),
                               atol=1e-12)
    np.testing.assert_array_equal(weight[kept["left_foot"]], 1.0)
    loose = np.ones(len(V), dtype=bool)
    loose[kept["pelvis"]] = False            # what the skin does not carry rigidly is not rimmed
    np.testing.assert_array_equal(_plate_rims(kept, loose, V, edges, band)[kept["left_thigh"]][y[thigh] > 0.6], 1.0)


def test_a_plate_too_coarse_for_its_rim_stays_rigid():
    """A rim whose edges are longer than RIM_EDGE_SHARE of the band does not bend: across it, one
    edge would take the whole bend."""
    from engine.core.rigging.humanoid import RIM_EDGE_SHARE, _plate_rims

    band = 0.06
    for spacing, bends in ((0.4 * RIM_EDGE_SHARE * band, True), (2.5 * RIM_EDGE_SHARE * band, False)):
        kept, V, edges = _leg_strips(spacing)
        assert (_plate_rims(kept, np.ones(len(V), dtype=bool), V, edges, band) < 1.0).any() == bends, spacing


@pytest.mark.parametrize("chain, hip", [
    (["DEF-thigh.L", "DEF-thigh.L.001"], "DEF-thigh.L"),               # Rigify: two segments of one thigh
    (["pelvis.L", "upperleg01.L", "upperleg02.L"], "upperleg01.L"),     # MakeHuman: a hip bone over them
    (["Thigh.L", "UpperLeg.L"], "UpperLeg.L"),                         # a robed wizard's
])
def test_a_thigh_bone_above_the_leg_is_a_hip_bone_but_segments_of_the_thigh_are_not(chain, hip):
    from engine.core.rigging.skinrig import _bones, bone_kinds

    names = ["Hips", "Spine", "Neck", "Head", "LeftArm", "LeftForeArm", "LeftHand"] + chain + ["LeftLeg", "LeftFoot"]
    parents = [-1, 0, 1, 2, 1, 4, 5] + [0] + list(range(7, 7 + len(chain) - 1)) + [6 + len(chain), 7 + len(chain)]
    mirrored = [n.replace("Left", "Right").replace(".L", ".R") for n in names[4:]]
    names, parents = names + mirrored, parents + [p if p < 4 else p + len(names) - 4 for p in parents[4:]]
    skin = Skin(names, np.array(parents), np.tile(np.eye(4), (len(names), 1, 1)), np.tile(np.eye(4), (len(names), 1, 1)),
                sp.csr_matrix((1, len(names))), {})
    kinds, sides = bone_kinds(skin)
    assert names[_bones(skin, kinds, sides)["left_hip"]] == hip
    assert [k for n, k in zip(names, kinds) if n in chain] == ["hip_bone" if names.index(n) < names.index(hip) else "thigh"
                                                             for n in chain]


def test_an_unnamed_bone_above_an_unnamed_head_is_not_the_head(character):
    """A hat's or a ponytail's bone left ``Bone.006`` on the head is no part of the neck: the
    head stays the second joint above the chest."""
    from engine.core.rigging.skinrig import bone_kinds

    unnamed = _skin(character, names=lambda n: DEFAULT_TRUNK.get(n, f"mixamorig:{n}"))
    hat = Skin(unnamed.joint_names + ["Bone.006"], np.append(unnamed.parents, unnamed.joint_names.index("Bone.005")),
               np.concatenate([unnamed.bind, unnamed.bind[-1:]]), np.concatenate([unnamed.node, unnamed.node[-1:]]),
               sp.hstack([unnamed.weights, sp.csr_matrix((unnamed.weights.shape[0], 1))]).tocsr(), {})
    kinds, _ = bone_kinds(hat)
    assert dict(zip(hat.joint_names, kinds))["Bone.005"] == "head" and kinds[-1] is None
