"""Plugins: discovery, the ``register(api)`` hook surface, and fault isolation.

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

import ctypes
import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import logging
import pkgutil
import queue
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.errors import RiglessError

log = logging.getLogger(__name__)

GROUP = "rigless.plugins"
#: Events a plugin can hook with :meth:`Api.on`.
EVENTS = ("after_deform", "after_job")
#: Commands after which ``after_deform`` fires (their result holds the new vertices).
DEFORMING = ("deform", "pose.blend", "drag")
#: Seconds a plugin command may run before its reply is ``plugin_timeout`` (per command).
COMMAND_TIMEOUT = 10.0
#: Seconds an event hook, an import or a ``register`` call may run.
HOOK_TIMEOUT = 5.0
#: Seconds a cancelled plugin job gets to stop by itself before it is interrupted.
CANCEL_GRACE = 0.5


class PluginError(RiglessError):
    """A plugin failed (``plugin_error``), ran too long (``plugin_timeout``) or is invalid (``plugin_invalid``)."""

    code = "plugin_error"


class _Interrupted(BaseException):
    """Raised asynchronously inside abandoned plugin work; a BaseException so ``except Exception`` lets it pass."""


# -- what a plugin declares ---------------------------------------------------------------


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

        ``args`` is an :class:`engine.protocol.Args` (its getters raise the built-ins' coded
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

        It returns an :class:`engine.animation.Animation` (a :class:`~engine.animation.Walk`
        for gaits); the ``motion`` command runs it as a job.
        """
        return self._add(self.motions, name)

    def exporter(self, *extensions):
        """Declare an exporter ``export(path, faces (m,3), frames (N,n,3), fps, **options) -> [paths]``
        for file ``extensions`` (``".usd"``, ...); :func:`engine.export.export` dispatches on them."""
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


# -- what a plugin sees ---------------------------------------------------------------------


def frozen(array):
    """A read-only copy of ``array`` (a plugin writing into it changes nothing in the engine)."""
    out = np.array(array, copy=True)
    out.flags.writeable = False
    return out


def frozen_map(values):
    """``values`` with every array replaced by a read-only copy."""
    return {k: frozen(v) if isinstance(v, np.ndarray) else v for k, v in values.items()}


@dataclass(frozen=True)
class MeshView:
    """A mesh as plugins see it: ``vertices (n,3)`` rest, ``faces (m,3)``, ``deformed (n,3)`` or
    None (the last deformed positions), ``handles {name: ids (k,)}``; all read-only copies."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    deformed: np.ndarray
    handles: dict

    @property
    def edges(self):
        """Unique undirected edges ``(e,2)`` of the faces, smaller id first."""
        F = self.faces
        pairs = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        return np.unique(pairs, axis=0)


class EngineView:
    """Read-only access to the engine for plugin commands: meshes, job results, workspace paths."""

    def __init__(self, ctx, progress=None, cancelled=None):
        self._ctx = ctx
        self._progress = progress
        self._cancelled = cancelled

    def meshes(self):
        """Names of the loaded meshes."""
        return list(self._ctx.state.meshes)

    def mesh(self, name):
        """The :class:`MeshView` of mesh ``name``; ``unknown_mesh`` if there is none."""
        entry = self._ctx.state.entry(name)
        return MeshView(name, frozen(entry.mesh.vertices), frozen(entry.mesh.faces),
                        None if entry.last is None else frozen(entry.last),
                        {h: frozen(handle.vertices) for h, handle in entry.handles.items()})

    def job_result(self, job_id):
        """A finished job's result map, arrays as read-only copies (``job.result``'s errors otherwise)."""
        from engine.commands import dispatch
        from engine.protocol import Args

        return frozen_map(dispatch(self._ctx, "job.result", Args({"job": job_id})))

    def resolve(self, path):
        """``path`` resolved inside the workspace (``path_outside_workspace`` otherwise)."""
        return self._ctx.workspace.resolve(path)

    def progress(self, fraction, frame=None, message=None):
        """Report progress (0..1, optional frame number and message) of a long-running command;
        ignored for the others."""
        if self._progress is not None:
            self._progress(fraction, frame=frame, message=message)

    def cancelled(self):
        """True once the command was cancelled or ran out of time: stop soon."""
        return bool(self._cancelled is not None and self._cancelled())


# -- running plugin code --------------------------------------------------------------------


@contextmanager
def guard(plugin, what):
    """Turn any non-coded exception inside the block into ``plugin_error`` naming ``plugin``."""
    try:
        yield
    except RiglessError:
        raise
    except Exception as exc:
        raise PluginError(f"plugin '{plugin}': {what} raised {type(exc).__name__}: {exc}",
                          plugin=plugin) from exc


def run_isolated(fn, plugin, what, timeout=None, cancelled=None, on_cancel=None):
    """``fn()`` on its own thread, guarded; abandoned (and interrupted) after ``timeout`` seconds
    or :data:`CANCEL_GRACE` seconds after ``cancelled()`` turns true.

    Raises ``plugin_timeout`` on timeout, ``on_cancel()`` (an exception) on cancellation,
    ``plugin_error`` for a plugin exception; coded errors pass through.
    """
    box = {}

    def target():
        try:
            with guard(plugin, what):
                box["value"] = fn()
        except _Interrupted:
            pass
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            box["error"] = exc

    thread = threading.Thread(target=target, name=f"plugin-{plugin}", daemon=True)
    thread.start()
    waited, cancel_seen = 0.0, None
    while thread.is_alive():
        thread.join(0.02)
        waited += 0.02
        if cancelled is not None and cancel_seen is None and cancelled():
            cancel_seen = waited
        if cancel_seen is not None and waited - cancel_seen >= CANCEL_GRACE and thread.is_alive():
            _interrupt(thread)
            raise on_cancel()
        if timeout is not None and waited >= timeout and thread.is_alive():
            _interrupt(thread)
            raise PluginError(f"plugin '{plugin}': {what} ran longer than {timeout:g} s and was abandoned",
                              code="plugin_timeout", plugin=plugin)
    if "error" in box:
        raise box["error"]
    return box.get("value")


def _interrupt(thread):
    """Raise :class:`_Interrupted` inside ``thread`` at its next bytecode (pure-Python loops stop)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread.ident), ctypes.py_object(_Interrupted))


def checked_result(result, plugin, what):
    """``result`` if it is a map the protocol can send, else ``plugin_error``."""
    from clients.python.codec import pack

    if not isinstance(result, dict) or not all(isinstance(k, str) for k in result):
        raise PluginError(f"plugin '{plugin}': {what} must return a map with string keys, "
                          f"got {type(result).__name__}", plugin=plugin)
    try:
        pack(result)
    except (TypeError, ValueError, OverflowError) as exc:
        raise PluginError(f"plugin '{plugin}': {what} returned something the protocol cannot send: {exc}",
                          plugin=plugin) from exc
    return result


# -- discovery and the registry ---------------------------------------------------------------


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
    """Every plugin and what the loaded ones provide.

    The engine has one, :func:`registry`; commands go into :data:`engine.commands.COMMANDS`,
    the rest is looked up here (:meth:`exporter`, :meth:`energy_terms`, :meth:`motion`,
    :meth:`selection`, :meth:`emit`).
    """

    def __init__(self, directories=(), shipped=True, entry_points=True):
        self.directories = [Path(d) for d in directories]
        self.shipped, self.entry_points = shipped, entry_points
        self.plugins = {}
        self.publish = lambda topic, payload: None
        self.ctx = None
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
        from engine.commands import COMMANDS

        for other in self.plugins.values():
            if other is not plugin and other.state == "loaded" and other.name == plugin.name:
                raise PluginError(f"a plugin named '{plugin.name}' is already loaded ({other.source})",
                                  code="plugin_invalid")
        taken = [n for n in api.commands if n in COMMANDS]
        for table in ("energy_terms", "motions", "exporters", "selections"):
            mine = getattr(api, table)
            taken += [n for other in self.plugins.values() if other.api is not None
                      for n in getattr(other.api, table) if n in mine]
        if taken:
            raise PluginError(f"already provided by the engine or another plugin: {sorted(taken)}",
                              code="plugin_invalid")

    def _install(self, plugin):
        from engine.commands import register

        for cmd in plugin.api.commands.values():
            register(cmd.name, self._handler(plugin.name, cmd))

    def _unload(self, plugin):
        from engine.commands import COMMANDS

        if plugin.api is not None:
            for name in plugin.api.commands:
                COMMANDS.pop(name, None)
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

    def submit(self, ctx, kind, plugin, what, fn):
        """Run ``fn(view) -> dict`` as a job of ``kind``; ``job.cancel`` interrupts it if it does not stop."""
        from engine.jobs import JobCancelled

        def work(progress, cancelled):
            view = EngineView(ctx, progress, cancelled)
            return run_isolated(lambda: fn(view), plugin, what, cancelled=cancelled, on_cancel=JobCancelled)

        return ctx.jobs.submit(kind, work)

    def exporter(self, ext):
        """``(plugin name, exporter)`` for lower-case extension ``ext``, or None."""
        for plugin in self._loaded():
            if ext in plugin.api.exporters:
                return plugin.name, plugin.api.exporters[ext]
        return None

    def exporters(self):
        """``{extension: exporter}`` of every loaded plugin."""
        return {ext: fn for p in self._loaded() for ext, fn in p.api.exporters.items()}

    def energy_terms(self, spec):
        """Terms for :meth:`engine.posespace.DragSearch.solve`'s ``extra_terms`` from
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
            try:
                inspect.signature(factory).bind(**params)
            except TypeError as exc:
                raise PluginError(f"energy term '{name}': {exc}", code="bad_energy") from None
            with guard(owner.name, f"energy term '{name}'"):
                term = factory(**params)
            terms.append(_guarded_term(owner.name, name, term))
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


_registry = None


def registry():
    """The engine's :class:`Registry`; on first use it loads the shipped and entry-point plugins."""
    global _registry
    if _registry is None:
        _registry = Registry()
        _registry.reload()
    return _registry


def _guarded_term(plugin, name, term):
    def guarded(points, weights):
        with guard(plugin, f"energy term '{name}'"):
            return term(points, weights)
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
