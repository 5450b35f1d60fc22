"""Engine-level commands: ``ping``, ``shutdown``, ``scene.*``, and the plugin surface.

``plugin.list`` / ``plugin.reload`` show and reload the plugins of :mod:`engine.plugins`;
``motion`` runs a plugin's motion generator as a job and ``plugin.select`` a plugin's
selection tool. Plugin commands themselves are registered by the plugin registry.
"""

import inspect

import numpy as np

from clients.python.codec import decode_arrays

from engine import plugins, scene
from engine.commands import COMMANDS, command
from engine.commands.mesh import select
from engine.errors import ArgumentError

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
    return {"plugins": plugins.registry().list()}


@command("plugin.reload")
def plugin_reload(ctx, args):
    """Re-import changed (and failed) plugins; meshes, poses and jobs are untouched."""
    return {"plugins": plugins.registry().reload()}


@command("motion")
def motion(ctx, args):
    """A plugin motion generator as a job: ``mesh``, ``generator`` and the generator's options."""
    entry = ctx.state.entry(args.str("mesh"))
    owner, generator = plugins.registry().motion(args.str("generator"))
    options = {k: v for k, v in decode_arrays(args.values).items() if k not in ("mesh", "generator", "precision")}
    accepted = set(inspect.signature(generator).parameters) - {"deformer", "library", "progress", "cancel"}
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise ArgumentError(f"motion '{args.str('generator')}' does not take {unknown}; it takes {sorted(accepted)}")
    deformer = entry.deformer()
    if options.get("mode") == "pose" and "library" in inspect.signature(generator).parameters:
        options["library"] = entry.library()

    def run(view):
        anim = generator(deformer, progress=view.progress, cancel=view.cancelled, **options)
        out = {"frames": int(anim.frames), "fps": float(anim.fps), "vertices": anim.vertices}
        for fact in ("max_foot_slide", "max_foot_error"):
            if hasattr(anim, fact):
                out[fact] = float(getattr(anim, fact))
        return out

    job = plugins.registry().submit(ctx, "motion", owner, f"motion '{args.str('generator')}'", run)
    return {"job": job.id}


@command("plugin.select")
def plugin_select(ctx, args):
    """Vertex ids from a plugin selection tool: ``mesh``, ``tool`` and the tool's parameters."""
    name = args.str("tool")
    owner, tool = plugins.registry().selection(name)
    view = plugins.EngineView(ctx).mesh(args.str("mesh"))
    params = {k: v for k, v in decode_arrays(args.values).items() if k not in ("mesh", "tool", "precision")}
    try:
        inspect.signature(tool).bind(view, **params)
    except TypeError as exc:
        raise ArgumentError(f"selection '{name}': {exc}") from None
    ids = plugins.run_isolated(lambda: tool(view, **params), owner, f"selection '{name}'",
                               timeout=plugins.COMMAND_TIMEOUT)
    ids = np.asarray(ids)
    if ids.ndim != 1 or (ids.size and (not np.issubdtype(ids.dtype, np.integer) or ids.min() < 0
                                       or ids.max() >= len(view.vertices))):
        raise plugins.PluginError(f"plugin '{owner}': selection '{name}' must return vertex ids below "
                                  f"{len(view.vertices)}", plugin=owner)
    return {"vertices": np.unique(ids).astype(np.int64)}
