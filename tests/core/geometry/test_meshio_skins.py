"""Real character files load as glTF viewers show them: skins, poses, parts, VRM, FBX, cleaning."""

import shutil

import numpy as np
import pytest

from engine.core.geometry.mesh import Mesh
from engine.errors import ArgumentError, MeshError
from tests.helpers import needs_fbx, shared_character_path

#: Heights a glTF viewer shows (the characters' README), in the files' units, y up.
VIEWER_HEIGHTS = {"Mannequin.glb": 1.77, "Michelle.glb": 0.166, "Ely.glb": 1.60, "RobotExpressive.glb": 4.46,
                  "Kenney_female_a.glb": 0.78, "Adventurer.glb": 1.77, "Saxon.glb": 1.82, "Knight.glb": 559.0}
#: Characters whose node pose is their bind pose.
T_POSED = ("Mannequin.glb", "Adventurer.glb", "Ely.glb", "Michelle.glb", "Kenney_female_a.glb")


def height(mesh):
    return float(np.ptp(mesh.vertices[:, 1]))


@pytest.mark.parametrize("pose", ["bind", "node"])
@pytest.mark.parametrize("name", sorted(VIEWER_HEIGHTS))
def test_characters_stand_as_tall_as_a_gltf_viewer_shows_them(name, pose):
    mesh = Mesh.load(shared_character_path(name), pose=pose)
    assert height(mesh) == pytest.approx(VIEWER_HEIGHTS[name], rel=0.02)
    assert mesh.skin is not None and mesh.report.skin_joints == len(mesh.skin.joint_names)


@pytest.mark.parametrize("name", T_POSED)
def test_bind_pose_is_the_node_pose_when_the_file_is_posed_at_bind(name):
    path = shared_character_path(name)
    bind, node = Mesh.load(path, pose="bind"), Mesh.load(path, pose="node")
    assert np.array_equal(bind.faces, node.faces)
    np.testing.assert_allclose(bind.vertices, node.vertices, atol=1e-5 * height(node))
    np.testing.assert_allclose(bind.skin.joints, node.skin.node[:, :3, 3], atol=1e-5 * height(node))


def test_knight_bind_pose_is_its_t_pose_and_differs_from_its_node_pose():
    path = shared_character_path("Knight.glb")
    bind, node = Mesh.load(path), Mesh.load(path, pose="node")
    width = [float(np.ptp(m.vertices[:, 0])) for m in (bind, node)]
    assert width[0] > 2.5 * width[1]  # arms out at bind, down in the node pose
    assert np.abs(bind.vertices - node.vertices).max() > 0.2 * height(node)


def test_mixamo_export_under_a_scaled_armature_stands_upright_in_metres():
    mesh = Mesh.load(shared_character_path("Mannequin.glb"))
    extents = np.ptp(mesh.vertices, axis=0)
    assert extents[1] == pytest.approx(1.77, rel=0.02) and extents[2] < 0.4  # y up, not lying along +z
    head, foot = (mesh.skin.joint_names[j] for j in mesh.skin.dominant()[[np.argmax(mesh.vertices[:, 1]),
                                                                          np.argmin(mesh.vertices[:, 1])]])
    assert "Head" in head and ("Foot" in foot or "Toe" in foot)


@pytest.mark.parametrize("pose", ["bind", "node"])
def test_robot_hands_stay_on_its_arms(pose):
    mesh = Mesh.load(shared_character_path("RobotExpressive.glb"), pose=pose)
    for side in "LR":
        hand, arm = (mesh.vertices[mesh.parts[f"{part}{side}{k}"]] for part, k in (("Hand", "_1"), ("Arm", "")))
        gap = np.linalg.norm(hand[:, None] - arm[None], axis=2).min()
        assert gap < 0.05 * height(mesh), f"{side} hand {gap:.2f} from its arm"


@pytest.mark.parametrize("name", ["Saxon.glb", "Kenney_female_a.glb", "Mannequin.glb"])
def test_skin_weights_sum_to_one_on_every_skinned_vertex_after_welding(name):
    mesh = Mesh.load(shared_character_path(name))
    assert mesh.report.vertices_welded > 0
    W = mesh.skin.weights
    assert W.shape == (mesh.n_vertices, len(mesh.skin.joint_names)) and W.data.min() >= 0
    sums = np.asarray(W.sum(axis=1)).ravel()
    skinned = sums > 0
    np.testing.assert_allclose(sums[skinned], 1.0, atol=1e-6)
    unskinned = [p for p in ("Helmet", "Spear", "Shield") if p in mesh.parts]
    assert all(not skinned[mesh.parts[p]].any() for p in unskinned)
    assert skinned.sum() == mesh.n_vertices - sum(len(mesh.parts[p]) for p in unskinned)


def test_a_helper_root_joint_whose_inverse_bind_skips_the_armatures_scale_does_not_place_the_skin():
    """Sketchfab wraps a Mixamo armature (scaled 0.01, inverse bind matrices carrying the 100)
    in a ``_rootJoint`` whose inverse bind matrix is the identity: placed by it, the bind pose
    came out 100x small. The skin is placed by the joints that scale alike."""
    from engine.core.geometry.skin import root_placement

    armature = np.diag([0.01, 0.01, 0.01, 1.0])
    bones = np.stack([np.eye(4)] * 3)
    bones[:, :3, 3] = [[0, 0, 0], [0, 90, 0], [0, 140, 0]]          # hips, spine, head: centimetres
    joints = np.concatenate([[armature], armature @ bones])
    inverse_binds = np.concatenate([[np.eye(4)], np.linalg.inv(armature @ bones)])
    node, bind, _ = root_placement(joints, inverse_binds, [-1, 0, 1, 2])
    np.testing.assert_allclose(bind[0], np.eye(4), atol=1e-12)       # metres, as the bones place it
    np.testing.assert_allclose(bind[1:], node[1:], atol=1e-12)       # posed at bind: both poses agree


def test_a_node_pose_that_is_an_animation_frame_leaves_the_bind_pose_upright(tmp_path):
    """Blender writes the current frame into the bones: a root joint turned, leaned and dropped by
    an animation placed the bind pose with it (Mixamo characters 5-24 degrees off upright, below
    the floor). The bind pose then goes where the skinned node puts it."""
    import pygltflib
    from scipy.spatial.transform import Rotation

    source = shared_character_path("Saxon.glb")
    gltf = pygltflib.GLTF2().load(str(source))
    joints = gltf.skins[0].joints
    parent = {c: i for i, n in enumerate(gltf.nodes) for c in n.children or []}
    root = next(j for j in joints if parent.get(j) not in joints)
    node = gltf.nodes[root]
    turn = Rotation.from_euler("xy", [20, 50], degrees=True)
    node.rotation = (turn * Rotation.from_quat(node.rotation or [0, 0, 0, 1])).as_quat().tolist()
    node.translation = (np.asarray(node.translation or [0, 0, 0]) - [0, 0.3, 0]).tolist()
    posed = tmp_path / "posed.glb"
    gltf.save_binary(str(posed))
    upright, frame = Mesh.load(source), Mesh.load(posed)
    np.testing.assert_allclose(frame.vertices, upright.vertices, atol=1e-5 * height(upright))
    assert not np.allclose(Mesh.load(posed, pose="node").vertices, upright.vertices, atol=0.01 * height(upright))


def test_a_node_pose_lying_in_a_frame_of_a_crawl_leaves_the_bind_pose_standing(tmp_path):
    """A Mixamo zombie exported from Blender in a frame of its crawl: the root lies 90 degrees
    off its armature and every joint is turned. Neither the skinned node (the armature's 0.01)
    nor the file's positions lean within 45 degrees of that root, and the T-pose stood on its
    back; the file's positions, of the root's scale, stand it up and now place it."""
    import pygltflib
    from scipy.spatial.transform import Rotation

    source = shared_character_path("Mannequin.glb")
    gltf = pygltflib.GLTF2().load(str(source))
    joints = gltf.skins[0].joints
    parent = {c: i for i, n in enumerate(gltf.nodes) for c in n.children or []}
    root = next(j for j in joints if parent.get(j) not in joints)
    for j in joints:
        node = gltf.nodes[j]
        turn = Rotation.from_euler("x", 90, degrees=True) if j == root else Rotation.identity()
        node.rotation = (turn * Rotation.from_quat(node.rotation or [0, 0, 0, 1])
                         * Rotation.from_euler("z", 0 if j == root else 12, degrees=True)).as_quat().tolist()
    lying = tmp_path / "crawl.glb"
    gltf.save_binary(str(lying))
    upright = Mesh.load(source)
    np.testing.assert_allclose(Mesh.load(lying).vertices, upright.vertices, atol=1e-5 * height(upright))
    node = np.ptp(Mesh.load(lying, pose="node").vertices, axis=0)
    assert node[1] < 0.5 * node[2]                                  # the node pose does lie: viewers show it so


def test_a_skinned_node_of_another_scale_or_axis_does_not_place_the_bind_pose():
    """Only a placement of the root's scale, standing the mesh up within LEAN_DEG of it, places
    the bind pose of an animated node pose: the skinned node's, else the file's own positions
    (a Rigify export's mesh node lies 90 degrees from its armature, a Mixamo one under Blender's
    armature is 100x small); with neither near, the animated root places it."""
    from scipy.spatial.transform import Rotation
    from engine.core.geometry.skin import root_placement

    def skeleton(unit):
        bones = np.stack([np.eye(4)] * 3)
        bones[:, :3, 3] = unit * np.array([[0, 1, 0], [0, 1.5, 0], [0, 1.7, 0]])
        animated = np.diag([unit, unit, unit, 1.0])
        animated[:3, :3] = unit * Rotation.from_euler("x", 15, degrees=True).as_matrix()
        bend = np.eye(4)
        bend[:3, :3] = Rotation.from_euler("z", 30, degrees=True).as_matrix()
        joints = animated @ np.linalg.inv(np.diag([unit, unit, unit, 1.0])) @ bones
        joints[1] = joints[1] @ bend                                   # the spine bends, the head with it
        joints[2] = joints[1] @ np.linalg.inv(bones[1]) @ bones[2]
        return bones, np.linalg.inv(np.diag([unit, unit, unit, 1.0])) @ bones, joints, animated

    lying, small = np.eye(4), np.diag([0.01, 0.01, 0.01, 1.0])
    lying[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    bones, raw, joints, animated = skeleton(1.0)
    inverse_binds = np.linalg.inv(raw)
    for node_place, placed_by in ((np.eye(4), np.eye(4)), (lying, np.eye(4)), (small, np.eye(4))):
        _, bind, _ = root_placement(joints, inverse_binds, [-1, 0, 1], node_place)
        np.testing.assert_allclose(bind[0], placed_by, atol=1e-12)
    bones, raw, joints, animated = skeleton(100.0)                 # a skeleton in centimetres
    lying_cm = lying.copy()
    lying_cm[:3, :3] *= 100.0
    _, bind, _ = root_placement(joints, np.linalg.inv(raw), [-1, 0, 1], lying_cm)
    np.testing.assert_allclose(bind[0], animated, atol=1e-9)
    _, bind, _ = root_placement(bones, np.linalg.inv(bones), [-1, 0, 1], lying)     # a node pose at bind
    np.testing.assert_allclose(bind[0], np.eye(4), atol=1e-12)


def test_two_skins_over_one_skeleton_merge_into_one_skin():
    mesh = Mesh.load(shared_character_path("Kenney_female_a.glb"))
    assert sorted(mesh.parts) == ["body-mesh", "head-mesh"]
    assert len(mesh.skin.joint_names) == 7 and len(set(mesh.skin.joint_names)) == 7
    assert (mesh.skin.parents >= -1).all() and (mesh.skin.parents == -1).sum() >= 1
    dominant = mesh.skin.dominant()
    assert {mesh.skin.joint_names[j] for j in dominant[mesh.parts["head-mesh"]]} == {"head"}


def test_parts_cover_every_vertex_of_a_file_of_primitives():
    mesh = Mesh.load(shared_character_path("Adventurer.glb"))
    assert len(mesh.parts) == 9 and "Wolf3D_Body" in mesh.parts
    covered = np.zeros(mesh.n_vertices, dtype=bool)
    for ids in mesh.parts.values():
        covered[ids] = True
    assert covered.all()


def test_load_report_counts_shells_and_non_manifold_edges_as_the_readme_does():
    report = Mesh.load(shared_character_path("Michelle.glb")).report.to_dict()
    assert (report["components"], report["boundary_edges"], report["non_manifold_edges"]) == (16, 380, 20)
    assert report["skin_joints"] == 52 and report["unreferenced_vertices"] == 0


def _with_extension(tmp_path, extension, humanoid):
    import pygltflib

    gltf = pygltflib.GLTF2().load(shared_character_path("Kenney_female_a.glb"))
    hips = next(i for i, n in enumerate(gltf.nodes) if n.name == "torso")
    gltf.extensions = {extension: {"humanoid": humanoid(hips)}}
    path = tmp_path / "kenney.vrm"
    gltf.save_binary(str(path))
    return path


@pytest.mark.parametrize("extension, humanoid", [
    ("VRMC_vrm", lambda hips: {"humanBones": {"hips": {"node": hips}}}),
    ("VRM", lambda hips: {"humanBones": [{"bone": "hips", "node": hips}]}),
])
def test_vrm_reads_as_gltf_with_its_humanoid_map(tmp_path, extension, humanoid):
    mesh = Mesh.load(_with_extension(tmp_path, extension, humanoid))
    assert mesh.skin.humanoid == {"hips": "torso"}
    assert height(mesh) == pytest.approx(0.78, rel=0.02)


def test_a_files_unreferenced_vertices_are_dropped_and_its_parts_and_uvs_follow(tmp_path):
    path = tmp_path / "two.obj"  # the second object's one triangle is degenerate (collinear)
    path.write_text("o first\nusemtl skin\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n"
                    "f 1/1 2/2 3/3\nf 2/2 4/1 3/3\no second\nusemtl cloth\nv 5 0 0\nv 6 0 0\nv 7 0 0\n"
                    "f 5/1 6/2 7/3\n")
    mesh = Mesh.load(path)
    assert mesh.n_vertices == 4 and mesh.vertices.max() == 1.0
    report = mesh.report.to_dict()
    assert (report["degenerate_faces_dropped"], report["unreferenced_vertices"]) == (1, 3)
    assert mesh.report.unreferenced_vertices_dropped == 3
    assert mesh.uv.shape == (2, 3, 2) and mesh.faces.max() == 3
    assert len(mesh.parts) == 1 and sorted(next(iter(mesh.parts.values()))) == [0, 1, 2, 3]


def test_an_isolated_vertex_of_a_file_is_dropped_but_an_arrays_is_kept(tmp_path):
    V, F = [[0, 0, 0], [9, 9, 9], [1, 0, 0], [0, 1, 0]], [[0, 2, 3]]
    (tmp_path / "t.off").write_text("OFF\n4 1 0\n" + "".join(f"{x} {y} {z}\n" for x, y, z in V) + "3 0 2 3\n")
    mesh = Mesh.load(tmp_path / "t.off")
    assert mesh.n_vertices == 3 and mesh.report.unreferenced_vertices == [1]
    assert mesh.faces.tolist() == [[0, 1, 2]]
    kept = Mesh(V, F)  # an upload keeps it (the deformer pins it)
    assert kept.n_vertices == 4 and kept.report.unreferenced_vertices == [1]
    assert kept.report.unreferenced_vertices_dropped == 0


@needs_fbx
def test_fbx_loads_its_two_skinned_meshes_in_centimetres():
    bind, node = Mesh.load(shared_character_path("Ybot.fbx")), Mesh.load(shared_character_path("Ybot.fbx"), pose="node")
    assert sorted(bind.parts) == ["Alpha_Joints", "Alpha_Surface"] and bind.n_vertices == 27850
    assert height(bind) == pytest.approx(180.5, rel=0.02)  # centimetres, y up, as the file declares
    np.testing.assert_allclose(bind.vertices, node.vertices, atol=1e-3)  # a T-pose file
    skin = bind.skin
    assert all(name.startswith("mixamorig:") for name in skin.joint_names) and "mixamorig:Hips" in skin.joint_names
    np.testing.assert_allclose(np.asarray(skin.weights.sum(axis=1)).ravel(), 1.0, atol=1e-6)
    assert skin.joints[skin.index("mixamorig:Hips"), 1] == pytest.approx(99.8, abs=0.5)
    assert bind.uv.shape == (len(bind.faces), 3, 2) and 0 <= bind.uv.min() and bind.uv.max() <= 1
    V, F = bind.vertices, bind.faces
    winding = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert (np.einsum("ij,ij->i", winding, bind.corner_normals.mean(axis=1)) > 0).mean() > 0.99


def test_an_unknown_pose_is_a_coded_argument_error():
    with pytest.raises(ArgumentError) as err:
        Mesh.load(shared_character_path("Saxon.glb"), pose="rest")
    assert err.value.code == "bad_argument"


def test_a_gltf_with_an_external_buffer_reads_like_its_glb(tmp_path):
    import pygltflib

    gltf = pygltflib.GLTF2().load(shared_character_path("Saxon.glb"))
    (tmp_path / "saxon.bin").write_bytes(gltf.binary_blob())
    gltf.convert_buffers(pygltflib.BufferFormat.DATAURI)
    gltf.save_json(str(tmp_path / "inline.gltf"))
    gltf.buffers[0].uri = "saxon.bin"
    gltf.save_json(str(tmp_path / "saxon.gltf"))
    glb = Mesh.load(shared_character_path("Saxon.glb"))
    for name in ("saxon.gltf", "inline.gltf"):
        np.testing.assert_array_equal(Mesh.load(tmp_path / name).vertices, glb.vertices)


def _with_json(source, target, change):
    """Copy the glb ``source`` to ``target`` with ``change(gltf dict)`` applied to its JSON."""
    import json
    import struct

    data = source.read_bytes()
    size = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20:20 + size])
    change(gltf)
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + size:]
    target.write_bytes(b"glTF" + struct.pack("<II", 2, 20 + len(text) + len(rest)) +
                       struct.pack("<I4s", len(text), b"JSON") + text + rest)
    return target


def test_morph_targets_take_their_default_weights_as_viewers_show_them(tmp_path):
    """A clip exported as morph targets (one a frame, default weights 0) reads as its first
    frame; with a default weight of 1 on a frame's target (the mesh's ``weights``, or the
    node's, which win) it reads as that frame."""
    from engine.core.export import export
    from engine.core.geometry.shapes import tube

    mesh = tube()
    lift = np.outer(mesh.vertices[:, 2].clip(0), (0.0, 0.1, 0.0))      # the top half rises, frame by frame
    frames = np.stack([mesh.vertices + k * lift for k in range(3)])
    clip = tmp_path / "clip.glb"
    export(clip, mesh.faces, frames, 24.0)

    def top(path):
        return Mesh.load(path).vertices.max(axis=0)

    def weights(mesh_weights, node_weights=None):
        def change(gltf):
            for m in gltf["meshes"]:
                m["weights"] = mesh_weights
            for n in gltf["nodes"]:
                if "mesh" in n and node_weights is not None:
                    n["weights"] = node_weights
        return change

    np.testing.assert_allclose(top(clip), frames[0].max(axis=0), atol=1e-5)
    last = _with_json(clip, tmp_path / "last.glb", weights([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(top(last), frames[2].max(axis=0), atol=1e-5)
    middle = _with_json(clip, tmp_path / "middle.glb", weights([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]))
    np.testing.assert_allclose(top(middle), frames[1].max(axis=0), atol=1e-5)


def test_glb_export_keeps_the_loaded_extents(tmp_path):
    from engine.core.export import export

    mesh = Mesh.load(shared_character_path("Mannequin.glb"))
    out = export(tmp_path / "mannequin.glb", mesh.faces, mesh.vertices[None], fps=24, uv=mesh.uv, name="m")[0]
    again = Mesh.load(out)
    np.testing.assert_allclose(np.ptp(again.vertices, axis=0), np.ptp(mesh.vertices, axis=0), rtol=0.01)
    np.testing.assert_allclose(again.vertices.min(axis=0), mesh.vertices.min(axis=0), atol=0.01 * height(mesh))


def test_copying_a_glb_to_vrm_keeps_the_mesh(tmp_path):
    shutil.copy(shared_character_path("Saxon.glb"), tmp_path / "saxon.vrm")
    assert Mesh.load(tmp_path / "saxon.vrm").n_vertices == Mesh.load(shared_character_path("Saxon.glb")).n_vertices


def test_interleaved_and_sparse_accessors_read_as_the_spec_defines(tmp_path):
    import base64
    import json

    interleaved = np.array([[0, 0, 0, 0, 0, 1], [1, 0, 0, 0, 0, 1], [0, 1, 0, 0, 0, 1]], dtype="<f4")
    moved_ids, moved = np.array([2], dtype="<u2"), np.array([[0, 2, 0]], dtype="<f4")
    data = interleaved.tobytes() + moved_ids.tobytes() + b"\0\0" + moved.tobytes()
    gltf = {"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "translation": [10, 0, 0]}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}}]}],
            "buffers": [{"byteLength": len(data),
                         "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode()}],
            "bufferViews": [{"buffer": 0, "byteLength": 72, "byteStride": 24}, {"buffer": 0, "byteOffset": 72,
                                                                              "byteLength": 16}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                           "sparse": {"count": 1, "indices": {"bufferView": 1, "componentType": 5123},
                                      "values": {"bufferView": 1, "byteOffset": 4}}},
                          {"bufferView": 0, "byteOffset": 12, "componentType": 5126, "count": 3, "type": "VEC3"}]}
    (tmp_path / "t.gltf").write_text(json.dumps(gltf))
    mesh = Mesh.load(tmp_path / "t.gltf")
    np.testing.assert_array_equal(mesh.vertices, [[10, 0, 0], [11, 0, 0], [10, 2, 0]])  # unskinned: node moves it
    np.testing.assert_array_equal(mesh.corner_normals, np.tile([0.0, 0.0, 1.0], (1, 3, 1)))
    assert mesh.skin is None and list(mesh.parts) == ["node0"]


def test_without_pyufbx_an_fbx_is_unsupported_with_a_way_to_convert_it(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ufbx", None)  # import ufbx now raises ImportError
    with pytest.raises(MeshError) as err:
        Mesh.load(shared_character_path("Ybot.fbx"))
    assert err.value.code == "mesh_format_unsupported" and "Export > glTF" in err.value.message


def meshopt_gltf(path, V, F, joints, corrupt=False):
    """A ``.gltf`` of one primitive whose positions, joints and uint16 triangles are meshopt-
    compressed buffer views (``EXT_meshopt_compression``, as gltf-transform writes them: the
    compressed bytes in one buffer, a fallback buffer without data)."""
    import base64
    import json

    import meshoptimizer

    streams = [(meshoptimizer.encode_vertex_buffer(V.astype("<f4"), len(V), 12), len(V), 12, "ATTRIBUTES"),
               (meshoptimizer.encode_vertex_buffer(joints.astype("<u1"), len(V), 4), len(V), 4, "ATTRIBUTES"),
               (meshoptimizer.encode_index_buffer(F.ravel().astype("<u4"), F.size, len(V)), F.size, 2, "TRIANGLES")]
    data, views = b"", []
    for blob, count, stride, mode in streams:
        if corrupt:
            blob = blob[:len(blob) // 2]
        views.append({"buffer": 1, "byteOffset": 0, "byteLength": count * stride, "extensions": {
            "EXT_meshopt_compression": {"buffer": 0, "byteOffset": len(data), "byteLength": len(blob),
                                        "byteStride": stride, "count": count, "mode": mode}}})
        if mode == "ATTRIBUTES":
            views[-1]["byteStride"] = stride
        data += blob + b"\0" * (-len(blob) % 4)
    gltf = {"asset": {"version": "2.0"}, "extensionsUsed": ["EXT_meshopt_compression"],
            "extensionsRequired": ["EXT_meshopt_compression"], "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1},
                                                                "indices": 2}]}],
            "buffers": [{"byteLength": len(data), "uri": "data:application/octet-stream;base64,"
                         + base64.b64encode(data).decode()},
                        {"byteLength": sum(v["byteLength"] for v in views),
                         "extensions": {"EXT_meshopt_compression": {"fallback": True}}}],
            "bufferViews": views,
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(V), "type": "VEC3"},
                          {"bufferView": 1, "componentType": 5121, "count": len(V), "type": "VEC4"},
                          {"bufferView": 2, "componentType": 5123, "count": F.size, "type": "SCALAR"}]}
    path.write_text(json.dumps(gltf))


def test_a_meshopt_compressed_gltf_reads_as_it_was_made(tmp_path):
    """gltf-transform's ``optimize`` compresses with meshopt by default: the buffer views decode
    to the exact positions and triangles (16-bit indices written back at their width); data
cut short is a parse error."""
    pytest.importorskip("meshoptimizer")
    from engine.core.geometry.shapes import tube

    limb = tube(0.1, 1.0, 12, 10)
    joints = np.zeros((limb.n_vertices, 4))
    meshopt_gltf(tmp_path / "limb.gltf", limb.vertices, limb.faces, joints)
    mesh = Mesh.load(tmp_path / "limb.gltf")
    np.testing.assert_allclose(mesh.vertices, limb.vertices.astype("<f4"), atol=1e-6)
    def turned(F):      # the index codec may start a triangle at another corner, same winding
        return np.take_along_axis(F, (F.argmin(axis=1)[:, None] + np.arange(3)) % 3, axis=1)

    np.testing.assert_array_equal(turned(mesh.faces), turned(limb.faces))
    meshopt_gltf(tmp_path / "cut.gltf", limb.vertices, limb.faces, joints, corrupt=True)
    with pytest.raises(MeshError) as err:
        Mesh.load(tmp_path / "cut.gltf")
    assert err.value.code == "mesh_parse_error" and "meshopt" in err.value.message


def test_a_glb_whose_json_chunk_is_not_padded_reads_as_viewers_read_it(tmp_path):
    """Some writers leave out the JSON chunk's padding to 4 bytes (an Open Source Avatars VRM:
    the binary chunk read one byte off gave singular inverse bind matrices): the binary chunk
    is found where its header is, padded or not."""
    import json
    import struct

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4")
    gltf = {"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "buffers": [{"byteLength": 36}],
            "bufferViews": [{"buffer": 0, "byteLength": 36}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}]}
    text = json.dumps(gltf).encode()
    for pad in range(4):
        body = text + b" " * pad
        for padded in (True, False):
            json_chunk = body + b" " * (-len(body) % 4 if padded else 0)
            chunks = struct.pack("<I4s", len(body), b"JSON") + json_chunk + struct.pack("<I4s", 36, b"BIN\0") + V.tobytes()
            (tmp_path / "t.glb").write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks)
            np.testing.assert_array_equal(Mesh.load(tmp_path / "t.glb").vertices, V)


def one_view_meshopt_gltf(path, view_length=36, **ext):
    """A ``.gltf`` of one triangle whose positions are a meshopt view of ``view_length`` bytes
    described by ``ext`` (over the defaults), its compressed bytes four zeros."""
    import json

    ext = {"buffer": 0, "byteLength": 4, "byteStride": 12, "count": 3, "mode": "ATTRIBUTES", **ext}
    gltf = {"asset": {"version": "2.0"}, "extensionsRequired": ["EXT_meshopt_compression"],
            "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
            "buffers": [{"byteLength": 4, "uri": "data:application/octet-stream;base64,AAAAAA=="}],
            "bufferViews": [{"buffer": 0, "byteLength": view_length, "byteStride": 12,
                             "extensions": {"EXT_meshopt_compression": ext}}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}]}
    path.write_text(json.dumps(gltf))


@pytest.mark.parametrize("ext", [{"byteStride": 4, "count": 9, "filter": "QUATERNION"},   # quaternions are 8 bytes
                                 {"mode": "TRIANGLES", "byteStride": 4, "count": 8, "view_length": 32},  # no triangles
                                 {"mode": "INDICES", "byteStride": 8, "count": 4, "view_length": 32},
                                 {"byteStride": 10, "count": 3, "view_length": 30},         # not a multiple of 4
                                 {"count": 4},                                             # 48 bytes for a 36-byte view
                                 {"filter": "SHINY"}])
def test_a_malformed_meshopt_view_is_a_parse_error_before_it_is_decoded(tmp_path, ext):
    """The decoders trust the stride, count and filter (a quaternion filter at stride 4 writes
    past its output): a view that breaks the extension's rules is refused first."""
    pytest.importorskip("meshoptimizer")
    one_view_meshopt_gltf(tmp_path / "bad.gltf", **ext)
    with pytest.raises(MeshError) as err:
        Mesh.load(tmp_path / "bad.gltf")
    assert err.value.code == "mesh_parse_error" and "malformed" in err.value.message


def test_without_meshoptimizer_a_meshopt_gltf_is_unsupported_with_what_to_install(tmp_path, monkeypatch):
    import sys

    one_view_meshopt_gltf(tmp_path / "d.gltf")
    monkeypatch.setitem(sys.modules, "meshoptimizer", None)   # import meshoptimizer now raises ImportError
    with pytest.raises(MeshError) as err:
        Mesh.load(tmp_path / "d.gltf")
    assert err.value.code == "mesh_format_unsupported" and "rigless[meshopt]" in err.value.message


def draco_glb(path, V, F, joints, weights, ids=None):
    """A glb of one skinned primitive compressed with Draco (``KHR_draco_mesh_compression``):
    positions, joints and weights as Draco attributes, two joints at the origin and ``(0,1,0)``."""
    import json
    import struct

    import DracoPy

    blob = DracoPy.encode(V, F, quantization_bits=16, generic_attributes={10: joints.astype(np.float32),
                                                                         11: weights.astype(np.float32)})
    position = next(a["unique_id"] for a in DracoPy.decode(blob).attributes if a["attribute_type"] == 0)
    ids = {"POSITION": position, "JOINTS_0": 10, "WEIGHTS_0": 11, **(ids or {})}
    ibm = np.stack([np.eye(4), np.eye(4)])
    ibm[1, 3, 1] = -1.0                                      # column-major: the second joint at y = 1
    data = blob + b"\0" * (-len(blob) % 4)
    ibm_at = len(data)
    data += ibm.astype("<f4").tobytes()
    n = len(V)
    gltf = {"asset": {"version": "2.0"}, "extensionsUsed": ["KHR_draco_mesh_compression"],
            "extensionsRequired": ["KHR_draco_mesh_compression"], "scenes": [{"nodes": [0, 1]}],
            "nodes": [{"mesh": 0, "skin": 0}, {"name": "root", "children": [2]}, {"name": "tip", "translation": [0, 1, 0]}],
            "skins": [{"joints": [1, 2], "inverseBindMatrices": 4}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}, "indices": 3,
                                        "extensions": {"KHR_draco_mesh_compression": {"bufferView": 0,
                                                                                      "attributes": ids}}}]}],
            "buffers": [{"byteLength": len(data)}],
            "bufferViews": [{"buffer": 0, "byteLength": len(blob)}, {"buffer": 0, "byteOffset": ibm_at, "byteLength": 128}],
            "accessors": [{"componentType": 5126, "count": n, "type": "VEC3", "min": V.min(0).tolist(), "max": V.max(0).tolist()},
                          {"componentType": 5121, "count": n, "type": "VEC4"},
                          {"componentType": 5126, "count": n, "type": "VEC4"},
                          {"componentType": 5125, "count": 3 * len(F), "type": "SCALAR"},
                          {"bufferView": 1, "componentType": 5126, "count": 2, "type": "MAT4"}]}
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(data), b"BIN\0") + data
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)


def test_a_draco_compressed_skinned_glb_reads_its_geometry_and_skin(tmp_path):
    """Draco is what web pipelines (gltf-transform, glTF-Pipeline) compress with: the primitive
    decodes to the mesh it was made of, within the quantisation, with its skin weights."""
    from engine.core.geometry.shapes import tube

    limb = tube(0.1, 1.0, 12, 10)
    V = limb.vertices[:, [0, 2, 1]] + [0.0, 0.5, 0.0]          # standing on y, 0 to 1
    upper = (V[:, 1] > 0.5).astype(float)
    joints = np.stack([np.zeros(len(V)), np.ones(len(V)), np.zeros(len(V)), np.zeros(len(V))], axis=1)
    weights = np.stack([1 - upper, upper, np.zeros(len(V)), np.zeros(len(V))], axis=1)
    draco_glb(tmp_path / "limb.glb", V, limb.faces, joints, weights)
    mesh = Mesh.load(tmp_path / "limb.glb")
    assert mesh.n_vertices == len(V) and len(mesh.faces) == len(limb.faces)
    offsets = np.abs(mesh.vertices[:, None] - V[None]).max(axis=2)
    assert offsets.min(axis=1).max() < 1e-4                  # every vertex where it was, 16-bit quantised
    assert mesh.skin.joint_names == ["root", "tip"]
    dominant = np.asarray(mesh.skin.weights.argmax(axis=1)).ravel()
    np.testing.assert_array_equal(dominant, upper[offsets.argmin(axis=1)].astype(int))
    draco_glb(tmp_path / "lost.glb", V, limb.faces, joints, weights, ids={"WEIGHTS_0": 99})   # no such attribute
    with pytest.raises(MeshError) as err:
        Mesh.load(tmp_path / "lost.glb")
    assert err.value.code == "mesh_parse_error" and "WEIGHTS_0" in err.value.message


@pytest.mark.parametrize("nodes", [[{"children": [0]}], [{"children": [1]}, {"children": [0]}, {}],
                                   [{"children": [2]}, {"children": [2]}, {}]])
def test_a_node_hierarchy_that_is_not_a_tree_is_a_parse_error_not_a_hang(tmp_path, nodes):
    import json

    (tmp_path / "n.gltf").write_text(json.dumps({"asset": {"version": "2.0"}, "nodes": nodes,
                                                 "scenes": [{"nodes": [len(nodes) - 1]}]}))
    with pytest.raises(MeshError) as err:
        Mesh.load(tmp_path / "n.gltf")
    assert err.value.code == "mesh_parse_error"


def test_corrupt_binary_files_are_coded_errors(tmp_path):
    rng = np.random.default_rng(0)
    for name in ("Ybot.fbx", "Saxon.glb"):
        data = np.frombuffer(shared_character_path(name).read_bytes(), dtype=np.uint8)
        for k in range(10):
            damaged = data.copy()
            damaged[rng.integers(27, len(data), 20)] = rng.integers(0, 256, 20)
            (tmp_path / name).write_bytes(damaged.tobytes())
            try:
                Mesh.load(tmp_path / name)
            except MeshError as err:  # anything else (a traceback, a hang) fails the test
                assert err.code.startswith("mesh_") and err.message


@pytest.mark.parametrize("damage, says", [(lambda data: data[:len(data) // 2], "cut short"),
                                           (lambda data: b"", "empty"),
                                           (lambda data: data[:8] + "\ufffd".encode() * 2 + data[14:], "as text")])
def test_a_glb_cut_short_empty_or_saved_as_text_says_so(tmp_path, damage, says):
    path = tmp_path / "damaged.glb"
    path.write_bytes(damage(shared_character_path("Saxon.glb").read_bytes()))
    with pytest.raises(MeshError) as err:
        Mesh.load(path)
    assert err.value.code == "mesh_parse_error" and says in err.value.message


def test_a_gltf_that_is_no_json_says_what_it_starts_with(tmp_path):
    """A .gltf saved by a word processor (a public CesiumMan, RTF) said only 'Expecting property
    name enclosed in double quotes'."""
    path = tmp_path / "CesiumMan.gltf"
    path.write_text(r"{\rtf1\ansi\deff0 {\fonttbl {\f0 Courier;}} {\f0 {\pard \"asset\" \par}}}")
    with pytest.raises(MeshError) as err:
        Mesh.load(path)
    assert err.value.code == "mesh_parse_error" and "not glTF JSON" in err.value.message and "rtf1" in err.value.message


def test_without_dracopy_a_draco_glb_is_unsupported_with_what_to_install(tmp_path, monkeypatch):
    import sys

    draco_glb(tmp_path / "limb.glb", np.eye(3), np.array([[0, 1, 2]]), np.zeros((3, 4)), np.eye(4)[[0, 0, 0]])
    monkeypatch.setitem(sys.modules, "DracoPy", None)   # import DracoPy now raises ImportError
    with pytest.raises(MeshError) as err:
        Mesh.load(tmp_path / "limb.glb")
    assert err.value.code == "mesh_format_unsupported" and "pip install DracoPy" in err.value.message


def test_an_fbx_models_geometric_transform_scales_turns_then_moves_its_geometry():
    """FBX's GeometricTranslation/Rotation/Scaling move a model's geometry only (3ds Max's
    object offset: threejs' ArcherRi01 body is scaled 1.1 and raised 0.18 by it); ufbx gives
    them as parts, and the reader composes translation x rotation x scale."""
    from types import SimpleNamespace as parts

    from engine.core.geometry.fbxread import _geometric

    quarter = np.sin(np.pi / 4)                   # 90 degrees about z
    M = _geometric(parts(translation=parts(x=0.0, y=0.2, z=0.0), rotation=parts(x=0.0, y=0.0, z=quarter, w=quarter),
                         scale=parts(x=1.1, y=2.0, z=1.0)))
    np.testing.assert_allclose(M @ [1.0, 1.0, 0.0, 1.0], [-2.0, 1.3, 0.0, 1.0], atol=1e-12)


def test_an_animation_only_gltf_says_it_holds_no_mesh_and_what_to_do(tmp_path):
    """A skeleton and its motion with no geometry (Mixamo's animation-only downloads) said only
    'the mesh has no vertices'."""
    import json

    path = tmp_path / "walk.gltf"
    path.write_text(json.dumps({"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
                                "nodes": [{"name": "Hips", "children": [1]}, {"name": "LeftUpLeg", "translation": [0.1, -0.1, 0]}]}))
    with pytest.raises(MeshError) as err:
        Mesh.load(path)
    assert err.value.code == "mesh_empty" and "animation-only" in err.value.message and "retarget" in err.value.message


def _bone_piece_gltf(path):
    """A ``.gltf`` of a skinned triangle on joints ``root`` and ``tip`` (1 above it) and an
    unskinned triangle ``piece`` whose node hangs from ``tip``, as a robot's plate hangs from its bone."""
    import base64
    import json

    skinned = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4")
    piece = np.array([[0.2, 0, 0], [0.3, 0, 0], [0.2, 0.1, 0]], dtype="<f4")
    joints = np.zeros((3, 4), dtype=np.uint8)
    weights = np.tile(np.array([1, 0, 0, 0], dtype="<f4"), (3, 1))
    ibm = np.stack([np.eye(4), np.eye(4)]).astype("<f4")
    ibm[1, 3, 1] = -1.0                                       # column-major: the tip at y = 1
    blobs = [skinned.tobytes(), joints.tobytes(), weights.tobytes(), piece.tobytes(), ibm.tobytes()]
    offsets = np.cumsum([0] + [len(b) for b in blobs])
    gltf = {"asset": {"version": "2.0"}, "scenes": [{"nodes": [0, 1]}],
            "nodes": [{"mesh": 0, "skin": 0}, {"name": "root", "children": [2]},
                      {"name": "tip", "translation": [0, 1, 0], "children": [3]}, {"name": "piece", "mesh": 1}],
            "skins": [{"joints": [1, 2], "inverseBindMatrices": 4}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]},
                       {"primitives": [{"attributes": {"POSITION": 3}}]}],
            "buffers": [{"byteLength": int(offsets[-1]),
                         "uri": "data:application/octet-stream;base64," + base64.b64encode(b"".join(blobs)).decode()}],
            "bufferViews": [{"buffer": 0, "byteOffset": int(o), "byteLength": len(b)} for o, b in zip(offsets, blobs)],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                           "min": [0, 0, 0], "max": [1, 1, 0]},
                          {"bufferView": 1, "componentType": 5121, "count": 3, "type": "VEC4"},
                          {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"},
                          {"bufferView": 3, "componentType": 5126, "count": 3, "type": "VEC3",
                           "min": [0.2, 0, 0], "max": [0.3, 0.1, 0]},
                          {"bufferView": 4, "componentType": 5126, "count": 2, "type": "MAT4"}]}
    path.write_text(json.dumps(gltf))
    return path


@pytest.mark.parametrize("pose", ["bind", "node"])
def test_an_unskinned_mesh_hanging_from_a_joint_weighs_wholly_on_that_joint(tmp_path, pose):
    """Engines carry a mesh parented to a bone with the bone (RobotExpressive's upper arms and
    thighs): its vertices weigh 1 on that joint, so skinning and the rig move it as the file does."""
    mesh = Mesh.load(_bone_piece_gltf(tmp_path / "plate.gltf"), pose=pose)
    piece, tip = mesh.parts["piece"], mesh.skin.joint_names.index("tip")
    np.testing.assert_allclose(mesh.vertices[piece, 1], [1.0, 1.0, 1.1], atol=1e-6)   # placed below tip
    W = mesh.skin.weights.toarray()
    np.testing.assert_array_equal(W[piece], np.eye(2)[[tip] * 3])
    assert (W[np.setdiff1d(np.arange(mesh.n_vertices), piece)].argmax(axis=1) == mesh.skin.joint_names.index("root")).all()


def test_robot_plates_hanging_from_its_bones_weigh_on_them():
    mesh = Mesh.load(shared_character_path("RobotExpressive.glb"))
    names = mesh.skin.joint_names
    for part, bone in (("ArmL", "UpperArmL"), ("LegR", "UpperLegR"), ("LowerLegL_1", "LowerLegL")):
        W = mesh.skin.weights[mesh.parts[part]]
        assert np.allclose(W[:, names.index(bone)].toarray(), 1.0), part


def test_each_vertex_dominant_joint_is_its_largest_weight_the_lowest_joint_on_a_tie():
    import scipy.sparse as sp

    from engine.core.geometry.skin import Skin

    rng = np.random.default_rng(3)
    dense = np.where(rng.random((300, 9)) < 0.3, rng.integers(1, 4, (300, 9)) / 4.0, 0.0)   # many ties
    dense[:5] = 0.0                                                                           # no weight
    weights = sp.csr_matrix(dense)
    eye = np.tile(np.eye(4), (9, 1, 1))
    dominant = Skin([f"j{k}" for k in range(9)], np.full(9, -1), eye, eye, weights).dominant()
    expected = np.where(dense.any(axis=1), dense.argmax(axis=1), -1)
    np.testing.assert_array_equal(dominant, expected)
    assert (dominant[:5] == -1).all() and len(set(dominant[5:])) > 1
