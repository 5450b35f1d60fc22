"""Engine-level commands: ``ping``, ``shutdown``, ``scene.*``, and the plugin surface.

``plugin.list`` / ``plugin.reload`` show and reload the engine's plugins
(:mod:`engine.pluginhost`); ``motion`` runs a plugin's motion generator as a job and
``plugin.select`` a plugin's selection tool. Plugin commands themselves are added to the
command table by the plugin host.
"""

import inspect

import numpy as np

import engine
from engine.core import checks
from engine.errors import PluginError
from engine.pluginhost.isolation import run_isolated
from engine.pluginhost.views import EngineView
from engine.server import scenes
from engine.server.commands.job import checked_gait
from engine.server.commands.table import command
from engine.server.filelimits import CheckedReads
from engine.wire.codec import decode_arrays

#: Seconds a plugin selection tool may run.
SELECTION_TIMEOUT = 10.0


@command("ping")
def ping(ctx, args):
    """The engine's version, commands and state; with ``ctx.health``, also its health (``engine``)."""
    out = {"pong": True, "version": engine.__version__, "commands": ctx.commands.names(),
           "state": {"meshes": len(ctx.state.meshes), "recovery": ctx.state.recovery}}
    if ctx.health is not None:
        out["engine"] = ctx.health()
    return out


@command("shutdown")
def shutdown(ctx, args):
    ctx.stopping = True
    return {"stopping": True}


@command("scene.save")
def scene_save(ctx, args):
    names = args["meshes"]
    for name in names or []:
        ctx.state.entry(name)
    path = scenes.save(ctx.state, args["path"], ctx.workspace, names)
    return {"path": ctx.workspace.relative(path), "meshes": names or list(ctx.state.meshes)}


@command("scene.load", mutates=True)
def scene_load(ctx, args):
    path = args["path"]
    return {"path": path, "meshes": scenes.load(ctx.state, path, CheckedReads(ctx.workspace, ctx.limits))}


@command("plugin.list")
def plugin_list(ctx, args):
    return {"plugins": ctx.plugins.list()}


@command("plugin.reload")
def plugin_reload(ctx, args):
    """Re-import changed (and failed) plugins; meshes, poses and jobs are untouched."""
    return {"plugins": ctx.plugins.reload()}


@command("motion")
def motion(ctx, args):
    """A plugin motion generator as a job: ``mesh``, ``generator`` and the generator's options."""
    entry = ctx.state.entry(args["mesh"])
    name = args["generator"]
    owner, generator = ctx.plugins.motion(name)
    given = {k: v for k, v in decode_arrays(args.values).items()
             if k not in ("mesh", "generator", "precision") and v is not None}
    options = checks.options(given, generator, exclude={"deformer", "library", "progress", "cancel"},
                             what=f"motion '{name}'")
    checked_gait(ctx.limits, options, generator, entry.mesh.n_vertices, handles=entry.handles,
                 size=entry.mesh.bbox_diagonal)
    deformer = entry.deformer()
    if options.get("mode") == "pose" and "library" in inspect.signature(generator).parameters:
        options["library"] = entry.library().copy()

    def run(view):
        anim = generator(deformer, progress=view.progress, cancel=view.cancelled, **options)
        out = {"frames": int(anim.frames), "fps": float(anim.fps), "vertices": anim.vertices}
        return {**out, **(anim.facts() if hasattr(anim, "facts") else {})}

    job = ctx.plugins.submit(ctx, "motion", owner, f"motion '{name}'", run, mesh=entry.mesh)
    return {"job": job.id}


@command("plugin.select")
def plugin_select(ctx, args):
    """Vertex ids from a plugin selection tool: ``mesh``, ``tool`` and the tool's parameters."""
    name = args["tool"]
    owner, tool = ctx.plugins.selection(name)
    view = EngineView(ctx).mesh(args["mesh"])
    params = {k: v for k, v in decode_arrays(args.values).items() if k not in ("mesh", "tool", "precision")}
    checks.bind(tool, f"selection '{name}'", (view,), params)
    ids = np.asarray(run_isolated(lambda: tool(view, **params), owner, f"selection '{name}'",
                                  timeout=SELECTION_TIMEOUT))
    if ids.ndim != 1 or (ids.size and (not np.issubdtype(ids.dtype, np.integer) or ids.min() < 0
                                       or ids.max() >= len(view.vertices))):
        raise PluginError(f"plugin '{owner}': selection '{name}' must return vertex ids below "
                          f"{len(view.vertices)}", plugin=owner)
    return {"vertices": np.unique(ids).astype(np.int64)}
