"""Binding a mesh object to the engine: its rest shape and chosen handles, their empties, its poses.

Engine mesh ``obj.name`` is always sent the rest shape (:func:`results.rest_positions`), so
sending a posed mesh changes nothing about its rest. The handles are the vertex groups the
object's ``rigless.handle_groups`` picks (:func:`groups.pick_handles`); their names are kept in
``obj["rigless_handles"]``, the topology sent in ``obj["rigless_topology"]``. Whatever writes an
engine result into the object checks that topology first (:func:`check_bound`): a mesh edited
since it was sent gets nothing written and a message saying to send it again.
"""

import bpy

from . import empties, groups, health, meshdata, results, rig

TOPOLOGY = "rigless_topology"


class TopologyChanged(ValueError):
    """The mesh's vertices or faces changed since it was sent: the engine's results no longer fit it."""


def check_topology(obj, digest=True):
    """Raise :class:`TopologyChanged` if ``obj``'s mesh is not the one sent; ``digest=False`` checks counts only."""
    sent = obj.get(TOPOLOGY)
    if sent is None:
        return
    now = meshdata.topology(obj.data, digest)
    if (sent if digest else sent.rsplit("/", 1)[0]) != now:
        then = int(sent.split("/")[0])
        change = (f"{then} vertices when sent, {len(obj.data.vertices)} now" if then != len(obj.data.vertices)
                  else "its faces changed")
        raise TopologyChanged(f"'{obj.name}' was edited since it was sent ({change}); nothing was written: "
                              "send the mesh again")


def check_single_user(obj):
    """Refuse a mesh object whose mesh data other objects share (they would show its keys and bakes)."""
    others = [o.name for o in bpy.data.objects if o.data == obj.data and o != obj]
    if others:
        raise ValueError(f"'{obj.name}' shares its mesh '{obj.data.name}' with {', '.join(others)}, which would "
                         "show its live key and bakes too; make it single user first (Object > Relations > "
                         "Make Single User > Object & Data)")


def check_bound(obj):
    """Before an engine result is written into ``obj``: its own mesh data, the topology it was sent with."""
    check_single_user(obj)
    check_topology(obj)


def chosen_groups(obj):
    """``(weights, handles, empty)``: every group's weights, the handle groups and the empty ones left out."""
    weights = meshdata.group_weights(obj)
    handles, empty = groups.pick_handles({name: len(ids) for name, (ids, _) in weights.items()},
                                         obj.rigless.handle_groups)
    return weights, handles, empty


def upload(session, obj, pin_unconstrained=False, V=None):
    """Upload ``obj``'s rest shape (``V (n,3)``, read from it unless given) as engine mesh
    ``obj.name`` (no handles yet) and record its topology.

    The timeout grows with the mesh (:func:`health.upload_timeout`). Returns the engine's report.
    """
    check_single_user(obj)
    V = results.rest_positions(obj) if V is None else V
    F = meshdata.triangles(obj.data)
    report = session.call("mesh.upload", timeout=health.upload_timeout(session.timeout, len(V), len(F)),
                          mesh=obj.name, vertices=V, faces=F, pin_unconstrained=pin_unconstrained)
    results.live_key(obj)
    obj[TOPOLOGY] = meshdata.topology(obj.data)
    return report


def send_mesh(session, obj, pin_unconstrained=False):
    """Upload ``obj``'s rest shape as engine mesh ``obj.name`` and one handle per chosen vertex group.

    Handle centres are the bound empties' rest locations, else the groups' weighted centroids; an
    unbound empty found for a handle is bound where it is now.
    Returns ``{"vertices": n, "faces": m, "handles": [names], "empty": [groups left out]}``.
    """
    if not obj.vertex_groups:
        raise ValueError(f"'{obj.name}' has no vertex groups; paint one group per handle (weight = rigidity)")
    weights, handles, empty = chosen_groups(obj)
    if not handles:
        raise ValueError(f"the handle groups of '{obj.name}' have no weighted vertices: {', '.join(empty)}")
    V = results.rest_positions(obj)
    report = upload(session, obj, pin_unconstrained, V)
    for name in handles:
        ids, w = weights[name]
        empty_object = empties.handle_empty(obj, name)
        if empty_object is not None:
            empties.bind(obj, empty_object, name)
            center = empties.rest(empty_object)[:3, 3]
        else:
            center = meshdata.weighted_centroid(V, ids, w)
        session.call("handle.set", mesh=obj.name, handle=name, vertices=ids, weights=w, center=center.tolist())
    obj["rigless_handles"] = handles
    return {"vertices": report["vertices"], "faces": report["faces"], "handles": handles, "empty": empty}


def add_empties(obj, size=0.1):
    """An empty per chosen handle group without one, at the group's weighted rest centroid, parented to ``obj``."""
    V = results.rest_positions(obj)
    weights, handles, _ = chosen_groups(obj)
    made = []
    for name in handles:
        if empties.handle_empty(obj, name) is not None:
            continue
        made.append((name, empties.new(obj, f"{obj.name}.{name}", meshdata.weighted_centroid(V, *weights[name]),
                                       "SPHERE", size)))
    empties.bind_new(obj, made)
    return [empty for _, empty in made]


def store_pose(session, obj, pose):
    """Make engine pose ``pose`` the empties' current offsets (replacing one of that name).

    One ``pose.step`` per moved handle; the pose gets a weight entry in ``obj.rigless.poses``.
    Returns the number of steps.
    """
    if pose in session.call("pose.list", mesh=obj.name)["poses"]:
        session.call("pose.delete", mesh=obj.name, pose=pose)
    session.call("pose.create", mesh=obj.name, pose=pose)
    steps = 0
    for h, M in empties.handle_transforms(obj, obj.get("rigless_handles", [])).items():
        rotate, translate = rig.pose_step(M, empties.rest(empties.handle_empty(obj, h))[:3, 3])
        if rotate is not None or translate is not None:
            step = {k: v for k, v in (("rotate", rotate), ("translate", translate)) if v is not None}
            session.call("pose.step", mesh=obj.name, pose=pose, handles=[h], **step)
            steps += 1
    if pose not in obj.rigless.poses:
        obj.rigless.poses.add().name = pose
    return steps


def restore_rest(obj):
    """Show the rest shape exactly and put the handle empties back at their rests."""
    check_single_user(obj)
    results.reset_live(obj)
    empties.put_back(obj, obj.get("rigless_handles", []))
    obj.rigless.display = "LIVE"


def pose_weights(obj):
    """``{pose: weight}`` of ``obj``'s pose entries now (after any animation at the current frame)."""
    return {p.name: float(p.weight) for p in obj.rigless.poses}
