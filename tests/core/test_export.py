"""Animation exporters, each read back by an independent reader and compared to what was written."""

import base64
import json

import numpy as np
import pytest
import trimesh

from engine.errors import ExportError
from engine.core.export import BUILTIN, export
from engine.core.export.gltf import export_gltf
from engine.core.export.pc2 import export_pc2
from engine.core.export.sequences import export_obj_sequence, export_ply_sequence
from engine.core.export.usd import export_usd

FPS = 24.0


@pytest.fixture(scope="module")
def animation():
    """A closed icosphere ``(m,3)`` faces and ``(5,n,3)`` frames of a wobbling, drifting ball."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    t = np.arange(5)[:, None, None]
    frames = V * (1.0 + 0.1 * np.sin(t + 3.0 * V[:, 1:2])) + t * np.array([0.0, 0.05, 0.1])
    return F, frames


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


def test_mesh_sequence_numbering_follows_the_options(tmp_path, animation):
    F, frames = animation
    written = export_obj_sequence(tmp_path / "a.obj", F, frames[:2], FPS, start_frame=0, digits=6)
    assert [p.name for p in written] == ["a_000000.obj", "a_000001.obj"]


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


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_usd_stage_reads_back_time_sampled_points_at_the_frame_rate(tmp_path, animation, ext):
    from pxr import Usd, UsdGeom

    F, frames = animation
    (path,) = export_usd(tmp_path / f"walk{ext}", F, frames, FPS, start_frame=1)
    if ext == ".usda":
        assert path.read_text().startswith("#usda")
    else:
        assert path.read_bytes()[:8] == b"PXR-USDC"
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetFramesPerSecond() == FPS
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1, 5)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Mesh"))
    assert stage.GetDefaultPrim().GetPath() == "/Root"
    np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexCountsAttr().Get()), 3)
    np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), F)
    points = mesh.GetPointsAttr()
    assert points.GetTimeSamples() == [1.0, 2.0, 3.0, 4.0, 5.0]
    for k, expected in enumerate(frames):
        np.testing.assert_array_equal(np.asarray(points.Get(Usd.TimeCode(1 + k))), expected.astype(np.float32))
        extent = np.asarray(mesh.GetExtentAttr().Get(Usd.TimeCode(1 + k)))
        np.testing.assert_allclose(extent, [expected.min(axis=0), expected.max(axis=0)], atol=1e-6)


def read_accessor(doc, blob, index):
    """Decode accessor ``index`` of a loaded glTF with numpy, ``(count,)`` or ``(count, 3)``."""
    accessor = doc.accessors[index]
    view = doc.bufferViews[accessor.bufferView]
    dtype = {5125: "<u4", 5126: "<f4"}[accessor.componentType]
    width = {"SCALAR": 1, "VEC3": 3}[accessor.type]
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    data = np.frombuffer(blob, dtype=dtype, count=accessor.count * width, offset=start)
    return data.reshape(accessor.count, width) if width > 1 else data


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
def test_gltf_morph_targets_and_weights_rebuild_every_frame(tmp_path, animation, ext):
    import pygltflib

    F, frames = animation
    (path,) = export_gltf(tmp_path / f"walk{ext}", F, frames, FPS)
    doc = pygltflib.GLTF2().load(str(path))
    if ext == ".glb":
        blob = doc.binary_blob()
    else:
        uri = json.loads(path.read_text())["buffers"][0]["uri"]
        assert uri.startswith("data:application/octet-stream;base64,")
        blob = base64.b64decode(uri.split(",", 1)[1])
    primitive = doc.meshes[doc.nodes[0].mesh].primitives[0]
    np.testing.assert_array_equal(read_accessor(doc, blob, primitive.indices).reshape(-1, 3), F)
    base = read_accessor(doc, blob, primitive.attributes.POSITION).astype(np.float64)
    # pygltflib loads morph targets as plain dicts
    targets = np.stack([read_accessor(doc, blob, t["POSITION"]) for t in primitive.targets]).astype(np.float64)
    (animation_,) = doc.animations
    (channel,) = animation_.channels
    assert channel.target.node == 0 and channel.target.path == "weights"
    sampler = animation_.samplers[channel.sampler]
    assert sampler.interpolation == "LINEAR"
    times = read_accessor(doc, blob, sampler.input)
    np.testing.assert_allclose(times, np.arange(len(frames)) / FPS, rtol=1e-6)
    weights = read_accessor(doc, blob, sampler.output).reshape(len(times), len(targets))
    rebuilt = base + np.einsum("ft,tnc->fnc", weights, targets)
    np.testing.assert_allclose(rebuilt, frames, rtol=0, atol=1e-6)
    for accessor in [primitive.attributes.POSITION] + [t["POSITION"] for t in primitive.targets]:
        data = read_accessor(doc, blob, accessor)
        np.testing.assert_allclose(doc.accessors[accessor].min, data.min(axis=0))
        np.testing.assert_allclose(doc.accessors[accessor].max, data.max(axis=0))


def test_export_dispatches_on_the_extension(tmp_path, animation):
    F, frames = animation
    assert set(BUILTIN) >= {".obj", ".ply", ".pc2", ".usda", ".usdc", ".glb", ".gltf"}
    (path,) = export(tmp_path / "walk.PC2", F, frames, FPS)
    assert path.read_bytes()[:12] == b"POINTCACHE2\0"
    with pytest.raises(ExportError) as err:
        export(tmp_path / "walk.fbx", F, frames, FPS)
    assert err.value.code == "export_format_unsupported"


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
    for ext in (".obj", ".pc2", ".usda", ".glb"):
        with pytest.raises(ExportError) as err:
            export(tmp_path / f"bad{ext}", faces, frames, fps)
        assert err.value.code == code
    assert not list(tmp_path.iterdir()), "nothing is written for bad input"
