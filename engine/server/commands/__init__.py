"""The built-in protocol commands, one module per area; :func:`builtin_commands` collects them.

``mesh`` (meshes, handles, ``deform``), ``pose`` (example poses, ``drag``), ``job``
(``animate``, ``walk``, ``render`` and ``job.*``), ``system`` (``ping``, scenes, plugins),
``batch`` and ``review`` (``job.note``, ``job.reviews``). The contract for each is ``docs/protocol.md``.
"""

from engine.server.commands import batch, job, mesh, motion, pose, review, system
from engine.server.commands.table import CommandTable, command

__all__ = ["CommandTable", "builtin_commands", "command"]


def builtin_commands():
    """A new :class:`CommandTable` holding every built-in command."""
    table = CommandTable()
    for module in (mesh, pose, job, motion, system, batch, review):
        table.add_module(module)
    return table
