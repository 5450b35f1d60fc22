"""The plugin registry of one engine: discovery, loading and unloading, and lookups.

A plugin is a Python module or package with a ``register(api)`` function and, optionally,
``NAME`` and ``VERSION`` strings (defaults: the module's name and ``"0"``). ``register``
declares what the plugin provides through the :class:`Api` decorators::

    NAME, VERSION = "hello", "1.0"

    def register(api):
        @api.command("hello.say")
        def say(engine, args):              # engine: a read-only EngineView, args: protocol.Args
            return {"text": f"hello {args.str('who', 'world')}"}

Plugins are found, in this order, in the shipped :mod:`plugins` package (each top-level
module or package in it), in the ``rigless.plugins`` entry-point group, and in the
directories given to ``rigless serve --plugins DIR`` (each ``*.py`` file and each package
directory not starting with ``_``); never from a path a client sends. A plugin that fails to
import or register, or declares something already taken, is marked ``failed`` with its error
and skipped. What plugins run is isolated (see ``docs/plugins.md``): every exception becomes
a coded ``plugin_error``, commands and hooks run on their own thread under a time limit,
long-running commands are jobs that ``job.cancel`` stops, and plugins only ever see copies
of engine state, so a plugin can neither crash the engine nor corrupt its state.
"""

import hashlib
import importlib
import importlib.metadata
import importlib.util
import logging
import pkgutil
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from engine.core import checks
from engine.errors import Cancelled, PluginError, RiglessError
from engine.pluginhost.api import EVENTS, Api
from engine.pluginhost.isolation import checked_result, guard, run_isolated
from engine.pluginhost.views import EngineView

log = logging.getLogger(__name__)

GROUP = "rigless.plugins"
#: Commands after which ``after_deform`` fires (their result holds the new vertices).
DEFORMING = ("deform", "pose.blend", "drag")
#: Seconds an event hook, an import or a ``register`` call may run.
HOOK_TIMEOUT = 5.0


@dataclass
class Plugin:
    """One discovered plugin and its state (``loaded`` or ``failed``)."""

    key: str
    source: str
    load: object = field(repr=False)
    files: list = field(default_factory=list, repr=False)
    name: str = None
    version: str = None
    state: str = "failed"
    error: str = None
    last_error: str = None
    api: Api = field(default=None, repr=False)
    fingerprint: str = None
    modules: tuple = ()

    def info(self):
        """The ``plugin.list`` entry."""
        out = {"name": self.name, "version": self.version, "state": self.state, "source": self.source,
               "commands": sorted(self.api.commands) if self.api else [],
               "provides": self.api.provides() if self.api else {}}
        if self.error:
            out["error"] = self.error
        if self.last_error:
            out["last_error"] = self.last_error
        return out


class Registry:
    """Every plugin of one engine and what the loaded ones provide.

    Parameters
    ----------
    commands : engine.server.commands.CommandTable, optional
        The engine's command table: plugin commands are added to it (and removed on unload),
        and a plugin may not take a name already in it. ``None`` (a registry outside an
        engine) loads them without installing their commands.
    directories : iterable of path
        Plugin directories (``rigless serve --plugins``).
    shipped, entry_points : bool
        Also load the shipped :mod:`plugins` package and the ``rigless.plugins`` entry points.
    publish : callable(topic, payload), optional
        Where load failures and hook errors are reported (the engine's event socket).

    Everything else is looked up here (:meth:`exporters`, :meth:`energy_terms`,
    :meth:`motion`, :meth:`selection`, :meth:`emit`). Call :meth:`reload` to load.
    """

    def __init__(self, commands=None, directories=(), shipped=True, entry_points=True, publish=None):
        self.commands = commands
        self.directories = [Path(d) for d in directories]
        self.shipped, self.entry_points = shipped, entry_points
        self.plugins = {}
        self.publish = publish or (lambda topic, payload: None)
        self._lock = threading.RLock()
        self._hooks = None

    # discovery

    def reload(self, directories=None):
        """(Re)load: new plugins are loaded, changed or failed ones re-imported, vanished ones
        dropped; unchanged loaded plugins are kept as they are. Returns :meth:`list`."""
        with self._lock:
            if directories is not None:
                self.directories = [Path(d) for d in directories]
            found = {p.key: p for p in self._discover()}
            for key in [k for k in self.plugins if k not in found]:
                self._unload(self.plugins.pop(key))
            for key, fresh in found.items():
                old = self.plugins.get(key)
                fresh.fingerprint = _fingerprint(fresh.files)
                if old is not None and old.state == "loaded" and old.fingerprint == fresh.fingerprint:
                    continue
                if old is not None:
                    self._unload(old)
                self.plugins[key] = fresh
                self._load(fresh)
            return self.list()

    def list(self):
        """``plugin.list`` entries, in load order."""
        return [p.info() for p in self.plugins.values()]

    def _discover(self):
        if self.shipped:
            import plugins as shipped

            for m in sorted(pkgutil.iter_modules(shipped.__path__), key=lambda m: m.name):
                if not m.name.startswith("_"):
                    yield _module_plugin(f"plugins.{m.name}", "shipped")
        if self.entry_points:
            for ep in sorted(importlib.metadata.entry_points(group=GROUP), key=lambda e: e.name):
                yield _entry_point_plugin(ep)
        for directory in self.directories:
            for path in sorted(directory.iterdir()) if directory.is_dir() else []:
                if path.name.startswith(("_", ".")):
                    continue
                if path.suffix == ".py" or (path / "__init__.py").is_file():
                    yield _file_plugin(path)

    def _load(self, plugin):
        try:
            module = run_isolated(plugin.load, plugin.key, "import", timeout=HOOK_TIMEOUT)
            plugin.modules = _own_modules(module)
            plugin.name = str(getattr(module, "NAME", plugin.name))
            plugin.version = str(getattr(module, "VERSION", "0"))
            register = getattr(module, "register", None)
            if not callable(register):
                raise PluginError("the plugin has no register(api) function", code="plugin_invalid")
            api = Api(plugin.name)
            run_isolated(lambda: register(api), plugin.name, "register", timeout=HOOK_TIMEOUT)
            self._check_free(plugin, api)
        except Exception as exc:  # a broken plugin is reported and skipped, never fatal
            plugin.state, plugin.error = "failed", _describe(exc)
            log.error("plugin %s (%s) failed to load: %s", plugin.name, plugin.key, plugin.error)
            self.publish("plugin", {"plugin": plugin.name, "code": "plugin_error", "message": plugin.error})
            _forget(plugin.modules)
            return
        plugin.api, plugin.state, plugin.error = api, "loaded", None
        self._install(plugin)
        log.info("plugin %s %s loaded (%s)", plugin.name, plugin.version, plugin.source)

    def _check_free(self, plugin, api):
        for other in self.plugins.values():
            if other is not plugin and other.state == "loaded" and other.name == plugin.name:
                raise PluginError(f"a plugin named '{plugin.name}' is already loaded ({other.source})",
                                  code="plugin_invalid")
        taken = [n for n in api.commands if self.commands is not None and n in self.commands]
        for table in ("energy_terms", "motions", "exporters", "selections"):
            mine = getattr(api, table)
            taken += [n for other in self.plugins.values() if other.api is not None
                      for n in getattr(other.api, table) if n in mine]
        if taken:
            raise PluginError(f"already provided by the engine or another plugin: {sorted(taken)}",
                              code="plugin_invalid")

    def _install(self, plugin):
        for cmd in plugin.api.commands.values():
            if self.commands is not None:
                self.commands.add(cmd.name, self._handler(plugin.name, cmd))

    def _unload(self, plugin):
        if plugin.api is not None and self.commands is not None:
            for name in plugin.api.commands:
                self.commands.remove(name)
        plugin.api, plugin.state = None, "failed"
        _forget(plugin.modules)

    # what the engine calls

    def _handler(self, plugin, cmd):
        """The engine-side handler of a plugin command: isolated, timed or run as a job."""
        def handler(ctx, args):
            what = f"command '{cmd.name}'"
            if not cmd.long_running:
                deadline = time.monotonic() + cmd.timeout
                view = EngineView(ctx, cancelled=lambda: time.monotonic() > deadline)
                result = run_isolated(lambda: cmd.handler(view, args), plugin, what, timeout=cmd.timeout)
                return checked_result(result, plugin, what)
            return {"job": self.submit(ctx, cmd.name, plugin, what,
                                       lambda view: checked_result(cmd.handler(view, args), plugin, what)).id}
        handler.__doc__ = cmd.handler.__doc__
        return handler

    def submit(self, ctx, kind, plugin, what, fn, mesh=None):
        """Run ``fn(view) -> dict`` as a job of ``kind``; ``job.cancel`` interrupts it if it does not stop.

        ``mesh`` (the :class:`~engine.core.geometry.mesh.Mesh` a motion deforms) goes with the job, so its
        frames can be exported and rendered like a walk's."""
        def work(progress, cancelled):
            view = EngineView(ctx, progress, cancelled)
            return run_isolated(lambda: fn(view), plugin, what, cancelled=cancelled,
                                on_cancel=lambda: Cancelled(f"{what} was cancelled"))

        return ctx.jobs.submit(kind, work, mesh)

    def exporters(self):
        """``{extension: exporter}`` of every loaded plugin, each guarded (``plugin_error``), for
        :func:`engine.core.export.export`'s ``exporters``."""
        return {ext: _guarded(p.name, f"exporter '{ext}'", fn)
                for p in self._loaded() for ext, fn in p.api.exporters.items()}

    def energy_terms(self, spec):
        """Terms for :meth:`engine.core.poses.posespace.DragSearch.solve`'s ``extra_terms`` from
        ``{term name: params map}``; each is guarded (``plugin_error``). ``bad_energy`` for
        an unknown name or parameters the factory refuses."""
        terms = []
        for name, params in spec.items():
            owner = next((p for p in self._loaded() if name in p.api.energy_terms), None)
            if owner is None:
                raise PluginError(f"no plugin provides energy term '{name}'", code="bad_energy")
            if not isinstance(params, dict):
                raise PluginError(f"energy term '{name}' takes a map of parameters", code="bad_energy")
            factory = owner.api.energy_terms[name]
            checks.bind(factory, f"energy term '{name}'", kwargs=params, error=PluginError, code="bad_energy")
            with guard(owner.name, f"energy term '{name}'"):
                term = factory(**params)
            terms.append(_guarded(owner.name, f"energy term '{name}'", term))
        return terms

    def motion(self, name):
        """``(plugin name, generator)`` of motion ``name``; ``unknown_motion`` if none."""
        return self._find("motions", name, "motion")

    def selection(self, name):
        """``(plugin name, tool)`` of selection tool ``name``; ``unknown_selection`` if none."""
        return self._find("selections", name, "selection")

    def emit(self, event, payload):
        """Queue ``hook(payload)`` for every hook of ``event``; never blocks, never raises."""
        hooks = [(p, fn) for p in self._loaded() for fn in p.api.hooks[event]]
        if not hooks:
            return
        if self._hooks is None:
            self._hooks = queue.SimpleQueue()
            threading.Thread(target=self._run_hooks, name="plugin-hooks", daemon=True).start()
        for plugin, fn in hooks:
            self._hooks.put((plugin, event, fn, payload))

    def wants(self, event):
        """True if some loaded plugin hooks ``event`` (so callers copy payloads only when needed)."""
        return any(p.api.hooks[event] for p in self._loaded())

    def _run_hooks(self):
        while True:
            plugin, event, fn, payload = self._hooks.get()
            try:
                run_isolated(lambda: fn(payload), plugin.name, f"hook '{event}'", timeout=HOOK_TIMEOUT)
            except RiglessError as exc:
                plugin.last_error = exc.message
                log.error("%s", exc.message)
                self.publish("plugin", {"plugin": plugin.name, "code": exc.code, "message": exc.message,
                                        "hook": event})

    def _find(self, table, name, what):
        for plugin in self._loaded():
            if name in getattr(plugin.api, table):
                return plugin.name, getattr(plugin.api, table)[name]
        known = sorted(n for p in self._loaded() for n in getattr(p.api, table))
        raise PluginError(f"no plugin provides {what} '{name}'; available: {known}", code=f"unknown_{what}")

    def _loaded(self):
        return [p for p in list(self.plugins.values()) if p.state == "loaded" and p.api is not None]


def _guarded(plugin, what, fn):
    """``fn`` with every non-coded exception turned into ``plugin_error`` naming ``plugin``."""
    def guarded(*args, **kwargs):
        with guard(plugin, what):
            return fn(*args, **kwargs)
    return guarded


# -- importing ----------------------------------------------------------------------------------


def _module_plugin(module_name, source):
    spec = importlib.util.find_spec(module_name)
    return Plugin(module_name, source, lambda: importlib.import_module(module_name),
                  files=_source_files(spec), name=module_name.rsplit(".", 1)[-1])


def _entry_point_plugin(ep):
    try:
        files = _source_files(importlib.util.find_spec(ep.module))
    except (ImportError, ValueError):
        files = []
    return Plugin(f"entry point {ep.name} = {ep.value}", "entry_point",
                  lambda: importlib.import_module(ep.module), files=files, name=ep.name)


def _file_plugin(path):
    package = path.is_dir()
    module_name = f"rigless_plugin_{hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:8]}_{path.stem}"

    def load():
        init = path / "__init__.py" if package else path
        spec = importlib.util.spec_from_file_location(
            module_name, init, submodule_search_locations=[str(path)] if package else None)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module  # so a package's relative imports resolve
        try:
            spec.loader.exec_module(module)
        except BaseException:
            _forget([module_name])
            raise
        return module

    files = sorted(path.rglob("*.py")) if package else [path]
    return Plugin(str(path), "directory", load, files=files, name=path.stem)


def _source_files(spec):
    if spec is None or spec.origin is None:
        return []
    if spec.submodule_search_locations:
        return sorted(p for loc in spec.submodule_search_locations for p in Path(loc).rglob("*.py"))
    return [Path(spec.origin)]


def _fingerprint(files):
    digest = hashlib.sha1()
    for path in files:
        digest.update(str(path).encode())
        try:
            digest.update(Path(path).read_bytes())
        except OSError:
            digest.update(b"<missing>")
    return digest.hexdigest()


def _own_modules(module):
    prefix = module.__name__
    return tuple(n for n in list(sys.modules) if n == prefix or n.startswith(prefix + "."))


def _forget(names):
    """Drop modules (and their submodules) from ``sys.modules`` so the next import re-executes them."""
    for name in list(sys.modules):
        if any(name == n or name.startswith(n + ".") for n in names):
            del sys.modules[name]


def _describe(exc):
    if isinstance(exc, RiglessError):
        return exc.message
    return f"{type(exc).__name__}: {exc}"
