"""Motion clips (issue 29): BVH and glTF animations read into world joint motion, joints named after the rig's."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from engine.core.motion.clips import Clip, joint_map, read_clip, takes
from engine.errors import ClipError
from tests.helpers import REPO, shared_character_path

MOTION = REPO.parent / "shared" / "motion"

#: A Mixamo-named skeleton facing +z (left at +x), legs straight down, arms out (T-pose):
#: ``name -> (parent, offset)``, parents first; thigh and shin 0.42 long.
SKELETON = {
    "Hips": (None, (0.0, 0.95, 0.0)), "Spine": ("Hips", (0.0, 0.1, 0.0)), "Spine2": ("Spine", (0.0, 0.2, 0.0)),
    "Neck": ("Spine2", (0.0, 0.25, 0.0)), "Head": ("Neck", (0.0, 0.1, 0.0)),
    **{f"{side}{part}": (parent if parent == "Hips" else f"{side}{parent}", (sign * x, y, z))
       for side, sign in (("Left", 1.0), ("Right", -1.0))
       for part, parent, (x, y, z) in (("UpLeg", "Hips", (0.1, -0.05, 0.0)), ("Leg", "UpLeg", (0.0, -0.42, 0.0)),
                                       ("Foot", "Leg", (0.0, -0.42, 0.0)), ("ToeBase", "Foot", (0.0, -0.06, 0.12)))},
    **{f"{side}{part}": (parent if parent == "Spine2" else f"{side}{parent}", (sign * x, y, 0.0))
       for side, sign in (("Left", 1.0), ("Right", -1.0))
       for part, parent, (x, y) in (("Arm", "Spine2", (0.18, 0.15)), ("ForeArm", "Arm", (0.28, 0.0)),
                                    ("Hand", "ForeArm", (0.25, 0.0)))},
}


def write_bvh(path, frames, fps=24.0, skeleton=SKELETON):
    """A BVH file of ``skeleton``; ``frames`` a list of ``{joint: (rx, ry, rz) degrees}`` plus an
    optional ``"root": (x, y, z)`` (the Hips' position, default its offset). Channels ZXY."""
    children = {name: [c for c, (p, _) in skeleton.items() if p == name] for name in skeleton}
    lines, order = ["HIERARCHY"], []

    def joint(name, depth):
        pad = "  " * depth
        order.append(name)
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(pad + "{")
        offset = (0.0, 0.0, 0.0) if depth == 0 else skeleton[name][1]
        lines.append(f"{pad}  OFFSET {offset[0]} {offset[1]} {offset[2]}")
        channels = "6 Xposition Yposition Zposition " if depth == 0 else "3 "
        lines.append(f"{pad}  CHANNELS {channels}Zrotation Xrotation Yrotation")
        for child in children[name]:
            joint(child, depth + 1)
        if not children[name]:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0 0.05 0", pad + "  }"])
        lines.append(pad + "}")

    joint(next(iter(skeleton)), 0)
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {1.0 / fps}"]
    root = next(iter(skeleton))
    for f in frames:
        values = list(f.get("root", skeleton[root][1]))
        for name in order:
            rx, ry, rz = f.get(name, (0.0, 0.0, 0.0))
            values += [rz, rx, ry]
        lines.append(" ".join(f"{v:.6f}" for v in values))
    path.write_text("\n".join(lines) + "\n")
    return path


def shared(folder, name):
    path = folder / name
    if not path.exists():
        pytest.skip(f"{path} not found (the shared files live beside the repository)")
    return path


@pytest.mark.parametrize("name, frames", [("cmu_131_01_start_walk_stop.bvh", 994), ("cmu_131_03_start_hop_stop.bvh", 1102),
                                          ("walk.bvh", 299), ("cmu_run.bvh", 174)])
def test_shared_bvh_clips_read_with_their_joints_rate_and_frames(name, frames):
    path = shared(MOTION, name)
    declared = sum(line.split()[0] in ("ROOT", "JOINT") for line in path.read_text().splitlines() if line.split())
    clip = read_clip(path)
    assert (len(clip.names), clip.frames, clip.fps) == (declared, frames, 120.0)
    assert clip.positions.shape == (frames, declared, 3) and clip.rotations.shape == (frames, declared, 3, 3)
    assert np.allclose(clip.rotations @ np.swapaxes(clip.rotations, -1, -2), np.eye(3), atol=1e-6)
    assert clip.parents[0] == -1 and (clip.parents[1:] < np.arange(1, declared)).all()


def test_a_bvh_places_each_joint_by_its_parents_offset_and_zxy_euler_channels(tmp_path):
    path = write_bvh(tmp_path / "one.bvh", [{}, {"root": (1.0, 2.0, 3.0), "Hips": (40.0, 50.0, 30.0),
                                                 "LeftUpLeg": (90.0, 0.0, 0.0)}], fps=30)
    clip = read_clip(path)
    assert clip.fps == 30 and clip.frames == 2 and clip.take == "one"
    hip, knee = clip.names.index("LeftUpLeg"), clip.names.index("LeftLeg")
    R = Rotation.from_euler("ZXY", [30.0, 40.0, 50.0], degrees=True).as_matrix()   # intrinsic, channel order
    assert np.allclose(clip.positions[1, 0], (1.0, 2.0, 3.0))
    assert np.allclose(clip.positions[1, hip], (1.0, 2.0, 3.0) + R @ (0.1, -0.05, 0.0))
    bent = Rotation.from_euler("X", 90.0, degrees=True).as_matrix()
    assert np.allclose(clip.positions[1, knee], clip.positions[1, hip] + R @ bent @ (0.0, -0.42, 0.0))
    assert np.allclose(clip.rest_positions[knee], (0.1, -0.05 - 0.42, 0.0))   # rest: every channel zero
    assert np.allclose(clip.rest_rotations, np.eye(3))


def test_resampling_interpolates_between_frames_and_keeps_a_range(tmp_path):
    frames = [{"root": (0.1 * f, 0.95, 0.0), "LeftLeg": (10.0 * f, 0.0, 0.0)} for f in range(7)]
    clip = read_clip(write_bvh(tmp_path / "bend.bvh", frames, fps=6), fps=12, start=0.25, end=0.75)
    assert clip.fps == 12 and np.allclose(clip.times, np.arange(7) / 12)
    assert np.allclose(clip.positions[:, 0, 0], 0.1 * 6 * (0.25 + clip.times))   # 1.5 .. 4.5 source frames
    knee = clip.names.index("LeftLeg")
    local = np.swapaxes(clip.rotations[:, clip.parents[knee]], 1, 2) @ clip.rotations[:, knee]
    angles = np.degrees(Rotation.from_matrix(local).magnitude())
    assert np.allclose(angles, 10.0 * 6 * (0.25 + clip.times), atol=1e-6)


@pytest.mark.parametrize("name, take, start, end, code", [
    ("missing.bvh", None, None, None, "clip_file_not_found"), ("clip.fbx", None, None, None, "clip_format_unsupported"),
    ("clip.bvh", "other", None, None, "clip_unknown_take"), ("clip.bvh", None, 0.5, 0.2, "clip_bad_range"),
    ("clip.bvh", None, None, 9.0, "clip_bad_range"), ("broken.bvh", None, None, None, "clip_parse_error"),
    ("pose.bvh", None, None, None, "clip_too_short"), ("clip.bvh", None, 0.0, 0.01, "clip_too_short")])
def test_unreadable_clips_and_bad_ranges_raise_coded_errors(tmp_path, name, take, start, end, code):
    write_bvh(tmp_path / "clip.bvh", [{}] * 25)
    write_bvh(tmp_path / "pose.bvh", [{}])
    (tmp_path / "clip.fbx").write_bytes(b"x")
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    with pytest.raises(ClipError) as e:
        read_clip(tmp_path / name, take=take, start=start, end=end)
    assert e.value.code == code
    if name.endswith(".fbx"):      # Mixamo ships its motion as FBX: the message says how to convert it
        assert "Export > glTF" in str(e.value)


@pytest.mark.parametrize("fps", [0.0, -5.0, float("nan"), 1001.0, 1e9])
def test_a_resampling_rate_outside_what_any_job_takes_is_refused_not_allocated(tmp_path, fps):
    """fps 1e9 asked the library for 212 GiB of frames (a MemoryError); the protocol stops at 1000."""
    write_bvh(tmp_path / "clip.bvh", [{}] * 25)
    with pytest.raises(ClipError) as e:
        read_clip(tmp_path / "clip.bvh", fps=fps)
    assert e.value.code == "clip_bad_range" and "at most 1000" in str(e.value)


def _cut(text, keep):
    """``text`` with its lines from ``keep`` (a predicate of line number and line) on dropped."""
    lines = text.splitlines()
    return "\n".join(line for k, line in enumerate(lines) if keep(k, line, lines)) + "\n"


@pytest.mark.timeout(20)   # the reader waited forever for the lines of a file cut short
@pytest.mark.parametrize("damage, message", [
    (lambda text: _cut(text, lambda k, line, lines: k < len(lines) // 3), "no MOTION section"),
    (lambda text: _cut(text, lambda k, line, lines: k < len(lines) - 10), "promises 25 frames and holds 15"),
    (lambda text: text.replace("}\nMOTION", "MOTION"), "opens"),
    (lambda text: text.replace("Frames: 25", "Frames: many"), "whole number"),
    (lambda text: text[:text.rindex("\n", 0, -1)] + "\n" + "nan " * 60 + "\n", "not a number (nan or inf) in a position channel: frame 25"),
    (lambda text: text.replace("0.000000 0.000000 0.000000\n", "0.000000 inf 0.000000\n", 1), "rotation channel: frame 1")])
def test_a_bvh_cut_short_or_holding_nan_gives_a_coded_error_at_once(tmp_path, damage, message):
    path = write_bvh(tmp_path / "clip.bvh", [{}] * 25)
    path.write_text(damage(path.read_text()))
    with pytest.raises(ClipError) as e:
        read_clip(path)
    assert e.value.code == "clip_parse_error" and message in str(e.value)


@pytest.mark.timeout(60)
def test_a_mangled_bvh_reads_or_gives_a_coded_error(tmp_path):
    """Lines dropped, doubled, swapped or cut and tokens replaced (a brace, a keyword, nan, 1e400):
    every file reads or raises ``ClipError``, none hangs or leaks another exception (an OFFSET
    of nan unpacked wrongly, a frame time of 1e400 gave zero frames a second)."""
    import random

    lines = write_bvh(tmp_path / "clip.bvh", [{"LeftLeg": (5.0 * f, 0.0, 0.0)} for f in range(8)]).read_text().splitlines()
    rng, outcomes = random.Random(7), set()
    for k in range(300):
        mangled = list(lines)
        i, j = rng.randrange(len(mangled)), rng.randrange(len(mangled))
        op = k % 5
        if op == 0:
            del mangled[i]
        elif op == 1:
            mangled.insert(i, mangled[i])
        elif op == 2:
            mangled[i], mangled[j] = mangled[j], mangled[i]
        elif op == 3:
            mangled = mangled[:i]
        else:
            tokens = mangled[i].split() or [""]
            tokens[rng.randrange(len(tokens))] = rng.choice(["{", "}", "JOINT", "End", "MOTION", "nan", "1e400", "x", ""])
            mangled[i] = " ".join(tokens)
        path = tmp_path / f"mangled{k}.bvh"
        path.write_text("\n".join(mangled) + "\n")
        try:
            read_clip(path)
            outcomes.add("read")
        except ClipError as e:
            outcomes.add(e.code)
    assert {"read", "clip_parse_error"} <= outcomes


@pytest.mark.timeout(120)
def test_a_gltf_with_mangled_animation_json_reads_or_gives_a_coded_error(tmp_path):
    """Accessors, buffer views, samplers, channels and nodes of Saxon's glb given wrong values
    (a string, -1, 0, 1e9, nan) or dropped: its takes and first take read or raise
    ``ClipError`` (a KeyError or an IndexError from a reader left the engine an internal_error)."""
    import json
    import random
    import struct

    data = shared_character_path("Saxon.glb").read_bytes()
    size = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + size])
    binary = data[28 + size:28 + size + struct.unpack_from("<I", data, 20 + size)[0]]
    fields = [(key, i, name) for key in ("accessors", "bufferViews", "animations", "nodes")
              for i, item in enumerate(document[key]) for name in item]
    rng, outcomes = random.Random(11), set()
    for k in range(120):
        mangled = json.loads(json.dumps(document))
        key, i, name = rng.choice(fields)
        if k % 2 and key == "animations":
            part = rng.choice(["samplers", "channels"])
            item = rng.choice(mangled[key][i][part])
            name = rng.choice(list(item))
        else:
            item = mangled[key][i]
        choice = rng.choice(["x", -1, 0, 10 ** 9, float("nan"), None])
        if choice is None:
            del item[name]
        else:
            item[name] = choice
        text = json.dumps(mangled).encode()
        text += b" " * (-len(text) % 4)
        path = tmp_path / f"mangled{k}.glb"
        path.write_bytes(b"glTF" + struct.pack("<II", 2, 28 + len(text) + len(binary)) +
                         struct.pack("<I4s", len(text), b"JSON") + text +
                         struct.pack("<I4s", len(binary), b"BIN\0") + binary)
        try:
            names = takes(path)
            read_clip(path, take=names[0] if names else None)
            outcomes.add("read")
        except ClipError as e:
            outcomes.add(e.code)
    assert {"read", "clip_parse_error"} <= outcomes


def _clip(names, parents=None):
    k = len(names)
    parents = np.arange(-1, k - 1) if parents is None else np.asarray(parents)
    return Clip(list(names), parents, 30.0, np.zeros((1, k, 3)), np.tile(np.eye(3), (1, k, 1, 1)), np.zeros((k, 3)),
                np.tile(np.eye(3), (k, 1, 1)), np.array([0.0, 1.0, 0.0]))


#: Per convention, clip names in the order of the rig joints below.
CONVENTIONS = {
    "mixamo": ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine2", "mixamorig:Neck", "mixamorig:Head",
               "mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot", "mixamorig:LeftToeBase",
               "mixamorig:LeftArm", "mixamorig:LeftForeArm", "mixamorig:LeftHand"],
    "vrm": ["hips", "spine", "upperChest", "neck", "head", "leftUpperLeg", "leftLowerLeg", "leftFoot", "leftToes",
            "leftUpperArm", "leftLowerArm", "leftHand"],
    "cmu": ["Hips", "lowerback", "Chest2", "Neck", "Head", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe",
            "LeftShoulder", "LeftElbow", "LeftWrist"],
    "3dsmax": ["Hips", "Spine", "Spine1", "Neck", "Head", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
               "LeftArm", "LeftForeArm", "LeftHand"],
    "poser": ["Hip", "Abdomen", "Chest", "Neck", "Head", "lThigh", "lShin", "lFoot", "lToe", "lShldr", "lForeArm",
              "lHand"],
    "blender": ["pelvis", "spine", "chest", "neck", "head", "thigh.L", "shin.L", "foot.L", "toe.L", "upper_arm.L",
                "forearm.L", "hand.L"],
    "daz": ["hip", "abdomenLower", "chestUpper", "neckLower", "head", "lThighBend", "lShin", "lFoot", "lToe",
            "lShldrBend", "lForearmBend", "lHand"],
    "3dsmax biped": ["Bip01 Pelvis", "Bip01 Spine", "Bip01 Spine2", "Bip01 Neck", "Bip01 Head", "Bip01 L Thigh",
                     "Bip01 L Calf", "Bip01 L Foot", "Bip01 L Toe0", "Bip01 L UpperArm", "Bip01 L Forearm",
                     "Bip01 L Hand"],
    "unreal": ["pelvis", "spine_01", "spine_03", "neck_01", "head", "thigh_l", "calf_l", "foot_l", "ball_l",
               "upperarm_l", "lowerarm_l", "hand_l"],
}
RIG = ["pelvis", "spine", "chest", "neck", "head", "left_hip", "left_knee", "left_ankle", "left_toe",
       "left_shoulder", "left_elbow", "left_wrist"]


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_each_naming_convention_maps_onto_the_rig_joints(convention):
    names = CONVENTIONS[convention]
    assert joint_map(_clip(names)) == dict(zip(RIG, names))


def test_a_spine_chain_named_only_spine_is_read_from_what_hangs_from_it():
    """Rigify's deform bones: DEF-spine (the hips, the thighs hang from it) to DEF-spine.006
    (the head); the clavicles hang from DEF-spine.003, the chest; the neck follows it."""
    names = [f"DEF-spine{'' if k == 0 else f'.{k:03d}'}" for k in range(7)] + [
        "DEF-thigh.L", "DEF-shin.L", "DEF-foot.L", "DEF-toe.L", "DEF-shoulder.L", "DEF-upper_arm.L",
        "DEF-forearm.L", "DEF-hand.L"]
    parents = [-1, 0, 1, 2, 3, 4, 5, 0, 7, 8, 9, 3, 11, 12, 13]
    found = joint_map(_clip(names, parents))
    assert {j: found[j] for j in ("pelvis", "spine", "chest", "neck", "head")} == {
        "pelvis": "DEF-spine", "spine": "DEF-spine.001", "chest": "DEF-spine.003", "neck": "DEF-spine.004",
        "head": "DEF-spine.006"}
    assert found["left_hip"] == "DEF-thigh.L" and found["left_shoulder"] == "DEF-upper_arm.L"


def test_a_twin_that_only_rides_with_its_parent_gives_way_to_the_joint_that_turns(tmp_path):
    """RobotExpressive's thigh has two children of the shin's kind, a helper ``LegL`` that turns
    with it and the real knee ``LowerLegL``: the helper, listed first, kept every knee mapped to
    it straight (knee correlation -0.65 on its run). The joint that turns is the knee."""
    skeleton = {}
    for name, value in SKELETON.items():
        if name == "LeftLeg":
            skeleton["LeftLowerLeg"] = ("LeftUpLeg", (0.0, -0.2, 0.0))       # the twin, first
        skeleton[name] = value
    frames = [{"LeftUpLeg": (-20.0 * f, 0.0, 0.0), "LeftLeg": (30.0 * f, 0.0, 0.0)} for f in range(4)]
    clip = read_clip(write_bvh(tmp_path / "twin.bvh", frames, skeleton=skeleton))
    assert joint_map(clip)["left_knee"] == "LeftLeg"
    still = read_clip(write_bvh(tmp_path / "still.bvh", [{}] * 2, skeleton=skeleton))
    assert joint_map(still)["left_knee"] == "LeftLowerLeg"          # no motion to tell: the first


def test_the_cmu_asf_skeletons_glued_sides_and_hip_joints_map():
    """CMU's ASF names, as amc2bvh keeps them: the side glued to the bone (``lfemur``), the
    thighs hanging from unnamed ``lhipjoint``/``rhipjoint`` under the ``root``."""
    names = ["root", "lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes", "rhipjoint", "rfemur", "rtibia", "rfoot",
             "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head", "lclavicle", "lhumerus",
             "lradius", "lwrist", "lhand", "rclavicle", "rhumerus", "rradius", "rwrist"]
    parents = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 0, 10, 11, 12, 13, 14, 12, 16, 17, 18, 19, 12, 21, 22, 23]
    found = joint_map(_clip(names, parents))
    assert {j: found[j] for j in ("pelvis", "left_hip", "left_knee", "left_ankle", "left_toe", "right_hip",
                                  "left_shoulder", "left_elbow", "left_wrist", "right_elbow", "neck", "head")} == {
        "pelvis": "root", "left_hip": "lfemur", "left_knee": "ltibia", "left_ankle": "lfoot", "left_toe": "ltoes",
        "right_hip": "rfemur", "left_shoulder": "lhumerus", "left_elbow": "lradius", "left_wrist": "lwrist",
        "right_elbow": "rradius", "neck": "lowerneck", "head": "head"}
    assert found["spine"] == "lowerback" and found["chest"] == "thorax"


def test_the_joint_the_thighs_hang_from_is_the_pelvis_only_if_nothing_else_has_it():
    kenney = joint_map(_clip(["root", "leg-left", "leg-right", "torso", "head"], [-1, 0, 0, 0, 3]))
    assert kenney["pelvis"] == "root"
    spine = joint_map(_clip(["Spine", "LeftUpLeg", "RightUpLeg", "Spine1", "Neck", "Head"], [-1, 0, 0, 0, 3, 4]))
    assert "pelvis" not in spine and spine["spine"] == "Spine"        # one clip joint, one rig joint


def test_clavicles_and_whole_legs_are_read_from_what_else_the_side_has():
    mixamo = joint_map(_clip(["Hips", "LeftShoulder", "LeftArm", "LeftForeArm"]))
    assert mixamo["left_shoulder"] == "LeftArm"                 # its LeftShoulder is the clavicle
    cmu = joint_map(_clip(["Hips", "LeftShoulder", "LeftElbow", "LeftWrist"]))
    assert cmu["left_shoulder"] == "LeftShoulder"
    kenney = joint_map(_clip(["root", "leg-left", "leg-right", "torso", "arm-left", "head"], [-1, 0, 0, 0, 3, 3]))
    assert kenney == {"pelvis": "root", "chest": "torso", "head": "head", "left_hip": "leg-left", "left_shoulder": "arm-left",
                      "right_hip": "leg-right"}


def test_overrides_take_a_rig_joint_from_the_conventions_and_bad_ones_are_coded():
    clip = _clip(["root", "Hips", "LeftUpLeg"])
    assert joint_map(clip, {"root": "pelvis"}) == {"pelvis": "root", "left_hip": "LeftUpLeg"}
    for bad in ({"nothing": "pelvis"}, {"root": "tail"}):
        with pytest.raises(ClipError) as e:
            joint_map(clip, bad)
        assert e.value.code == "clip_bad_map"


def test_gltf_animations_read_by_name_at_the_asked_rate():
    path = shared_character_path("Kenney_female_a.glb")
    names = takes(path)
    assert len(names) == 32 and names[:3] == ["static", "idle", "walk"]
    walk = read_clip(path, take="walk", fps=24)
    assert walk.take == "walk" and walk.fps == 24 and walk.frames > 2
    leg = walk.names.index("leg-left")
    assert np.ptp(np.degrees(Rotation.from_matrix(walk.rotations[:, leg]).magnitude())) > 10   # the leg swings
    assert np.allclose(walk.rotations @ np.swapaxes(walk.rotations, -1, -2), np.eye(3), atol=1e-6)
    with pytest.raises(ClipError) as e:
        read_clip(path, take="moonwalk")
    assert e.value.code == "clip_unknown_take" and "walk" in e.value.message


def write_gltf(path):
    """A two-node glTF (``Hips`` -> ``LeftUpLeg``) whose animation ``move`` has a CUBICSPLINE
    translation of the hips over 1 s and a STEP rotation of the leg (90 degrees about x at 0.5 s)."""
    import base64
    import json

    arrays = [np.array([0.0, 1.0]),                                                   # translation keys
              np.array([[0, 0, 0], [0, 0, 0], [2, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]]),  # in, value, out per key
              np.array([0.0, 0.5]),                                                   # rotation keys
              np.array([[0, 0, 0, 1], [np.sin(np.pi / 4), 0, 0, np.cos(np.pi / 4)]])]
    blob, views, accessors = b"", [], []
    for a in arrays:
        data = np.ascontiguousarray(a, dtype="<f4").tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5126, "count": len(a),
                          "type": {1: "SCALAR", 3: "VEC3", 4: "VEC4"}[a.shape[1] if a.ndim > 1 else 1]})
        blob += data
    accessors[0].update(min=[0.0], max=[1.0])
    accessors[2].update(min=[0.0], max=[0.5])
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"name": "Hips", "translation": [0, 1, 0], "children": [1]},
                      {"name": "LeftUpLeg", "translation": [0.1, 0, 0]}],
            "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                         + base64.b64encode(blob).decode()}],
            "bufferViews": views, "accessors": accessors,
            "animations": [{"name": "move", "samplers": [
                {"input": 0, "output": 1, "interpolation": "CUBICSPLINE"},
                {"input": 2, "output": 3, "interpolation": "STEP"}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}},
                             {"sampler": 1, "target": {"node": 1, "path": "rotation"}}]}]}
    path.write_text(json.dumps(gltf))
    return path


def test_a_gltf_clips_rest_pose_is_its_skins_bind_pose_not_the_frame_its_nodes_hold(tmp_path):
    """Blender writes an animation's current frame into the nodes: rotations relative to that
    frame played the Knight's own walk off its T-pose. The rest is the skin's bind pose, where the
    character loads (``Mesh.load``'s placed bind matrices), also for a frame turned at the root."""
    import pygltflib
    from engine.core.geometry.mesh import Mesh

    source = shared_character_path("Knight.glb")
    gltf = pygltflib.GLTF2().load(str(source))
    joints = gltf.skins[0].joints
    parent = {c: i for i, n in enumerate(gltf.nodes) for c in n.children or []}
    root = next(j for j in joints if parent.get(j) not in joints)
    gltf.nodes[root].rotation = Rotation.from_euler("y", 40, degrees=True).as_quat().tolist()
    posed = tmp_path / "posed.glb"
    gltf.save_binary(str(posed))
    for path in (source, posed):
        clip, skin = read_clip(path), Mesh.load(path).skin
        at = [clip.names.index(name) for name in skin.joint_names]
        np.testing.assert_allclose(clip.rest_positions[at], skin.joints, atol=1e-4 * np.ptp(skin.joints))


def test_gltf_cubic_spline_and_step_channels_sample_as_the_spec_says(tmp_path):
    clip = read_clip(write_gltf(tmp_path / "two.gltf"), fps=4)
    assert clip.take == "move" and clip.frames == 5 and clip.names == ["Hips", "LeftUpLeg"]
    u = clip.times
    hermite = 3 * u ** 2 - 2 * u ** 3 + 2 * (u ** 3 - 2 * u ** 2 + u)      # value 0 -> 1, out-tangent 2
    assert np.allclose(clip.positions[:, 0, 0], hermite, atol=1e-6)
    assert np.allclose(clip.positions[:, 1], clip.positions[:, 0] + (0.1, 0, 0), atol=1e-6)
    turned = np.degrees(Rotation.from_matrix(clip.rotations[:, 1]).magnitude())
    assert np.allclose(turned, [0, 0, 90, 90, 90], atol=1e-4)                 # STEP holds each key
    assert np.allclose(clip.rest_positions, [(0, 1, 0), (0.1, 1, 0)]) and np.allclose(clip.rest_rotations, np.eye(3))


@pytest.mark.parametrize("name, code", [("clip.fbx", "clip_format_unsupported"), ("missing.glb", "clip_file_not_found")])
def test_listing_the_takes_of_a_file_it_cannot_read_is_coded_as_reading_it_is(tmp_path, name, code):
    (tmp_path / "clip.fbx").write_bytes(b"Kaydara FBX Binary  \x00")
    with pytest.raises(ClipError) as e:
        takes(tmp_path / name)
    assert e.value.code == code


def test_helper_joints_resting_on_the_midline_do_not_stand_for_the_hips():
    """MakeHuman's MHX skeleton: ``__UpLeg_L`` and ``__UpLeg_R`` both rest on the midline below
    the root, the real thighs ``UpLeg_L`` and ``UpLeg_R`` hang from them; with no width between
    them a pair gives no left and right (the hips' axis was zero, and the retarget NaN)."""
    names = ["Root", "__UpLeg_L", "UpLeg_L", "LoLeg_L", "__UpLeg_R", "UpLeg_R", "LoLeg_R"]
    rest = np.array([[0, 1, 0], [0, 0.95, 0], [0.1, 0.95, 0], [0.1, 0.5, 0], [0, 0.95, 0], [-0.1, 0.95, 0], [-0.1, 0.5, 0]],
                    dtype=float)
    clip = replace(_clip(names, [-1, 0, 1, 2, 0, 4, 5]), rest_positions=rest)
    found = joint_map(clip)
    assert found["left_hip"] == "UpLeg_L" and found["right_hip"] == "UpLeg_R"
    assert found["left_knee"] == "LoLeg_L"
    together = replace(clip, rest_positions=np.zeros_like(rest))     # nothing apart: kept as named
    assert joint_map(together)["left_hip"] == "__UpLeg_L"
