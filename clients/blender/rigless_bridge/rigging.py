"""Rig Humanoid from Blender: the engine's proposed handles as vertex groups, its joints as empties.

``rig.humanoid`` proposes handles (feet, shins, thighs, pelvis, chest, head, hands, forearms,
upper arms), joints, walk poses and walk settings, and stores them on the engine's mesh; the
bridge reads each handle back whole (``handle.get``), so the groups are the engine's handles
exactly, rims and all, whether the engine runs on this machine or another.
The proposal is shown until the artist accepts it (the joint empties give way to one handle
empty per handle, at its centre) or rigs again with up/front hints. Sending a rigged mesh rigs
it again with the same hints, so the engine keeps the rig's poses and walk settings.
"""

import json

import bpy
import numpy as np

from . import binding, empties, health, rig
from .empties import matrix

#: Custom property holding the rig's state: ``{"state": "proposed"|"accepted", "hints", ...}``.
RIG = "rigless_rig"
#: Custom property naming the joint an empty shows.
JOINT = "rigless_joint"


def state(obj):
    """``obj``'s rig map (see :data:`RIG`), or None when it was not rigged."""
    return json.loads(obj[RIG]) if RIG in obj else None


def _hints(obj, hints):
    """``rig.humanoid``'s ``up``/``front`` in object space from world ``{"up", "front"}``, or {}."""
    if not hints:
        return {}
    axes = rig.object_walk_axes(matrix(obj.matrix_world), hints["up"], hints["front"], 1.0)
    return {"up": axes["up"], "front": axes["direction"]}


def rig_humanoid(session, obj, hints=None, pin_unconstrained=False, accepted=False):
    """Send ``obj``'s rest shape, rig it on the engine and show the proposal (``accepted``: keep it).

    Parameters
    ----------
    hints : dict, optional
        World-space ``{"up": (3,), "front": (3,)}``; None lets the engine detect them.

    Returns
    -------
    dict
        ``rig.humanoid``'s result.
    """
    binding.upload(session, obj, pin_unconstrained)
    result = session.call("rig.humanoid", timeout=health.rig_timeout(session.timeout, len(obj.data.vertices)),
                          mesh=obj.name, **_hints(obj, hints))
    _groups(obj, [session.call("handle.get", mesh=obj.name, handle=name) for name in result["handles"]])
    if not accepted:
        _joint_empties(obj, result["joints"])
    obj["rigless_handles"] = list(result["handles"])
    obj[RIG] = json.dumps({"state": "accepted" if accepted else "proposed", "hints": hints, "source": result["source"],
                           "up": result["up"], "front": result["front"], "handles": list(result["handles"])})
    return result


def accept(session, obj):
    """Keep the proposed rig: the joint empties go, a handle empty per handle comes at its centre."""
    current = state(obj)
    if current is None:
        raise ValueError(f"'{obj.name}' has no proposed rig; run Rig Humanoid first")
    for joint in joint_empties(obj):
        bpy.data.objects.remove(joint)
    centers = {h["handle"]: h["center"] for h in session.call("handle.list", mesh=obj.name)["handles"]}
    made = []
    for name in current["handles"]:
        if empties.handle_empty(obj, name) is None:
            made.append((name, empties.new(obj, f"{obj.name}.{name}", centers[name], "SPHERE", _empty_size(obj))))
    empties.bind_new(obj, made)
    obj[RIG] = json.dumps({**current, "state": "accepted"})
    return len(made)


def joint_empties(obj):
    """The empties that show ``obj``'s proposed joints."""
    return [o for o in bpy.data.objects if JOINT in o and o.get("rigless_mesh") == obj.name]


def _groups(obj, handles):
    """One vertex group per handle (``handle.get`` replies; weights = rigidity), replacing same-named groups."""
    for h in handles:
        group = obj.vertex_groups.get(h["handle"])
        if group is not None:
            obj.vertex_groups.remove(group)
        group = obj.vertex_groups.new(name=h["handle"])
        ids = np.asarray(h["vertices"], dtype=np.int64)
        weights = np.asarray(h["weights"], dtype=np.float64)
        for w in np.unique(weights):  # Blender adds one weight per call
            group.add(ids[weights == w].tolist(), float(w), "REPLACE")


def _joint_empties(obj, joints):
    """Replace ``obj``'s joint empties by one per joint of ``joints`` (``{name: (3,)}``, object space)."""
    for old in joint_empties(obj):
        bpy.data.objects.remove(old)
    for name, position in joints.items():
        empty = empties.new(obj, f"{obj.name}.joint.{name}", position, "PLAIN_AXES", _empty_size(obj))
        empty[JOINT], empty["rigless_mesh"] = name, obj.name


def _empty_size(obj):
    """Display size of the rig's empties: 3 % of ``obj``'s largest dimension, in its own space."""
    return 0.03 * max(obj.dimensions) / max(max(obj.scale), 1e-9)
