"""What every animation writer shares: its defaults, the checks of frames, faces, fps and UVs, file names."""

from pathlib import Path

import numpy as np

from engine.core import checks
from engine.errors import ExportError

#: The number of the first frame in every writer (USD time code, PC2 header, file numbers,
#: glTF ``extras``), as in Blender and Maya scenes.
START_FRAME = 1
#: The mesh's name in a file (USD prim, glTF node and mesh) when the caller gives none.
MESH_NAME = "Mesh"


def frame_path(path, frame, digits):
    """``walk.obj`` -> ``walk_0007.obj`` for ``frame`` 7 and ``digits`` 4."""
    path = Path(path)
    return path.with_name(f"{path.stem}_{frame:0{digits}d}{path.suffix}")


def checked_sequence_start(start_frame):
    """``start_frame`` as an int, or ``export_bad_start_frame`` if it is negative: a sequence's
    files are read in name order (by importers and ``ls``), where ``_-001`` sorts before ``_-005``."""
    if start_frame < 0:
        raise ExportError(f"a file sequence cannot start at frame {start_frame}: its files are read in name "
                          "order, where negative numbers sort backwards (-1 before -5); start at 0 or later, "
                          "or export USD, glTF or PC2, which keep negative frames",
                          code="export_bad_start_frame", start_frame=int(start_frame))
    return int(start_frame)


def checked_frames(faces, frames_vertices, fps):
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


def checked_uv(uv, faces):
    """``uv`` as ``(m,3,2) float64`` per corner of ``faces`` ``(m,3)``, ``None`` for none, or ``export_bad_uv``."""
    return None if uv is None else checks.array(uv, "uv", (len(faces), 3, 2), ExportError, "export_bad_uv")
