"""Animation export: one function, :func:`export`, that picks a writer by file extension.

Every writer shares one signature, ``export_X(path, faces, frames_vertices, fps, **options)
-> [paths]``, with ``faces`` ``(m,3)`` vertex ids and ``frames_vertices`` ``(N,n,3)``
positions in metres (Y up). The built-in writers are OBJ/PLY sequences, PC2, USD and glTF;
a caller (the engine's plugin host) may pass more in ``exporters``.

Examples
--------
>>> from engine.core.export import BUILTIN
>>> sorted(BUILTIN)
['.glb', '.gltf', '.obj', '.pc2', '.ply', '.usd', '.usda', '.usdc']
"""

from pathlib import Path

from engine.core.export.gltf import export_gltf
from engine.core.export.pc2 import export_pc2
from engine.core.export.sequences import export_obj_sequence, export_ply_sequence
from engine.core.export.usd import export_usd
from engine.errors import ExportError

#: The writers that ship with the core, by lower-case extension.
BUILTIN = {".obj": export_obj_sequence, ".ply": export_ply_sequence, ".pc2": export_pc2,
           ".usd": export_usd, ".usda": export_usd, ".usdc": export_usd,
           ".glb": export_gltf, ".gltf": export_gltf}


def export(path, faces, frames_vertices, fps, exporters=None, **options):
    """Write an animation with the writer for ``path``'s extension.

    Parameters
    ----------
    path : str or os.PathLike
    faces : (m,3) array_like of int
    frames_vertices : (N,n,3) array_like of float
    fps : float
    exporters : dict of str to callable, optional
        Extra writers by lower-case extension (``".abc"``: ...), consulted before the built-ins.
    **options
        Passed to the writer (e.g. ``start_frame``).

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    ExportError
        ``export_format_unsupported`` for an extension no writer handles, or the writer's code.
    """
    table = {**BUILTIN, **(exporters or {})}
    ext = Path(path).suffix.lower()
    if ext not in table:
        raise ExportError(f"cannot export '{Path(path).name}': supported extensions are "
                          f"{', '.join(sorted(table))}", code="export_format_unsupported")
    return table[ext](path, faces, frames_vertices, fps, **options)
