"""The glTF writer, played back by a small independent player (tests/core/gltfplay.py), by three.js
and by Blender, and checked by the Khronos glTF validator: frames, blends, loops, normals, UVs,
chunk layout, size."""

import numpy as np
import pytest
import trimesh

from engine.core.geometry.corners import vertex_normals
from engine.core.export import START_FRAME, export
from engine.core.export.gltf import export_gltf
from engine.core.geometry.mesh import Mesh
from engine.errors import ExportError
from scipy.spatial import cKDTree

from tests.core.gltfplay import Played
from tests.helpers import shared_mesh_path

FPS = 24.0


def at(frame):
    """Time of ``frame`` as the file stores it (float32 seconds), so STEP keys are hit exactly."""
    return float(np.float32(frame / FPS))


def wobble(V, count):
    """``(count,n,3)`` frames of ``V`` wobbling, turning about y and drifting."""
    t = np.arange(count)[:, None, None]
    angle = 0.05 * t
    turned = np.stack([V[:, 0] * np.cos(angle[..., 0]) + V[:, 2] * np.sin(angle[..., 0]),
                       np.broadcast_to(V[:, 1], (count, len(V))),
                       -V[:, 0] * np.sin(angle[..., 0]) + V[:, 2] * np.cos(angle[..., 0])], axis=-1)
    return turned * (1.0 + 0.1 * np.sin(t + 3.0 * V[:, 1:2])) + t * np.array([0.0, 0.01, 0.02])


@pytest.fixture(scope="module")
def ball():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    return F, wobble(V, 11)


@pytest.fixture(scope="module")
def spot():
    mesh = Mesh.load(shared_mesh_path("spot.obj"))
    return mesh, wobble(mesh.vertices, 7)


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP"])
def test_every_frame_plays_at_its_time_with_its_own_normals(tmp_path, ball, ext, interpolation):
    F, frames = ball
    (path,) = export_gltf(tmp_path / f"walk{ext}", F, frames, FPS, interpolation=interpolation, targets_per_node=4)
    played = Played(path)
    assert len(played.chunks) == 4  # 11 frames, 3 new ones per chunk of 4
    np.testing.assert_array_equal(played.accessor(played.primitive(played.chunks[0]).indices).reshape(-1, 3), F)
    for k, expected in enumerate(frames):
        P, N = played.pose(at(k))
        np.testing.assert_allclose(P, expected, rtol=0, atol=2e-6)
        np.testing.assert_allclose(N, vertex_normals(expected, F), rtol=0, atol=1e-5)
    assert played.duration() == pytest.approx((len(frames) - 1) / FPS)


def test_linear_playback_blends_neighbour_frames_across_chunk_boundaries(tmp_path, ball):
    F, frames = ball
    (path,) = export_gltf(tmp_path / "walk.glb", F, frames, FPS, targets_per_node=4)
    played = Played(path)
    for k in range(len(frames) - 1):
        P, _ = played.pose((k + 0.5) / FPS)
        np.testing.assert_allclose(P, 0.5 * (frames[k] + frames[k + 1]), rtol=0, atol=2e-6)


def test_a_looping_clip_interpolates_from_the_last_frame_back_to_the_first(tmp_path, ball):
    F, frames = ball
    (path,) = export_gltf(tmp_path / "loop.glb", F, frames, FPS, loop=True, targets_per_node=4)
    played = Played(path)
    n = len(frames)
    assert played.duration() == pytest.approx(n / FPS)
    np.testing.assert_allclose(played.pose(at(n))[0], frames[0], rtol=0, atol=2e-6)
    np.testing.assert_allclose(played.pose((n - 0.5) / FPS)[0], 0.5 * (frames[-1] + frames[0]), rtol=0, atol=2e-6)
    assert played.animation.extras["loop"] is True and played.animation.extras["frames"] == n


def test_without_animation_only_the_first_chunk_shows_frame_zero(tmp_path, ball):
    F, frames = ball
    (path,) = export_gltf(tmp_path / "walk.glb", F, frames, FPS, targets_per_node=4)
    played = Played(path)
    assert [played.doc.nodes[c].scale for c in played.chunks] == [[1, 1, 1]] + [[0, 0, 0]] * 3
    mesh = played.doc.meshes[played.doc.nodes[played.chunks[0]].mesh]
    assert mesh.weights == [0, 0, 0, 0]
    np.testing.assert_allclose(played.accessor(mesh.primitives[0].attributes.POSITION), frames[0], atol=1e-7)


def test_an_exported_clip_loads_back_as_the_frame_a_viewer_shows_first(tmp_path, ball):
    F, frames = ball
    (path,) = export_gltf(tmp_path / "walk.glb", F, frames, FPS, targets_per_node=4)
    back = Mesh.load(path)     # the hidden chunks (scale 0) are not read as geometry
    assert back.n_vertices == frames.shape[1]
    np.testing.assert_allclose(np.ptp(back.vertices, axis=0), np.ptp(frames[0], axis=0), rtol=1e-6)


def test_uvs_become_texcoord_0_on_vertices_split_at_seams(tmp_path, spot):
    mesh, frames = spot
    (path,) = export(tmp_path / "spot.glb", mesh.faces, frames, FPS, uv=mesh.uv, name=mesh.name)
    played = Played(path)
    primitive = played.primitive(played.chunks[0])
    faces = played.accessor(primitive.indices).reshape(-1, 3)
    st = played.accessor(primitive.attributes.TEXCOORD_0)
    np.testing.assert_allclose(st[faces], np.stack([mesh.uv[..., 0], 1 - mesh.uv[..., 1]], axis=-1), atol=1e-6)
    assert len(st) == 3225  # spot's distinct (position, uv) pairs
    P, N = played.pose(at(3))
    np.testing.assert_allclose(P[faces], frames[3][mesh.faces], rtol=0, atol=2e-6)
    np.testing.assert_allclose(N[faces], vertex_normals(frames[3], mesh.faces)[mesh.faces], rtol=0, atol=1e-5)
    assert played.doc.nodes[0].name == "spot" and played.animation.name == "spot"


def test_start_frame_is_recorded_and_names_the_targets(tmp_path, ball):
    F, frames = ball
    played = Played(export_gltf(tmp_path / "a.glb", F, frames[:3], FPS)[0])
    assert played.animation.extras == {"fps": FPS, "start_frame": START_FRAME, "frames": 3, "loop": False}
    mesh = played.doc.meshes[0]
    assert mesh.extras["targetNames"] == ["frame_1", "frame_2", "frame_3"]
    played = Played(export_gltf(tmp_path / "b.glb", F, frames[:3], FPS, start_frame=101)[0])
    assert played.animation.extras["start_frame"] == 101
    assert played.doc.meshes[0].extras["targetNames"][0] == "frame_101"


def test_the_file_grows_linearly_with_the_frame_count(tmp_path, ball):
    F, frames = ball
    V = frames[0]
    sizes = {n: export_gltf(tmp_path / f"w{n}.glb", F, wobble(V, n), FPS)[0].stat().st_size for n in (60, 120, 240)}
    per_frame = [(sizes[120] - sizes[60]) / 60, (sizes[240] - sizes[120]) / 120]
    assert per_frame[1] == pytest.approx(per_frame[0], rel=0.02)
    assert per_frame[0] < 24 * len(V) + 1000  # a position and a normal displacement per vertex, a little JSON


@pytest.mark.parametrize("options, code", [
    ({"targets_per_node": 1}, "export_bad_option"),
    ({"targets_per_node": 2.5}, "export_bad_option"),
    ({"interpolation": "CUBICSPLINE"}, "export_bad_option"),
    ({"uv": np.zeros((3, 3, 2))}, "export_bad_uv"),
    ({"uv": np.full((320, 3, 2), np.nan)}, "export_bad_uv"),
])
def test_bad_options_raise_coded_errors(tmp_path, ball, options, code):
    F, frames = ball
    with pytest.raises(ExportError) as err:
        export_gltf(tmp_path / "bad.glb", F, frames, FPS, **options)
    assert err.value.code == code
    assert not (tmp_path / "bad.glb").exists()


@pytest.mark.parametrize("ext, options", [
    (".glb", {}),
    (".gltf", {}),
    (".glb", {"loop": True}),
    (".glb", {"interpolation": "STEP", "targets_per_node": 2}),
    (".glb", {"uv": "spot"}),
    (".gltf", {"uv": "spot", "loop": True, "targets_per_node": 3}),
])
def test_the_khronos_validator_finds_no_error_and_no_warning(tmp_path, ball, spot, gltf_validator, ext, options):
    if options.get("uv") == "spot":
        mesh, frames = spot
        F, options = mesh.faces, {**options, "uv": mesh.uv, "name": mesh.name}
    else:
        F, frames = ball
    (path,) = export(tmp_path / f"walk{ext}", F, frames, FPS, **options)
    issues = gltf_validator(path)
    assert (issues["numErrors"], issues["numWarnings"]) == (0, 0), issues["messages"]


def test_a_single_frame_is_a_valid_still(tmp_path, ball, gltf_validator):
    F, frames = ball
    (path,) = export_gltf(tmp_path / "still.glb", F, frames[:1], FPS)
    np.testing.assert_allclose(Played(path).pose(0.0)[0], frames[0], atol=1e-7)
    issues = gltf_validator(path)
    assert (issues["numErrors"], issues["numWarnings"]) == (0, 0), issues["messages"]


@pytest.fixture(scope="module")
def looped(tmp_path_factory):
    """A 20-frame looping clip in chunks of 4: ``(path, expected (21,n,3) positions per key)``."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    frames = wobble(V, 20)
    (path,) = export_gltf(tmp_path_factory.mktemp("looped") / "walk.glb", F, frames, FPS, loop=True,
                          targets_per_node=4)
    return path, np.concatenate([frames, frames[:1]])


def assert_plays(results, expected, to_file=lambda P: P):
    """Each player result shows one chunk whose positions match ``expected`` (in any vertex order)."""
    for result, positions in zip(results, expected, strict=True):
        assert result["shown"] == 1, f"{result['shown']} chunks shown at {result}"
        assert len(result["positions"]) == len(positions)
        distance, _ = cKDTree(to_file(positions)).query(np.asarray(result["positions"]))
        assert distance.max() < 1e-5


def test_three_js_plays_every_frame_the_blends_and_the_loop_back(looped, three_player):
    path, keys = looped
    halves = 0.5 * (keys[:-1] + keys[1:])
    times = [at(k) for k in range(len(keys) - 1)] + [(k + 0.5) / FPS for k in range(len(halves))]
    # three.js wraps a looping clip at its duration, so time N/fps is frame 0 again
    assert_plays(three_player(path, times), np.concatenate([keys[:-1], halves]))


def test_blender_imports_and_plays_every_frame_the_blends_and_the_loop_back(looped, blender_player):
    path, keys = looped
    frames = list(range(len(keys))) + [k + 0.5 for k in range(len(keys) - 1)]
    assert_plays(blender_player(path, frames), np.concatenate([keys, 0.5 * (keys[:-1] + keys[1:])]), z_up)


def z_up(P):
    """glTF's Y-up positions ``(n,3)`` as Blender's Z-up ones."""
    return np.c_[P[:, 0], -P[:, 2], P[:, 1]]
