"""USD (``.usda`` / ``.usdc`` / ``.usd``): one mesh, time-sampled points and normals, UVs (needs ``usd-core``)."""

from pathlib import Path

import numpy as np

from engine.errors import ExportError
from engine.core.geometry.corners import vertex_normals
from engine.core.export.common import MESH_NAME, START_FRAME, checked_frames, checked_uv

#: The default prim, an ``Xform`` holding the mesh.
ROOT = "/Root"


def export_usd(path, faces, frames_vertices, fps, start_frame=START_FRAME, uv=None, name=None):
    """A USD stage with one ``UsdGeom.Mesh`` whose ``points`` and ``normals`` are time-sampled per frame.

    The stage is Y up, 1 metre per unit, ``timeCodesPerSecond = framesPerSecond = fps`` and
    spans time codes ``start_frame .. start_frame + N - 1``; ``extent`` is sampled with the
    points. The mesh is ``/Root/<name>`` under the default prim ``/Root`` (an ``Xform``).
    ``normals`` have ``vertex`` interpolation: each frame's own area-weighted vertex normals
    (:func:`engine.core.geometry.corners.vertex_normals`), never the rest pose's. With ``uv``,
    ``primvars:st`` (``texCoord2f[]``, ``faceVarying``) holds each distinct UV once, with
    ``primvars:st:indices`` per face corner. The extension picks the encoding: ``.usda``
    text, ``.usdc`` (or ``.usd``) crate.

    Parameters
    ----------
    path, faces, frames_vertices, fps
        As for :func:`engine.core.export.export`.
    start_frame : int
        Time code of the first frame (default :data:`~engine.core.export.common.START_FRAME`).
    uv : (m,3,2) array_like of float, optional
        Texture coordinates per face corner (``v`` up from the bottom, as USD's ``st``).
    name : str, optional
        The mesh prim's name, made a valid USD identifier (``spot-1`` -> ``spot_1``);
        default :data:`~engine.core.export.common.MESH_NAME`.

    Returns
    -------
    list of pathlib.Path
    """
    from pxr import Gf, Sdf, Tf, Usd, UsdGeom, Vt

    F, frames, fps = checked_frames(faces, frames_vertices, fps)
    uv = checked_uv(uv, F)
    out = Path(path)
    if out.suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise ExportError(f"a USD file must end in .usda, .usdc or .usd, got '{out.name}'",
                          code="export_format_unsupported")
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(start_frame)
    stage.SetEndTimeCode(start_frame + len(frames) - 1)
    root = UsdGeom.Xform.Define(stage, ROOT)
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, Sdf.Path(ROOT).AppendChild(Tf.MakeValidIdentifier(name or MESH_NAME)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # normals apply to unsubdivided meshes only
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(F), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(F.astype(np.int32).ravel()))
    if uv is not None:
        values, ids = np.unique(uv.reshape(-1, 2).astype(np.float32), axis=0, return_inverse=True)
        st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                     UsdGeom.Tokens.faceVarying)
        st.Set(Vt.Vec2fArray.FromNumpy(values))
        st.SetIndices(Vt.IntArray.FromNumpy(ids.astype(np.int32).ravel()))
    points, normals, extent = mesh.CreatePointsAttr(), mesh.CreateNormalsAttr(), mesh.CreateExtentAttr()
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    for k, V in enumerate(frames):
        time = Usd.TimeCode(start_frame + k)
        normals.Set(Vt.Vec3fArray.FromNumpy(vertex_normals(V, F).astype(np.float32)), time)
        V = V.astype(np.float32)
        points.Set(Vt.Vec3fArray.FromNumpy(V), time)
        extent.Set(Vt.Vec3fArray([Gf.Vec3f(*V.min(axis=0).tolist()), Gf.Vec3f(*V.max(axis=0).tolist())]),
                   time)
    if not stage.GetRootLayer().Export(str(out)):
        raise ExportError(f"USD could not write '{out}'", code="export_write_failed")
    return [out]
