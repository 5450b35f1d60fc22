"""USD (``.usda`` / ``.usdc`` / ``.usd``): one mesh with time-sampled points (needs ``usd-core``)."""

from pathlib import Path

import numpy as np

from engine.errors import ExportError
from engine.core.export.common import checked_frames


def export_usd(path, faces, frames_vertices, fps, start_frame=0, prim="/Root/Mesh"):
    """A USD stage with one ``UsdGeom.Mesh`` whose ``points`` are time-sampled per frame.

    The stage is Y up, 1 metre per unit, ``timeCodesPerSecond = framesPerSecond = fps`` and
    spans time codes ``start_frame .. start_frame + N - 1``; ``extent`` is sampled with the
    points. The extension picks the encoding: ``.usda`` text, ``.usdc`` (or ``.usd``) crate.
    ``prim`` is the mesh's absolute path; its top-level ancestor (an ``Xform`` unless it is
    the mesh itself) becomes the default prim.

    Returns
    -------
    list of pathlib.Path
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    F, frames, fps = checked_frames(faces, frames_vertices, fps)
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
    prim_path = Sdf.Path(prim)
    mesh = UsdGeom.Mesh.Define(stage, prim_path)
    top = prim_path.GetPrefixes()[0]
    if top != prim_path:
        UsdGeom.Xform.Define(stage, top)
    stage.SetDefaultPrim(stage.GetPrimAtPath(top))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(F), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(F.astype(np.int32).ravel()))
    points, extent = mesh.CreatePointsAttr(), mesh.CreateExtentAttr()
    for k, V in enumerate(frames.astype(np.float32)):
        time = Usd.TimeCode(start_frame + k)
        points.Set(Vt.Vec3fArray.FromNumpy(V), time)
        extent.Set(Vt.Vec3fArray([Gf.Vec3f(*V.min(axis=0).tolist()), Gf.Vec3f(*V.max(axis=0).tolist())]),
                   time)
    if not stage.GetRootLayer().Export(str(out)):
        raise ExportError(f"USD could not write '{out}'", code="export_write_failed")
    return [out]
