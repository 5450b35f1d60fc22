"""Mesh sequences: one Wavefront OBJ or one binary PLY file per frame, with that frame's normals."""

import numpy as np

from engine.core.geometry.corners import vertex_normals
from engine.core.export.common import START_FRAME, checked_frames, checked_sequence_start, checked_uv, frame_path
from engine.core.geometry.meshio import obj_corners, obj_points, ply_bytes


def export_obj_sequence(path, faces, frames_vertices, fps, start_frame=START_FRAME, digits=4, uv=None,
                        name=None):
    """One Wavefront OBJ per frame: ``walk.obj`` -> ``walk_0001.obj``, ``walk_0002.obj``, ...

    Each file holds float32 positions, that frame's vertex normals (``vn``, area-weighted, see
    :func:`engine.core.geometry.corners.vertex_normals`), the UVs (``vt``) when given, and faces
    ``f v/vt/vn`` (``f v//vn`` without UVs).

    Parameters
    ----------
    path, faces, frames_vertices, fps
        As for :func:`engine.core.export.export`; ``path`` is a name pattern (the frame number
        goes before the extension), and ``fps`` only goes into a comment (OBJ has no timing).
    start_frame : int
        Number of the first file (default :data:`~engine.core.export.common.START_FRAME`), 0 or
        more (``export_bad_start_frame`` otherwise: negative numbers sort backwards by name).
    digits : int
        Zero padding of the frame number.
    uv : (m,3,2) array_like of float, optional
        Texture coordinates per face corner.
    name : str, optional
        Accepted for every writer's shared call; OBJ sequences name nothing.

    Returns
    -------
    list of pathlib.Path
    """
    F, frames, fps = checked_frames(faces, frames_vertices, fps)
    start_frame = checked_sequence_start(start_frame)
    uv = checked_uv(uv, F)
    corners = obj_corners(F, uv, vertex_normals=True)  # the same in every frame
    written = []
    for k, V in enumerate(frames):
        out = frame_path(path, start_frame + k, digits)
        points = obj_points(V.astype(np.float32), vertex_normals(V, F).astype(np.float32))
        out.write_text(f"# rigless frame {start_frame + k} at {fps:g} fps\n" + points + corners)
        written.append(out)
    return written


def export_ply_sequence(path, faces, frames_vertices, fps, start_frame=START_FRAME, digits=4, uv=None,
                        name=None):
    """One binary little-endian PLY per frame (positions, vertex normals, faces), named like
    :func:`export_obj_sequence`.

    PLY stores attributes per vertex only: writing the per-corner ``uv`` would split vertices
    at every seam and break the vertex order other files of the animation share (PC2, the
    rest mesh), so ``uv`` is accepted for the shared call and not written; use OBJ, USD or
    glTF for UVs. ``fps`` is recorded in a header comment. Returns the list of files written.
    """
    F, frames, fps = checked_frames(faces, frames_vertices, fps)
    start_frame = checked_sequence_start(start_frame)
    checked_uv(uv, F)
    written = []
    for k, V in enumerate(frames):
        out = frame_path(path, start_frame + k, digits)
        comment = f"rigless frame {start_frame + k} at {fps:g} fps"
        out.write_bytes(ply_bytes(V, F, vertex_normals(V, F), comment=comment))
        written.append(out)
    return written
