"""Animation export: one function, :func:`export`, that picks a writer by file extension.

Every writer shares one signature, ``export_X(path, faces, frames_vertices, fps,
start_frame=START_FRAME, uv=None, name=None, **options) -> [paths]``, with ``faces``
``(m,3)`` vertex ids, ``frames_vertices`` ``(N,n,3)`` positions in metres (Y up), ``uv``
``(m,3,2)`` texture coordinates per face corner (:attr:`engine.core.geometry.mesh.Mesh.uv`) and
``name`` the mesh's name; a writer whose format cannot hold UVs or names checks and skips them.
Normals are each frame's own (:func:`engine.core.geometry.corners.vertex_normals`). The first frame is
numbered :data:`START_FRAME` (1) everywhere unless ``start_frame`` says otherwise. The
built-in writers are OBJ/PLY sequences, PC2, USD and glTF; a caller (the engine's plugin
host) may pass more in ``exporters``. ``docs/export.md`` describes what each file holds.

The engine's own state goes to and comes back from scene files (:mod:`engine.core.export.scenefile`,
``docs/scenes.md``).

Examples
--------
>>> from engine.core.export import BUILTIN
>>> sorted(BUILTIN)
['.glb', '.gltf', '.obj', '.pc2', '.ply', '.usd', '.usda', '.usdc']
"""

import inspect
from pathlib import Path

from engine.core import checks
from engine.core.export.common import START_FRAME  # noqa: F401  (the one default, for callers)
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
        The file (or, for sequences, the name pattern) to write.
    faces : (m,3) array_like of int
        Triangles as vertex ids.
    frames_vertices : (N,n,3) array_like of float
        Positions per frame, metres, Y up.
    fps : float
        Frames per second.
    exporters : dict of str to callable, optional
        Extra writers by lower-case extension (``".abc"``: ...), consulted before the built-ins.
    **options
        Passed to the writer: ``start_frame``, ``uv``, ``name`` for every writer, and the
        writer's own (``loop``, ``interpolation`` for glTF, ...).

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    ExportError
        ``export_format_unsupported`` for an extension no writer handles, ``export_bad_option``
        for an option the writer does not take (``loop`` for PC2), or the writer's code.
    """
    table = {**BUILTIN, **(exporters or {})}
    ext = Path(path).suffix.lower()
    if ext not in table:
        raise ExportError(f"cannot export '{Path(path).name}': supported extensions are "
                          f"{', '.join(sorted(table))}", code="export_format_unsupported")
    takes = _options(table[ext])
    for name in options if takes is not None else ():
        if isinstance(name, str) and name not in takes:
            where = sorted(e for e, writer in table.items() if name in (_options(writer) or ()))
            raise ExportError(f"'{name}' is no option of the {ext} writer (it takes {sorted(takes) or 'none'})"
                              + (f"; {', '.join(where)} take it" if where else ""), code="export_bad_option")
    checks.bind(table[ext], f"the {ext} writer", (path, faces, frames_vertices, fps), options, error=ExportError,
                code="export_bad_option")
    return table[ext](path, faces, frames_vertices, fps, **options)


def _options(writer):
    """The keyword options a writer takes, its parameters after ``path, faces, frames, fps``; None
    for one that takes any (``**options``)."""
    parameters = list(inspect.signature(writer).parameters.values())
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return {p.name for p in parameters[4:]}
