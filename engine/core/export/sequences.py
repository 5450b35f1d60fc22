"""Mesh sequences: one Wavefront OBJ or one binary PLY file per frame."""

import io

import numpy as np

from engine.core.export.common import checked_frames, frame_path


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
    F, frames, fps = checked_frames(faces, frames_vertices, fps)
    face_lines = _text(F + 1, "f %d %d %d")
    written = []
    for k, V in enumerate(frames):
        out = frame_path(path, start_frame + k, digits)
        # 9 significant digits round-trip a float32 exactly
        vertex_lines = _text(V.astype(np.float32), "v %.9g %.9g %.9g")
        out.write_text(f"# rigless frame {start_frame + k} at {fps:g} fps\n" + vertex_lines + face_lines)
        written.append(out)
    return written


def export_ply_sequence(path, faces, frames_vertices, fps, start_frame=1, digits=4):
    """One binary little-endian PLY per frame, named like :func:`export_obj_sequence`.

    ``fps`` is recorded in a header comment. Returns the list of files written.
    """
    F, frames, fps = checked_frames(faces, frames_vertices, fps)
    face_block = np.empty(len(F), dtype=[("n", "u1"), ("ids", "<i4", (3,))])
    face_block["n"] = 3
    face_block["ids"] = F
    written = []
    for k, V in enumerate(frames):
        out = frame_path(path, start_frame + k, digits)
        header = (f"ply\nformat binary_little_endian 1.0\ncomment rigless frame {start_frame + k} "
                  f"at {fps:g} fps\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
                  f"property float z\nelement face {len(F)}\nproperty list uchar int vertex_indices\n"
                  "end_header\n")
        out.write_bytes(header.encode("ascii") + V.astype("<f4").tobytes() + face_block.tobytes())
        written.append(out)
    return written


def _text(rows, fmt):
    buffer = io.StringIO()
    np.savetxt(buffer, rows, fmt=fmt)
    return buffer.getvalue()
