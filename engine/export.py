"""Animation export: dispatch by file extension to the exporters plugins provide.

Exporters live in plugins (the shipped ones in ``plugins/exporters``: OBJ/PLY sequences,
PC2, USD, glTF) and share one signature, ``export_X(path, faces, frames_vertices, fps,
**options) -> [paths]``, with ``faces`` ``(m,3)`` vertex ids and ``frames_vertices``
``(N,n,3)`` positions in metres (Y up). :func:`export` picks one by extension;
:func:`checked_frames` and :func:`frame_path` are the helpers every exporter uses.
"""

from pathlib import Path

import numpy as np

from engine.errors import ExportError

#: Names of the exporters that moved to ``plugins/exporters``, still importable from here.
_MOVED = {"export_obj_sequence": ".obj", "export_ply_sequence": ".ply", "export_pc2": ".pc2",
          "export_usd": ".usd", "export_gltf": ".glb"}


def export(path, faces, frames_vertices, fps, **options):
    """Write an animation with the exporter registered for ``path``'s extension.

    Parameters
    ----------
    path : str or os.PathLike
    faces : (m,3) array_like of int
    frames_vertices : (N,n,3) array_like of float
    fps : float
    **options
        Passed to the exporter (e.g. ``start_frame``).

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    ExportError
        ``export_format_unsupported`` for an extension no plugin exports, or the exporter's code;
        ``plugin_error`` if the exporter itself fails.
    """
    from engine import plugins

    ext = Path(path).suffix.lower()
    found = plugins.registry().exporter(ext)
    if found is None:
        raise ExportError(f"cannot export '{Path(path).name}': supported extensions are "
                          f"{', '.join(sorted(exporters()))}", code="export_format_unsupported")
    owner, exporter = found
    with plugins.guard(owner, f"exporter '{ext}'"):
        return exporter(path, faces, frames_vertices, fps, **options)


def exporters():
    """``{extension: exporter}`` of every loaded plugin."""
    from engine import plugins

    return plugins.registry().exporters()


def __getattr__(name):
    # EXPORTERS and the export_* functions were defined here before they became plugins
    if name == "EXPORTERS":
        return exporters()
    if name in _MOVED and _MOVED[name] in exporters():
        return exporters()[_MOVED[name]]
    raise AttributeError(f"module 'engine.export' has no attribute '{name}'")


def frame_path(path, frame, digits):
    """``walk.obj`` -> ``walk_0007.obj`` for ``frame`` 7 and ``digits`` 4."""
    path = Path(path)
    return path.with_name(f"{path.stem}_{frame:0{digits}d}{path.suffix}")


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
