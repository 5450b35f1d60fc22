"""The command table: every protocol command is a handler registered here by name.

A handler is ``handler(ctx, args) -> dict`` where ``ctx`` is the :class:`Context` and ``args``
an :class:`engine.protocol.Args`; it returns the reply's ``result`` map or raises a
:class:`engine.errors.RiglessError`. Plugins add commands with :func:`register`.
"""

from dataclasses import dataclass, field

from engine.errors import RiglessError

#: Command name -> handler.
COMMANDS = {}
#: Commands that change the engine's state (a ``state`` event follows each success).
MUTATING = set()


def command(name, mutates=False):
    """Decorator registering a handler under ``name``."""
    def decorate(handler):
        register(name, handler, mutates)
        return handler
    return decorate


def register(name, handler, mutates=False):
    """Add (or replace) the handler for ``name``."""
    if not isinstance(name, str) or not name:
        raise RiglessError("a command needs a non-empty string name", code="plugin_invalid")
    COMMANDS[name] = handler
    if mutates:
        MUTATING.add(name)


@dataclass
class Limits:
    """Request limits; exceeding one is a coded error (see ``docs/protocol.md``)."""

    max_message: int = 256 << 20
    max_vertices: int = 2_000_000
    max_jobs: int = 4


@dataclass
class Context:
    """What a handler may use: the state, jobs, workspace, limits and the event sink."""

    state: object
    jobs: object
    workspace: object
    publish: object
    limits: Limits = field(default_factory=Limits)
    stopping: bool = False


def dispatch(ctx, cmd, args):
    """Run ``cmd``; ``unknown_command`` if no handler is registered for it."""
    handler = COMMANDS.get(cmd)
    if handler is None:
        raise RiglessError(f"unknown command '{cmd}'; see `ping` for the list", code="unknown_command")
    return handler(ctx, args)


from engine.commands import batch, job, mesh, pose, system  # noqa: E402,F401  (registration side effect)
