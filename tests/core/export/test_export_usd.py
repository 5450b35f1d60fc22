"""The USD writer, read back with pxr and checked by USD's own validators: time-sampled points and
normals at the frame rate, faceVarying UVs, the mesh prim named after the mesh."""

import numpy as np
import pytest

from engine.core.geometry.corners import vertex_normals
from engine.core.export import START_FRAME, export
from engine.core.export.usd import export_usd
from engine.core.geometry.mesh import Mesh
from tests.helpers import shared_mesh_path

FPS = 24.0


@pytest.fixture(scope="module")
def animation(wobbling_ball):
    """The exporters' ball (``conftest.py``), turned a quarter about z in its last frame."""
    F, frames = wobbling_ball
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return F, np.concatenate([frames[:-1], frames[-1:] @ turn.T])


def usd_problems(path):
    """What USD's checks find in the file: ``[(severity, name, message)]`` (empty when compliant).

    usd-core < 26 has ``UsdUtils.ComplianceChecker`` (``usdchecker``'s rules then); 26 replaced it
    by the UsdValidation framework, which ``usdchecker`` runs now: every registered validator.
    """
    from pxr import Usd, UsdUtils

    if hasattr(UsdUtils, "ComplianceChecker"):
        checker = UsdUtils.ComplianceChecker()
        checker.CheckCompliance(str(path))
        return ([("error", "", e) for e in checker.GetErrors() + checker.GetFailedChecks()]
                + [("warning", "", w) for w in checker.GetWarnings()])
    from pxr import UsdValidation

    context = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [(str(e.GetType()).rsplit(".", 1)[-1].lower(), e.GetName(), e.GetMessage())
            for e in context.Validate(Usd.Stage.Open(str(path))) if not e.HasNoError()]


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_stage_reads_back_time_sampled_points_at_the_frame_rate(tmp_path, animation, ext):
    from pxr import Usd, UsdGeom

    F, frames = animation
    (path,) = export_usd(tmp_path / f"walk{ext}", F, frames, FPS)
    if ext == ".usda":
        assert path.read_text().startswith("#usda")
    else:
        assert path.read_bytes()[:8] == b"PXR-USDC"
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetFramesPerSecond() == FPS
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (START_FRAME, START_FRAME + 4)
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


def test_normals_are_each_frames_own_vertex_normals(tmp_path, animation):
    from pxr import Usd, UsdGeom

    F, frames = animation
    (path,) = export_usd(tmp_path / "walk.usda", F, frames, FPS, start_frame=10)
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Mesh"))
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    assert mesh.GetNormalsAttr().GetTimeSamples() == [10.0, 11.0, 12.0, 13.0, 14.0]
    for k, expected in enumerate(frames):
        normals = np.asarray(mesh.GetNormalsAttr().Get(Usd.TimeCode(10 + k)))
        np.testing.assert_allclose(normals, vertex_normals(expected, F), rtol=0, atol=1e-6)
    last = np.asarray(mesh.GetNormalsAttr().Get(Usd.TimeCode(14)))
    assert np.abs(last - vertex_normals(frames[0], F)).max() > 0.5, "the turned frame has turned normals"


def test_uvs_are_a_face_varying_st_primvar_and_the_prim_is_named_after_the_mesh(tmp_path):
    from pxr import Sdf, Usd, UsdGeom

    spot = Mesh.load(shared_mesh_path("spot.obj"))
    frames = np.stack([spot.vertices, spot.vertices + 0.1])
    (path,) = export(tmp_path / "spot.usdc", spot.faces, frames, FPS, uv=spot.uv, name=spot.name)
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/spot"))
    assert mesh and stage.GetDefaultPrim().GetPath() == "/Root"
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying
    assert st.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray
    assert st.IsIndexed() and len(st.Get()) == 3225  # each distinct UV once
    np.testing.assert_allclose(np.asarray(st.ComputeFlattened()), spot.uv.reshape(-1, 2), rtol=0, atol=1e-7)


@pytest.mark.parametrize("name, prim", [("spot-1 copy", "/Root/spot_1_copy"), ("3d", "/Root/_d"), ("", "/Root/Mesh")])
def test_mesh_names_become_valid_prim_names(tmp_path, animation, name, prim):
    from pxr import Usd, UsdGeom

    F, frames = animation
    (path,) = export_usd(tmp_path / "a.usda", F, frames[:1], FPS, name=name)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.Mesh(stage.GetPrimAtPath(prim))


@pytest.mark.parametrize("ext, with_uv", [(".usda", False), (".usdc", False), (".usda", True), (".usd", True)])
def test_usd_checks_find_no_problem(tmp_path, animation, ext, with_uv):
    if with_uv:
        spot = Mesh.load(shared_mesh_path("spot.obj"))
        F, frames, options = spot.faces, np.stack([spot.vertices, 1.1 * spot.vertices]), {"uv": spot.uv, "name": "spot"}
    else:
        (F, frames), options = animation, {}
    (path,) = export(tmp_path / f"walk{ext}", F, frames, FPS, **options)
    assert usd_problems(path) == []


def test_usd_checks_catch_a_stage_without_default_prim_or_units(tmp_path):
    from pxr import Usd

    stage = Usd.Stage.CreateNew(str(tmp_path / "bare.usda"))
    stage.DefinePrim("/Mesh", "Mesh")
    stage.Save()
    assert {severity for severity, _, _ in usd_problems(tmp_path / "bare.usda")} == {"error"}
