"""Commands on example poses: ``pose.*`` (create, step, undo, list, delete, blend) and ``drag``.

The pose library itself is :mod:`engine.core.poses.library` and the drag search :mod:`engine.core.poses.posespace`.
Each edit commits one op holding only the change (``pose.create``, ``pose.step``, ...; see
:mod:`engine.server.state`), so a pose is durable as soon as its reply arrives.
"""

import numpy as np

from engine.core import checks
from engine.core.rigging import humanoid, posingposes
from engine.core.poses.posespace import DEFAULT_BOUNDS, ENERGY_TERMS, Constraint, DragSearch, chain_poses
from engine.errors import ArgumentError
from engine.server.commands.quality import interactive, live_deform
from engine.server.commands.table import command
from engine.server.protocol import Args


@command("pose.create", mutates=True)
def pose_create(ctx, args):
    name = args["pose"]
    _commit(ctx, args, "pose.create", pose=name)
    return {"pose": name, "poses": ctx.state.entry(args["mesh"]).library().names}


@command("pose.step", mutates=True)
def pose_step(ctx, args):
    name = args["pose"]
    step = {"handles": args["handles"]}
    if "rotate" in args:
        spec = args.sub("rotate")
        step["rotate"] = {"axis": spec.array("axis", (3,)).tolist(), "angle": spec.number("angle")}
        if "center" in spec:
            step["rotate"]["center"] = spec.array("center", (3,)).tolist()
    if "translate" in args:
        step["translate"] = args["translate"].tolist()
    if len(step) == 1:
        raise ArgumentError("pose.step needs 'rotate', 'translate' or both", code="missing_argument")
    _commit(ctx, args, "pose.step", pose=name, **step)
    return {"pose": name}


@command("pose.undo", mutates=True)
def pose_undo(ctx, args):
    return _edit(ctx, args, "undo")


@command("pose.list")
def pose_list(ctx, args):
    return {"poses": ctx.state.entry(args["mesh"]).library().names}


@command("pose.delete", mutates=True)
def pose_delete(ctx, args):
    return _edit(ctx, args, "delete")


def _edit(ctx, args, method):
    """Commit ``pose.<method>`` (``PoseLibrary.<method>(pose)``) on the named pose."""
    name = args["pose"]
    _commit(ctx, args, f"pose.{method}", pose=name)
    return {"pose": name}


@command("pose.blend")
def pose_blend(ctx, args):
    entry = ctx.state.entry(args["mesh"])
    transforms = entry.library().blend(checked_weights(args["weights"]), order=args["order"])
    P, done = live_deform(entry, transforms, interactive(entry, args))
    entry.last = checks.finite_positions(P, "the blended mesh")
    return {"vertices": entry.last, "quality": done}


@command("drag")
def drag(ctx, args):
    entry = ctx.state.entry(args["mesh"])
    lib = entry.library()
    constraints = [_constraint(c, entry.mesh.n_vertices, k)
                   for k, c in enumerate(args["constraints"])]
    if not constraints:
        raise ArgumentError("drag needs at least one constraint", code="bad_argument")
    energy, extra_terms = _energy(ctx, args["energy"]) if "energy" in args else (None, None)
    mode = args["mode"]
    poses = _chain(args, lib, [c.handle for c in constraints])
    posing_bounds = posingposes.drag_bounds(lib.names)   # a rigged humanoid's joint ranges
    bounds = search_bounds(args) if "bounds" in args.values or not posing_bounds else posing_bounds   # null: unbounded
    shape = interactive(entry, args)   # checked before the search changes any weight
    if entry.search is None or entry.search[0] is not lib:
        entry.search = (lib, DragSearch(lib, entry.mesh.vertices, entry.handles))
    result = entry.search[1].solve(constraints, energy=energy, mode=mode, start=entry.weights, order=args["order"],
                                   extra_terms=extra_terms, bounds=bounds, budget_ms=args["budget_ms"], poses=poses)
    entry.weights = dict(result.weights)
    P, done = live_deform(entry, lib.blend(entry.weights, order=result.order), shape, settle=mode == "settle")
    entry.last = checks.finite_positions(P, "the dragged mesh")
    return {"weights": entry.weights, "order": result.order, "moved": result.moved, "error": float(result.error),
            "reached": bool(result.reached), "passes": result.passes, "seconds": result.seconds,
            "vertices": entry.last, "quality": done}


def _chain(args, lib, handles):
    """The poses a drag may change: the ``poses`` argument (names, or tiers of names), else,
    unless ``chain`` is false, the chain of the dragged handles among the library's
    ``rig.humanoid`` posing poses (:func:`engine.core.rigging.posingposes.drag_chains`, found by name,
    so they survive scenes and edits); None: every pose."""
    if "poses" in args:
        return args["poses"]
    return chain_poses(posingposes.drag_chains(lib.names), handles) if args["chain"] else None


def search_bounds(args):
    """The ``bounds`` of a pose-space search in ``args``: ``[lo, hi]``, ``null`` (unbounded),
    ``{pose: [lo, hi] or null}`` (per pose, the others the default) or absent
    (:data:`engine.core.poses.posespace.DEFAULT_BOUNDS`)."""
    if "bounds" not in args.values:
        return DEFAULT_BOUNDS
    bounds = args.values["bounds"]
    if isinstance(bounds, dict):
        return {str(name): _bound_pair(pair, f"'bounds[{name!r}]'") for name, pair in args.map("bounds").items()}
    return _bound_pair(bounds, "'bounds'")


def _bound_pair(pair, what):
    return None if pair is None else tuple(checks.array(pair, what, (2,)))


@command("rig.humanoid", mutates=True)
def rig_humanoid(ctx, args):
    """Propose handles, joints and walk poses for an upright humanoid mesh (from its file's skin
    unless ``use_skin`` is false, with any ``joints`` given) and (``apply``, the default) store
    them: handles by name, the poses into the library (same-named ones replaced), and the
    pose-mode walk options as the mesh's walk settings."""
    name = args["mesh"]
    entry = ctx.state.entry(name)
    rig = humanoid.rig_humanoid(entry.mesh, args["up"], args["front"], args["amplitudes"], joints=args["joints"],
                                use_skin=args["use_skin"])
    walk = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in rig.walk_options().items()}
    walk["joints"] = {k: v.tolist() for k, v in rig.joints.items()}
    if args["apply"]:
        for handle in rig.handles:
            ctx.state.commit({"op": "handle.put", "mesh": name, "handle": handle.to_dict()})
        lib = ctx.state.entry(name).library().copy()  # all the poses land in one op, or none
        for pose in rig.poses:
            if pose["name"] in lib:
                lib.delete(pose["name"])
            lib.create(pose["name"])
            for step in pose["steps"]:
                lib.step(pose["name"], step["handles"], rotate=step.get("rotate"), translate=step.get("translate"))
        ctx.state.commit({"op": "poses.put", "mesh": name, "library": lib.to_dict()})
        ctx.state.commit({"op": "settings.put", "mesh": name,
                          "settings": {"walk": walk, "rig": {"still_arms": list(rig.still_arms)}}})
    described = rig.to_dict()
    return {"handles": [h.name for h in rig.handles], "poses": [p["name"] for p in rig.poses], "sets": rig.sets,
            "joints": described["joints"], "up": described["up"], "front": described["front"],
            "height": described["height"], "walk": walk, "applied": args["apply"],
            "source": rig.source, "notes": rig.notes, "still_arms": list(rig.still_arms)}


def _energy(ctx, spec):
    """``(built-in term weights, plugin terms or None)`` from a drag's ``energy`` map.

    Built-in terms (``sum``, ``one_minus_sum``, ``example``, ``last``) take a number; any
    other name is a plugin energy term and takes a map of its parameters.
    """
    builtin = checked_weights({k: v for k, v in spec.items() if k in ENERGY_TERMS})
    extra = {k: v for k, v in spec.items() if k not in ENERGY_TERMS}
    return builtin, (ctx.plugins.energy_terms(extra) if extra else None)


def _constraint(spec, n, k):
    if not isinstance(spec, dict):
        raise ArgumentError(f"constraint {k} must be a map {{handle, vertex, target}}")
    spec = Args(spec)
    target = spec.array("target", (3,))
    if "point" in spec and "vertex" not in spec:
        return Constraint(handle=spec.str("handle"), target=target, point=spec.array("point", (3,)))
    vertex = spec.number("vertex", integer=True)
    if not 0 <= vertex < n:
        raise ArgumentError(f"constraint {k}: vertex {vertex} is out of range (the mesh has {n} vertices)",
                            code="handle_vertex_out_of_range")
    return Constraint(handle=spec.str("handle"), target=target, vertex=vertex)


def checked_weights(values):
    """A ``{name: finite number}`` map, checked."""
    return checks.number_map(values, "weights")


def _commit(ctx, args, op, **change):
    """Commit the pose edit ``op`` on the request's mesh."""
    ctx.state.commit({"op": op, "mesh": args["mesh"], **change})
