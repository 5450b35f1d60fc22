"""Animation exporters, each read back by an independent reader and compared to what was written
(USD and glTF have their own modules); the one start frame default; dispatch and input checks."""

import numpy as np
import pytest
import trimesh

from engine.core.geometry.corners import vertex_normals
from engine.core.export import BUILTIN, START_FRAME, export
from engine.core.export.pc2 import export_pc2
from engine.core.export.sequences import export_obj_sequence, export_ply_sequence
from engine.core.geometry.mesh import Mesh
from engine.errors import ExportError
from tests.helpers import shared_mesh_path

FPS = 24.0


@pytest.fixture(scope="module")
def animation(wobbling_ball):
    """The exporters' wobbling, drifting ball (``conftest.py``)."""
    return wobbling_ball


def as_float32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


@pytest.mark.parametrize("exporter, ext", [(export_obj_sequence, ".obj"), (export_ply_sequence, ".ply")])
def test_mesh_sequences_write_numbered_files_that_trimesh_reads_back(tmp_path, animation, exporter, ext):
    F, frames = animation
    written = exporter(tmp_path / f"walk{ext}", F, frames, FPS)
    assert [p.name for p in written] == [f"walk_{k:04d}{ext}" for k in range(1, 6)]
    for path, expected in zip(written, frames):
        mesh = trimesh.load(path, process=False, force="mesh")
        np.testing.assert_array_equal(np.asarray(mesh.faces), F)
        np.testing.assert_allclose(mesh.vertices, as_float32(expected), rtol=0, atol=1e-7)


@pytest.mark.parametrize("exporter, ext", [(export_obj_sequence, ".obj"), (export_ply_sequence, ".ply")])
def test_mesh_sequences_carry_each_frames_own_normals(tmp_path, animation, exporter, ext):
    F, frames = animation
    for path, expected in zip(exporter(tmp_path / f"walk{ext}", F, frames, FPS), frames):
        mesh = trimesh.load(path, process=False)  # a Trimesh that keeps the file's normals
        np.testing.assert_array_equal(mesh.faces, F)
        np.testing.assert_allclose(mesh.vertex_normals, vertex_normals(expected, F), rtol=0, atol=1e-6)


def test_obj_sequences_keep_the_uvs_of_a_real_mesh(tmp_path):
    spot = Mesh.load(shared_mesh_path("spot.obj"))
    frames = np.stack([spot.vertices, spot.vertices * 1.5])
    written = export_obj_sequence(tmp_path / "spot.obj", spot.faces, frames, FPS, uv=spot.uv)
    for path, expected in zip(written, frames):
        again = Mesh.load(path)
        assert again.report.vertices_welded == 3225 - 2930
        np.testing.assert_array_equal(again.faces, spot.faces)
        np.testing.assert_allclose(again.vertices, expected, rtol=0, atol=1e-6)
        np.testing.assert_allclose(again.uv, spot.uv, rtol=0, atol=1e-7)
        np.testing.assert_allclose(again.corner_normals, vertex_normals(expected, spot.faces)[spot.faces], atol=1e-6)


def test_every_writer_numbers_the_first_frame_start_frame_by_default(tmp_path, animation):
    from pxr import Usd
    import pygltflib

    F, frames = animation
    assert START_FRAME == 1
    for ext in (".obj", ".ply"):
        assert export(tmp_path / f"walk{ext}", F, frames, FPS)[0].name == f"walk_0001{ext}"
    (pc2,) = export(tmp_path / "walk.pc2", F, frames, FPS)
    assert np.frombuffer(pc2.read_bytes()[20:24], dtype="<f4")[0] == START_FRAME
    (usd,) = export(tmp_path / "walk.usda", F, frames, FPS)
    assert Usd.Stage.Open(str(usd)).GetStartTimeCode() == START_FRAME
    (glb,) = export(tmp_path / "walk.glb", F, frames, FPS)
    assert pygltflib.GLTF2().load(str(glb)).animations[0].extras["start_frame"] == START_FRAME


def test_mesh_sequence_numbering_follows_the_options(tmp_path, animation):
    F, frames = animation
    written = export_obj_sequence(tmp_path / "a.obj", F, frames[:2], FPS, start_frame=0, digits=6)
    assert [p.name for p in written] == ["a_000000.obj", "a_000001.obj"]


@pytest.mark.parametrize("exporter, ext", [(export_obj_sequence, ".obj"), (export_ply_sequence, ".ply")])
def test_a_mesh_sequence_from_a_negative_frame_is_refused_before_any_file(tmp_path, animation, exporter, ext):
    """Read in name order, ``_-001`` would come before ``_-005``: refused, nothing written."""
    F, frames = animation
    with pytest.raises(ExportError) as err:
        exporter(tmp_path / f"walk{ext}", F, frames, FPS, start_frame=-5)
    assert err.value.code == "export_bad_start_frame" and "name order" in str(err.value)
    assert not list(tmp_path.iterdir())


def test_pc2_header_and_samples_parse_with_numpy(tmp_path, animation):
    F, frames = animation
    (path,) = export_pc2(tmp_path / "walk.pc2", F, frames, FPS, start_frame=10.0)
    raw = path.read_bytes()
    header = np.frombuffer(raw[:32], dtype=[("signature", "S12"), ("version", "<i4"), ("points", "<i4"),
                                            ("start", "<f4"), ("rate", "<f4"), ("samples", "<i4")])[0]
    assert raw[:12] == b"POINTCACHE2\0"
    assert header["version"] == 1
    assert header["points"] == frames.shape[1]
    assert header["start"] == 10.0 and header["rate"] == 1.0
    assert header["samples"] == len(frames)
    assert len(raw) == 32 + 12 * frames.shape[0] * frames.shape[1]
    positions = np.frombuffer(raw[32:], dtype="<f4").reshape(frames.shape)
    np.testing.assert_array_equal(positions, frames.astype(np.float32))


def test_export_dispatches_on_the_extension(tmp_path, animation):
    F, frames = animation
    assert set(BUILTIN) >= {".obj", ".ply", ".pc2", ".usda", ".usdc", ".glb", ".gltf"}
    (path,) = export(tmp_path / "walk.PC2", F, frames, FPS)
    assert path.read_bytes()[:12] == b"POINTCACHE2\0"
    with pytest.raises(ExportError) as err:
        export(tmp_path / "walk.fbx", F, frames, FPS)
    assert err.value.code == "export_format_unsupported"


def test_an_option_the_writer_does_not_take_is_a_coded_error(tmp_path, animation):
    F, frames = animation
    with pytest.raises(ExportError) as err:
        export(tmp_path / "walk.pc2", F, frames, FPS, loop=True)
    assert err.value.code == "export_bad_option" and "loop" in err.value.message
    assert ".glb, .gltf take it" in err.value.message and "unexpected keyword" not in err.value.message
    assert not list(tmp_path.iterdir())


def test_extra_exporters_are_consulted_before_the_builtin_ones(tmp_path, animation):
    F, frames = animation
    seen = []

    def fake(path, faces, frames_vertices, fps, **options):
        seen.append((path.suffix if hasattr(path, "suffix") else path, len(frames_vertices), fps, options))
        return [path]

    export(tmp_path / "walk.xyz", F, frames, FPS, exporters={".xyz": fake}, start_frame=3)
    export(tmp_path / "walk.pc2", F, frames, FPS, exporters={".pc2": fake})
    assert seen == [(".xyz", len(frames), FPS, {"start_frame": 3}), (".pc2", len(frames), FPS, {})]
    assert not (tmp_path / "walk.pc2").exists()


@pytest.mark.parametrize("faces, frames, fps, code", [
    ([[0, 1, 2]], np.zeros((4, 3)), 24, "export_bad_frames"),
    ([[0, 1, 2]], np.full((2, 3, 3), np.nan), 24, "export_bad_frames"),
    ([[0, 1, 5]], np.zeros((2, 3, 3)), 24, "export_bad_faces"),
    ([[0.0, 1.0, 2.0]], np.zeros((2, 3, 3)), 24, "export_bad_faces"),
    ([[0, 1, 2]], np.zeros((2, 3, 3)), 0, "export_bad_fps"),
])
def test_exporters_reject_bad_input_with_a_code(tmp_path, faces, frames, fps, code):
    for ext in BUILTIN:
        with pytest.raises(ExportError) as err:
            export(tmp_path / f"bad{ext}", faces, frames, fps)
        assert err.value.code == code
    assert not list(tmp_path.iterdir()), "nothing is written for bad input"


@pytest.mark.parametrize("uv", [np.zeros((320, 3)), np.zeros((319, 3, 2)), np.full((320, 3, 2), np.inf), "uv"])
def test_every_writer_rejects_bad_uvs_before_writing(tmp_path, animation, uv):
    F, frames = animation
    for ext in BUILTIN:
        with pytest.raises(ExportError) as err:
            export(tmp_path / f"bad{ext}", F, frames, FPS, uv=uv)
        assert err.value.code == "export_bad_uv"
    assert not list(tmp_path.iterdir()), "nothing is written for bad input"
