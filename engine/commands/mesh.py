"""Commands on meshes, handles and plain deformation: ``mesh.*``, ``handle.*``, ``deform``."""

import numpy as np

from engine.commands import command
from engine.errors import HandleError, RiglessError
from engine.mesh import Mesh
from engine.state import mesh_op


@command("mesh.load", mutates=True)
def mesh_load(ctx, args):
    name, path = args.str("mesh"), ctx.workspace.resolve(args.str("path"))
    mesh = Mesh.load(path, name=name)
    return _put_mesh(ctx, args, name, mesh, source=ctx.workspace.relative(path))


@command("mesh.upload", mutates=True)
def mesh_upload(ctx, args):
    name = args.str("mesh")
    vertices = args.array("vertices", (None, 3))
    _check_size(ctx, len(vertices))
    faces = args.array("faces", (None, 3), integer=True)
    return _put_mesh(ctx, args, name, Mesh(vertices, faces, name=name))


@command("mesh.get")
def mesh_get(ctx, args):
    entry = ctx.state.entry(args.str("mesh"))
    deformed = args.bool("deformed", True) and entry.last is not None
    return {"vertices": entry.last if deformed else entry.mesh.vertices, "faces": entry.mesh.faces}


@command("mesh.list")
def mesh_list(ctx, args):
    return {"meshes": [{"mesh": name, "vertices": e.mesh.n_vertices, "faces": len(e.mesh.faces),
                        "handles": list(e.handles), "poses": e.poses.names if e.poses else [],
                        "source": e.source}
                       for name, e in ctx.state.meshes.items()]}


@command("mesh.delete", mutates=True)
def mesh_delete(ctx, args):
    name = args.str("mesh")
    ctx.state.commit({"op": "mesh.delete", "mesh": name})
    return {"mesh": name}


@command("handle.set", mutates=True)
def handle_set(ctx, args):
    entry = ctx.state.entry(args.str("mesh"))
    name = args.str("handle")
    ids = args.array("vertices", (None,), integer=True)
    spec = {"name": name, "vertices": ids.tolist()}
    if "weights" in args:
        spec["weights"] = args.array("weights", (len(ids),)).tolist()
    if "center" in args:
        spec["center"] = args.array("center", (3,)).tolist()
    _check_ids(ids, entry.mesh.n_vertices, "vertices")
    ctx.state.commit({"op": "handle.put", "mesh": args.str("mesh"), "handle": spec})
    return {"handle": name, "vertices": len(ids)}


@command("handle.select")
def handle_select(ctx, args):
    return {"vertices": select(ctx.state.entry(args.str("mesh")).mesh, args)}


@command("handle.list")
def handle_list(ctx, args):
    entry = ctx.state.entry(args.str("mesh"))
    centers = entry.centers
    return {"handles": [{"handle": name, "vertices": len(h.vertices), "center": centers[name]}
                        for name, h in entry.handles.items()]}


@command("handle.delete", mutates=True)
def handle_delete(ctx, args):
    name = args.str("handle")
    ctx.state.commit({"op": "handle.delete", "mesh": args.str("mesh"), "handle": name})
    return {"handle": name}


@command("deform")
def deform(ctx, args):
    entry = ctx.state.entry(args.str("mesh"))
    entry.last = entry.deformer().deform(args.array_map("transforms"))
    return {"vertices": entry.last}


def select(mesh, args):
    """Vertex ids ``(k,) int`` chosen by a ``sphere``, ``box``, ``component`` or ``vertices`` rule.

    Parameters
    ----------
    mesh : engine.mesh.Mesh
    args : engine.protocol.Args
        Exactly one of ``sphere: {center (3,), radius}``, ``box: {min (3,), max (3,)}``,
        ``component: vertex_id``, ``vertices: ids``.
    """
    rules = [k for k in ("sphere", "box", "component", "vertices") if k in args]
    if len(rules) != 1:
        raise RiglessError("handle.select needs exactly one of sphere, box, component, vertices",
                           code="bad_argument")
    V = mesh.vertices
    if rules[0] == "sphere":
        sphere = args.sub("sphere")
        center, radius = sphere.array("center", (3,)), sphere.number("radius", positive=True)
        ids = np.flatnonzero(((V - center) ** 2).sum(axis=1) <= radius * radius)
    elif rules[0] == "box":
        box = args.sub("box")
        lo, hi = box.array("min", (3,)), box.array("max", (3,))
        ids = np.flatnonzero(((V >= lo) & (V <= hi)).all(axis=1))
    elif rules[0] == "component":
        seed = args.number("component", integer=True)
        _check_ids(np.array([seed]), mesh.n_vertices, "component")
        ids = np.flatnonzero(mesh.component_labels == mesh.component_labels[seed])
    else:
        ids = np.unique(args.array("vertices", (None,), integer=True))
        _check_ids(ids, mesh.n_vertices, "vertices")
    return ids


def _put_mesh(ctx, args, name, mesh, source=None):
    _check_size(ctx, mesh.n_vertices)
    op = mesh_op(name, mesh, source, args.bool("pin_unconstrained", False))
    ctx.state.commit(op)
    return {"mesh": name, "vertices": mesh.n_vertices, "faces": len(mesh.faces),
            "report": mesh.report.to_dict()}


def _check_size(ctx, n):
    if n > ctx.limits.max_vertices:
        raise RiglessError(f"{n} vertices is more than this engine's limit of {ctx.limits.max_vertices} "
                           "(see --max-vertices)", code="too_many_vertices")


def _check_ids(ids, n, what):
    bad = (ids < 0) | (ids >= n)
    if bad.any():
        raise HandleError(f"'{what}': vertex {int(ids[bad][0])} is out of range (the mesh has {n} vertices)",
                          code="handle_vertex_out_of_range")
