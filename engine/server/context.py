"""What a command handler may use: the engine's state, jobs, workspace, plugins, limits and events."""

from dataclasses import dataclass, field

#: Largest request frame, bytes (``--max-message``).
MAX_MESSAGE = 256 << 20
#: Largest mesh, vertices (``--max-vertices``).
MAX_VERTICES = 2_000_000
#: Queued plus running jobs (``--max-jobs``).
MAX_JOBS = 4


@dataclass
class Limits:
    """Request limits; exceeding one is a coded error (see ``docs/protocol.md``)."""

    max_message: int = MAX_MESSAGE
    max_vertices: int = MAX_VERTICES
    max_jobs: int = MAX_JOBS


@dataclass
class Context:
    """One engine's parts, handed to every command handler.

    Attributes
    ----------
    state : engine.server.state.State
    jobs : engine.server.jobs.Jobs
    workspace : engine.core.files.Workspace
    publish : callable(topic: str, payload: dict)
        The event sink (thread-safe).
    commands : engine.server.commands.CommandTable
    plugins : engine.pluginhost.registry.Registry
    limits : Limits
    stopping : bool
        Set by ``shutdown``; the request loop ends after the current reply.
    """

    state: object
    jobs: object
    workspace: object
    publish: object
    commands: object = None
    plugins: object = None
    limits: Limits = field(default_factory=Limits)
    stopping: bool = False

    def call(self, cmd, values):
        """Run command ``cmd`` with the plain argument map ``values``; its result map."""
        from engine.server.protocol import Args

        return self.commands.dispatch(self, cmd, Args(values))
