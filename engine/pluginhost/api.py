"""What a plugin declares: the :class:`Api` its ``register(api)`` function receives.

A plugin is a Python module or package with a ``register(api)`` function and, optionally,
``NAME`` and ``VERSION`` strings. ``register`` declares commands, drag-search energy terms,
motion generators, exporters, selection tools and event hooks through the decorators below;
:mod:`engine.pluginhost.registry` installs them. See ``docs/plugins.md``.
"""

from dataclasses import dataclass

from engine.errors import PluginError

#: Events a plugin can hook with :meth:`Api.on`.
EVENTS = ("after_deform", "after_job")
#: Seconds a plugin command may run before its reply is ``plugin_timeout`` (per command).
COMMAND_TIMEOUT = 10.0


@dataclass
class Command:
    """A plugin command: ``handler(engine: EngineView, args: Args) -> dict``."""

    name: str
    handler: object
    long_running: bool = False
    timeout: float = COMMAND_TIMEOUT


class Api:
    """The object ``register(api)`` receives; each decorator declares one contribution.

    Nothing takes effect until ``register`` returns without error, so a plugin that fails
    half-way leaves no trace.
    """

    def __init__(self, plugin):
        self.plugin = plugin
        self.commands = {}
        self.energy_terms = {}
        self.motions = {}
        self.exporters = {}
        self.selections = {}
        self.hooks = {event: [] for event in EVENTS}

    def command(self, name, long_running=False, timeout=COMMAND_TIMEOUT):
        """Declare engine command ``name``: ``handler(engine, args) -> dict`` (the reply's result).

        ``args`` is an :class:`engine.server.protocol.Args` (its getters raise the built-ins' coded
        errors); raise :class:`engine.errors.RiglessError` subclasses for your own codes. A
        ``long_running`` command replies ``{"job": id}`` at once and runs as a job
        (``engine.progress`` / ``engine.cancelled`` report and poll); any other gets
        ``plugin_timeout`` after ``timeout`` seconds.
        """
        if not isinstance(name, str) or not name or not (isinstance(timeout, (int, float)) and timeout > 0):
            raise PluginError(f"command name must be a non-empty string and timeout positive, got {name!r}",
                              code="plugin_invalid")
        return self._add(self.commands, name, lambda fn: Command(name, fn, long_running, timeout))

    def __call__(self, name, handler):
        """``api(name, handler)``: the first plugin API (``register(register)``), kept so plugins
        written for it still load; the same as ``api.command(name)(handler)``."""
        self.command(name)(handler)

    def energy_term(self, name):
        """Declare a drag-search term factory: ``factory(**params) -> term``.

        ``term(points (m,c,3), weights (m,P)) -> (m,)`` gets a batch of ``m`` candidate
        weight vectors (columns in the search's blend order) and where each moves the ``c``
        constrained points; it returns each candidate's extra energy (>= 0, finite).
        """
        return self._add(self.energy_terms, name)

    def motion(self, name):
        """Declare a motion generator: ``generator(deformer, progress=None, cancel=None, **options)``.

        It returns an :class:`engine.core.motion.animation.Animation` (a :class:`~engine.core.motion.animation.Walk`
        for gaits); the ``motion`` command runs it as a job.
        """
        return self._add(self.motions, name)

    def exporter(self, *extensions):
        """Declare an exporter ``export(path, faces (m,3), frames (N,n,3), fps, **options) -> [paths]``
        for file ``extensions`` (``".usd"``, ...); :func:`engine.core.export.export` dispatches on them."""
        def decorate(fn):
            for ext in extensions:
                self._add(self.exporters, ext.lower())(fn)
            return fn
        return decorate

    def selection(self, name):
        """Declare a selection tool ``tool(mesh: MeshView, **params) -> ids (k,)`` for ``plugin.select``."""
        return self._add(self.selections, name)

    def on(self, event):
        """Hook ``event`` (one of :data:`EVENTS`): ``hook(event: dict)``, run off the request loop.

        ``after_deform`` payloads are ``{"cmd", "mesh", "vertices" (n,3)}``, ``after_job``
        ones ``{"job": status map, "result": map or None}``; new fields may be added.
        """
        if event not in EVENTS:
            raise PluginError(f"unknown event '{event}'; events are {EVENTS}", code="plugin_invalid")

        def decorate(fn):
            self.hooks[event].append(fn)
            return fn
        return decorate

    def provides(self):
        """Plain-data summary for ``plugin.list``."""
        out = {"commands": sorted(self.commands), "energy_terms": sorted(self.energy_terms),
               "motions": sorted(self.motions), "exporters": sorted(self.exporters),
               "selections": sorted(self.selections),
               "hooks": sorted(e for e, fns in self.hooks.items() if fns)}
        return {k: v for k, v in out.items() if v}

    def _add(self, table, name, wrap=lambda fn: fn):
        if not isinstance(name, str) or not name:
            raise PluginError(f"a contribution needs a non-empty string name, got {name!r}", code="plugin_invalid")
        if name in table:
            raise PluginError(f"'{name}' is declared twice", code="plugin_invalid")

        def decorate(fn):
            table[name] = wrap(fn)
            return fn
        return decorate
