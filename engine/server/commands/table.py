"""The command table of one engine: protocol command names -> handlers.

A handler is ``handler(ctx, args) -> dict`` where ``ctx`` is the engine's
:class:`engine.server.context.Context` and ``args`` an :class:`engine.server.protocol.Args`;
it returns the reply's ``result`` map or raises a :class:`engine.errors.RiglessError`.
:func:`command` only marks a function; a :class:`CommandTable` collects the marked
functions of the modules it is given (:meth:`CommandTable.add_module`), and the plugin host
adds and removes plugin commands on the table it was handed. A command declared in
:mod:`engine.wire.commands` has its request read through the declaration before its handler
runs (:meth:`engine.server.protocol.Args.read`), so the handler takes ``args[name]`` checked.
"""

from engine.errors import RiglessError
from engine.server.protocol import Args
from engine.wire.commands import COMMANDS


def command(name, mutates=False):
    """Mark a handler as protocol command ``name``; ``mutates`` if it changes the engine's state."""
    def mark(handler):
        handler.command_name, handler.mutates = name, mutates
        return handler
    return mark


class CommandTable:
    """Handlers by command name, and which of them change the state (a ``state`` event follows)."""

    def __init__(self):
        self.handlers = {}
        self.mutating = set()
        self.declared = {}

    def add(self, name, handler, mutates=False, declared=None):
        """Add (or replace) the handler for ``name``, whose requests are read through
        ``declared`` (an :class:`engine.wire.declare.Command`) when it is given."""
        if not isinstance(name, str) or not name:
            raise RiglessError("a command needs a non-empty string name", code="plugin_invalid")
        self.handlers[name] = handler
        self.mutating.discard(name)
        self.declared.pop(name, None)
        if mutates:
            self.mutating.add(name)
        if declared is not None:
            self.declared[name] = declared

    def add_module(self, module):
        """Add every handler of ``module`` marked with :func:`command`."""
        for handler in vars(module).values():
            if callable(handler) and hasattr(handler, "command_name"):
                self.add(handler.command_name, handler, handler.mutates, COMMANDS.get(handler.command_name))

    def remove(self, name):
        self.handlers.pop(name, None)
        self.mutating.discard(name)
        self.declared.pop(name, None)

    def names(self):
        return sorted(self.handlers)

    def __contains__(self, name):
        return name in self.handlers

    def dispatch(self, ctx, cmd, args):
        """Run ``cmd``; ``unknown_command`` if no handler is registered for it."""
        handler = self.handlers.get(cmd)
        if handler is None:
            raise RiglessError(f"unknown command '{cmd}'; see `ping` for the list", code="unknown_command")
        declared = self.declared.get(cmd)
        return handler(ctx, args if declared is None else Args.read(declared, args.values))
