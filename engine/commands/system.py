"""Engine-level commands: ``ping``, ``shutdown``, ``scene.save`` / ``scene.load``, ``plugin.*``.

A plugin is a ``*.py`` file in the ``--plugins`` directory with a ``register(register)``
function; it calls ``register(name, handler, mutates=False)`` for each command it adds. A
plugin that fails to import or register is reported by ``plugin.list`` and skipped.
"""

import importlib.util
import logging
from pathlib import Path

from engine import scene
from engine.commands import COMMANDS, MUTATING, command, register
from engine.commands.mesh import select

log = logging.getLogger(__name__)

VERSION = "0.1.0"


@command("ping")
def ping(ctx, args):
    return {"pong": True, "version": VERSION, "commands": sorted(COMMANDS),
            "state": {"meshes": len(ctx.state.meshes), "recovery": ctx.state.recovery}}


@command("shutdown")
def shutdown(ctx, args):
    ctx.stopping = True
    return {"stopping": True}


@command("scene.save")
def scene_save(ctx, args):
    names = args.names("meshes", None)
    for name in names or []:
        ctx.state.entry(name)
    path = scene.save(ctx.state, args.str("path"), ctx.workspace, names)
    return {"path": ctx.workspace.relative(path), "meshes": names or list(ctx.state.meshes)}


@command("scene.load", mutates=True)
def scene_load(ctx, args):
    path = args.str("path")
    names = scene.load(ctx.state, path, ctx.workspace, select)
    return {"path": path, "meshes": names}


@command("plugin.list")
def plugin_list(ctx, args):
    return {"plugins": ctx.plugins}


@command("plugin.reload")
def plugin_reload(ctx, args):
    load_plugins(ctx)
    return {"plugins": ctx.plugins}


def load_plugins(ctx):
    """(Re)import every plugin in ``ctx.plugins_dir``, replacing the commands they added before."""
    for info in ctx.plugins:
        for name in info["commands"]:
            COMMANDS.pop(name, None)
            MUTATING.discard(name)
    ctx.plugins = []
    if ctx.plugins_dir is None:
        return
    for path in sorted(Path(ctx.plugins_dir).glob("*.py")):
        if path.name.startswith("_"):
            continue
        before = set(COMMANDS)
        info = {"name": path.stem, "commands": []}
        try:
            spec = importlib.util.spec_from_file_location(f"rigless_plugin_{path.stem}", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            module.register(register)
        except Exception as exc:  # a broken plugin is reported and skipped, never fatal
            log.error("plugin %s failed to load: %s: %s", path.name, type(exc).__name__, exc)
            info["error"] = f"{type(exc).__name__}: {exc}"
        info["commands"] = sorted(set(COMMANDS) - before)
        ctx.plugins.append(info)
