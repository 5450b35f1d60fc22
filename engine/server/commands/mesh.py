"""Commands on meshes, handles and plain deformation: ``mesh.*``, ``handle.*``, ``deform``."""

from engine.wire.codec import decode_arrays
from engine.core.rigging import brush, selection
from engine.core import checks
from engine.server.commands.quality import interactive, live_deform
from engine.server.commands.table import command
from engine.errors import HandleError, MeshError, RiglessError
from engine.core.geometry.mesh import Mesh
from engine.server.filelimits import checked_mesh_file
from engine.server.state import mesh_op


@command("mesh.load", mutates=True)
def mesh_load(ctx, args):
    name, path = args["mesh"], ctx.workspace.resolve(args["path"])
    checked_mesh_file(path, ctx.limits.max_file_bytes, ctx.limits.max_vertices, ctx.workspace.resolve)
    mesh = Mesh.load(path, name=name, pose=args["pose"])
    _check_vertices(ctx, mesh.vertices)
    return _put_mesh(ctx, args, name, mesh, source=ctx.workspace.relative(path))


@command("mesh.upload", mutates=True)
def mesh_upload(ctx, args):
    name, vertices = args["mesh"], args["vertices"]
    _check_vertices(ctx, vertices)
    return _put_mesh(ctx, args, name, Mesh(vertices, args["faces"], name=name))


@command("mesh.get")
def mesh_get(ctx, args):
    entry = ctx.state.entry(args["mesh"])
    deformed = args["deformed"] and entry.last is not None
    return {"vertices": entry.last if deformed else entry.mesh.vertices, "faces": entry.mesh.faces}


@command("mesh.list")
def mesh_list(ctx, args):
    return {"meshes": [{"mesh": name, "vertices": e.mesh.n_vertices, "faces": len(e.mesh.faces),
                        "handles": list(e.handles), "poses": e.poses.names if e.poses else [],
                        "source": e.source}
                       for name, e in ctx.state.meshes.items()]}


@command("mesh.delete", mutates=True)
def mesh_delete(ctx, args):
    name = args["mesh"]
    ctx.state.commit({"op": "mesh.delete", "mesh": name})
    return {"mesh": name}


@command("handle.set", mutates=True)
def handle_set(ctx, args):
    entry = ctx.state.entry(args["mesh"])
    name = args["handle"]
    ids = args["vertices"]
    spec = {"name": name, "vertices": ids.tolist()}
    if "weights" in args:
        spec["weights"] = args.array("weights", (len(ids),)).tolist()  # as many as the vertices
    if "center" in args:
        spec["center"] = args["center"].tolist()
    if "parent" in args:
        spec["parent"] = args["parent"]
    _check_ids(ids, entry.mesh.n_vertices, "vertices")
    ctx.state.commit({"op": "handle.put", "mesh": args["mesh"], "handle": spec})
    return {"handle": name, "vertices": len(ids)}


@command("handle.select")
def handle_select(ctx, args):
    return {"vertices": select(ctx.state.entry(args["mesh"]).mesh, args)}


@command("handle.list")
def handle_list(ctx, args):
    entry = ctx.state.entry(args["mesh"])
    centers = entry.centers
    return {"handles": [{"handle": name, "vertices": len(h.vertices), "center": centers[name]}
                        for name, h in entry.handles.items()]}


@command("handle.get")
def handle_get(ctx, args):
    """One handle whole: its vertex ids, rigidity weights, rest rotation centre and parent (or ``None``)."""
    entry = ctx.state.entry(args["mesh"])
    name = args["handle"]
    handle = entry.handles.get(name)
    if handle is None:
        raise HandleError(f"mesh '{args['mesh']}' has no handle '{name}'", code="unknown_handle")
    return {"handle": name, "vertices": handle.vertices, "weights": handle.weights, "center": entry.centers[name],
            "parent": handle.parent}


@command("handle.delete", mutates=True)
def handle_delete(ctx, args):
    name = args["handle"]
    ctx.state.commit({"op": "handle.delete", "mesh": args["mesh"], "handle": name})
    return {"handle": name}


@command("deform")
def deform(ctx, args):
    entry = ctx.state.entry(args["mesh"])
    transforms = args["transforms"]
    P, done = live_deform(entry, transforms, interactive(entry, args))
    entry.last = checks.finite_positions(P, "the deformed mesh")
    return {"vertices": entry.last, "quality": done}


def select(mesh, args):
    """Vertex ids ``(k,) int64`` chosen by the selection rule in ``args`` (an :class:`Args`).

    The rule is the request's rule keys (``sphere``, ``box``, ``oriented_box``,
    ``screen_box``, ``component``, ``weights``, ``vertices``, ``grow``/``shrink`` + ``of``,
    ``op`` + ``of``), evaluated by :func:`engine.core.rigging.selection.select`; an empty result is
    ``selection_empty``.
    """
    return selection.select(mesh, rule_of(args))


def rule_of(args):
    """The selection rule held by request ``args``, with array maps decoded."""
    rule = {k: decode_arrays(v) for k, v in args.values.items() if k in selection.RULE_KEYS}
    if not rule:
        raise RiglessError(f"give a selection rule: one of {sorted(selection.RULE_KEYS)}", code="bad_argument")
    return rule


@command("handle.paint", mutates=True)
def handle_paint(ctx, args):
    """One rigidity brush stroke on a handle (created if new); see :func:`engine.core.rigging.brush.paint`."""
    entry = ctx.state.entry(args["mesh"])
    name = args["handle"]
    at = args["at"]
    at = int(args.number("at", integer=True)) if isinstance(at, (int, float)) else args.array("at", (3,))
    painted = brush.paint(entry.mesh, entry.handles.get(name, name), at, args["radius"], value=args["value"],
                          falloff=args["falloff"], mode=args["mode"], geodesics=entry.geodesics())
    ctx.state.commit({"op": "handle.put", "mesh": args["mesh"], "handle": painted.to_dict()})
    return {"handle": name, "vertices": len(painted.vertices),
            "weights": {"min": float(painted.weights.min()), "max": float(painted.weights.max())}}


def _put_mesh(ctx, args, name, mesh, source=None):
    op = mesh_op(name, mesh, source, args["pin_unconstrained"])
    ctx.state.commit(op)
    return {"mesh": name, "vertices": mesh.n_vertices, "faces": len(mesh.faces),
            "report": mesh.report.to_dict()}


def _check_vertices(ctx, V):
    """Refuse vertices ``V (n,3)`` past ``--max-vertices`` or :data:`checks.MAX_COORDINATE`."""
    if len(V) > ctx.limits.max_vertices:
        raise RiglessError(f"{len(V)} vertices is more than this engine's limit of {ctx.limits.max_vertices} "
                           "(see --max-vertices)", code="too_many_vertices")
    largest = float(abs(V).max()) if len(V) else 0.0
    if largest > checks.MAX_COORDINATE:
        raise MeshError(f"coordinates reach {largest:.3g}; they must stay within ±{checks.MAX_COORDINATE:.0e} "
                        "(scale the mesh)", code="mesh_non_finite")


def _check_ids(ids, n, what):
    bad = (ids < 0) | (ids >= n)
    if bad.any():
        raise HandleError(f"'{what}': vertex {int(ids[bad][0])} is out of range (the mesh has {n} vertices)",
                          code="handle_vertex_out_of_range")
