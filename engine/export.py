"""Animation exporters: per-frame OBJ/PLY, PC2 point cache, USD and glTF 2.0.

Every exporter has the same signature, ``export_X(path, faces, frames_vertices, fps,
**options)``, with ``faces`` ``(m,3)`` vertex ids and ``frames_vertices`` ``(N,n,3)``
positions in metres (Y up), and returns the list of files written. They become plugins once
the plugin issue lands; :data:`EXPORTERS` maps a file extension to its exporter and
:func:`export` dispatches on it. Positions are written as float32, the precision every one of
these formats stores.
"""

import io
import struct
from pathlib import Path

import numpy as np

from engine.errors import ExportError


def export_obj_sequence(path, faces, frames_vertices, fps, start_frame=1, digits=4):
    """One Wavefront OBJ per frame: ``walk.obj`` -> ``walk_0001.obj``, ``walk_0002.obj``, ...

    Parameters
    ----------
    path : str or os.PathLike
        Name pattern; the frame number is inserted before the extension.
    faces : (m,3) array_like of int
    frames_vertices : (N,n,3) array_like of float
    fps : float
        Frames per second; OBJ has no timing, so it is only recorded in a comment.
    start_frame : int
        Number of the first file.
    digits : int
        Zero padding of the frame number.

    Returns
    -------
    list of pathlib.Path
    """
    F, frames, fps = _checked(faces, frames_vertices, fps)
    face_lines = _text(F + 1, "f %d %d %d")
    written = []
    for k, V in enumerate(frames):
        out = _frame_path(path, start_frame + k, digits)
        # 9 significant digits round-trip a float32 exactly
        vertex_lines = _text(V.astype(np.float32), "v %.9g %.9g %.9g")
        out.write_text(f"# rigless frame {start_frame + k} at {fps:g} fps\n" + vertex_lines + face_lines)
        written.append(out)
    return written


def export_ply_sequence(path, faces, frames_vertices, fps, start_frame=1, digits=4):
    """One binary little-endian PLY per frame, named like :func:`export_obj_sequence`.

    ``fps`` is recorded in a header comment. Returns the list of files written.
    """
    F, frames, fps = _checked(faces, frames_vertices, fps)
    face_block = np.empty(len(F), dtype=[("n", "u1"), ("ids", "<i4", (3,))])
    face_block["n"] = 3
    face_block["ids"] = F
    written = []
    for k, V in enumerate(frames):
        out = _frame_path(path, start_frame + k, digits)
        header = (f"ply\nformat binary_little_endian 1.0\ncomment rigless frame {start_frame + k} "
                  f"at {fps:g} fps\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
                  f"property float z\nelement face {len(F)}\nproperty list uchar int vertex_indices\n"
                  "end_header\n")
        out.write_bytes(header.encode("ascii") + V.astype("<f4").tobytes() + face_block.tobytes())
        written.append(out)
    return written


def export_pc2(path, faces, frames_vertices, fps, start_frame=0.0, sample_rate=1.0):
    """A PointCache2 file (3ds Max's Point Cache 2, Blender's Mesh Cache modifier).

    Layout, little-endian: ``char[12] "POINTCACHE2\\0"``, ``int32`` version 1, ``int32``
    points per sample, ``float32`` start frame, ``float32`` sample rate (frames between
    samples), ``int32`` sample count, then ``float32`` x, y, z per point per sample. The
    format stores no faces (pair it with an OBJ of the same vertex order) and no frame rate:
    ``fps`` is checked but the reading application's scene rate applies.

    Returns
    -------
    list of pathlib.Path
    """
    _, frames, _ = _checked(faces, frames_vertices, fps)
    out = Path(path)
    header = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, frames.shape[1], float(start_frame),
                         float(sample_rate), frames.shape[0])
    out.write_bytes(header + frames.astype("<f4").tobytes())
    return [out]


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

    F, frames, fps = _checked(faces, frames_vertices, fps)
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


def export_gltf(path, faces, frames_vertices, fps, interpolation="LINEAR"):
    """glTF 2.0 with one morph target per frame and an animation of the node's ``weights``.

    The base mesh is frame 0; target ``k`` holds the displacements ``frames[k] - frames[0]``
    and the weights are one-hot at frame ``k`` (time ``k / fps`` seconds). With ``"LINEAR"``
    interpolation a player blends consecutive frames between key times, so playback at any
    rate is smooth (at most two targets are non-zero at once); ``"STEP"`` holds each frame.
    ``.glb`` writes a binary container, ``.gltf`` JSON with the buffer embedded as a data URI.

    Returns
    -------
    list of pathlib.Path
    """
    import pygltflib as gl

    F, frames, fps = _checked(faces, frames_vertices, fps)
    out = Path(path)
    if out.suffix.lower() not in (".glb", ".gltf"):
        raise ExportError(f"a glTF file must end in .glb or .gltf, got '{out.name}'",
                          code="export_format_unsupported")
    if interpolation not in ("LINEAR", "STEP"):
        raise ExportError(f"interpolation must be 'LINEAR' or 'STEP', got {interpolation!r}",
                          code="export_bad_option")
    n_frames = len(frames)
    base = frames[0].astype(np.float32)
    displacements = (frames.astype(np.float32) - base).astype(np.float32)
    times = (np.arange(n_frames) / fps).astype(np.float32)
    weights = np.eye(n_frames, dtype=np.float32)

    doc = gl.GLTF2(scene=0, scenes=[gl.Scene(nodes=[0])], nodes=[gl.Node(mesh=0, name="rigless")])
    blob = bytearray()

    def add(array, kind, target=None, bounds=False):
        """Append ``array`` as a buffer view and an accessor; returns the accessor's index."""
        data = np.ascontiguousarray(array)
        doc.bufferViews.append(gl.BufferView(buffer=0, byteOffset=len(blob), byteLength=data.nbytes,
                                             target=target))
        blob.extend(data.tobytes())
        component = gl.UNSIGNED_INT if data.dtype == np.uint32 else gl.FLOAT
        width = 3 if kind == gl.VEC3 else 1
        flat = data.reshape(-1, width)
        extent = {"min": flat.min(axis=0).tolist(), "max": flat.max(axis=0).tolist()} if bounds else {}
        doc.accessors.append(gl.Accessor(bufferView=len(doc.bufferViews) - 1, componentType=component,
                                         count=len(flat), type=kind, **extent))
        return len(doc.accessors) - 1

    indices = add(F.astype(np.uint32).ravel(), gl.SCALAR, gl.ELEMENT_ARRAY_BUFFER)
    position = add(base, gl.VEC3, gl.ARRAY_BUFFER, bounds=True)
    targets = [gl.Attributes(POSITION=add(d, gl.VEC3, gl.ARRAY_BUFFER, bounds=True)) for d in displacements]
    primitive = gl.Primitive(attributes=gl.Attributes(POSITION=position), indices=indices, targets=targets)
    doc.meshes.append(gl.Mesh(primitives=[primitive], weights=weights[0].tolist(), name="rigless"))
    sampler = gl.AnimationSampler(input=add(times, gl.SCALAR, bounds=True), output=add(weights, gl.SCALAR),
                                  interpolation=interpolation)
    channel = gl.AnimationChannel(sampler=0, target=gl.AnimationChannelTarget(node=0, path="weights"))
    doc.animations.append(gl.Animation(samplers=[sampler], channels=[channel], name="rigless"))
    doc.buffers.append(gl.Buffer(byteLength=len(blob)))
    doc.set_binary_blob(bytes(blob))
    if out.suffix.lower() == ".gltf":
        doc.convert_buffers(gl.BufferFormat.DATAURI)
    doc.save(str(out))
    return [out]


#: Exporter by lower-case file extension.
EXPORTERS = {
    ".obj": export_obj_sequence,
    ".ply": export_ply_sequence,
    ".pc2": export_pc2,
    ".usda": export_usd,
    ".usdc": export_usd,
    ".usd": export_usd,
    ".glb": export_gltf,
    ".gltf": export_gltf,
}


def export(path, faces, frames_vertices, fps, **options):
    """Write an animation with the exporter :data:`EXPORTERS` names for ``path``'s extension.

    Raises
    ------
    ExportError
        ``export_format_unsupported`` for an unknown extension, or any exporter's code.
    """
    ext = Path(path).suffix.lower()
    if ext not in EXPORTERS:
        raise ExportError(f"cannot export '{Path(path).name}': supported extensions are "
                          f"{', '.join(EXPORTERS)}", code="export_format_unsupported")
    return EXPORTERS[ext](path, faces, frames_vertices, fps, **options)


def _text(rows, fmt):
    buffer = io.StringIO()
    np.savetxt(buffer, rows, fmt=fmt)
    return buffer.getvalue()


def _frame_path(path, frame, digits):
    path = Path(path)
    return path.with_name(f"{path.stem}_{frame:0{digits}d}{path.suffix}")


def _checked(faces, frames_vertices, fps):
    """``(F (m,3) int64, frames (N,n,3) float64, fps float)``, or a coded :class:`ExportError`."""
    try:
        frames = np.asarray(frames_vertices, dtype=np.float64)
        F = np.asarray(faces)
        fps = float(fps)
    except (TypeError, ValueError) as exc:
        raise ExportError(f"frames, faces and fps must be numeric: {exc}", code="export_bad_frames") from exc
    if frames.ndim != 3 or frames.shape[2] != 3 or not frames.shape[0] or not frames.shape[1]:
        raise ExportError(f"frames_vertices must have shape (N,n,3) with N, n > 0, got {frames.shape}",
                          code="export_bad_frames")
    if not np.isfinite(frames).all():
        raise ExportError("frames_vertices contain NaN or infinite positions", code="export_bad_frames")
    if (F.ndim != 2 or F.shape[1] != 3 or not len(F) or not np.issubdtype(F.dtype, np.integer)
            or F.min() < 0 or F.max() >= frames.shape[1]):
        raise ExportError(f"faces must be (m,3) integer ids below {frames.shape[1]}, got shape {F.shape}",
                          code="export_bad_faces")
    if not np.isfinite(fps) or fps <= 0:
        raise ExportError(f"fps must be a positive number, got {fps}", code="export_bad_fps")
    return F.astype(np.int64), frames, fps
