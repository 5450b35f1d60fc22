"""What the bridge reads from and writes to Blender: mesh arrays, vertex-group handles, empties.

Everything is in the mesh object's space. Handle ``h`` of mesh object ``obj`` is the vertex group
``h`` (weights = rigidity); its empty is an object with custom properties
``rigless_mesh == obj.name`` and ``rigless_handle == h``, or else an empty child of ``obj``
named ``h``.
"""

import bpy
import numpy as np

from . import rig

REST_ATTRIBUTE = "rigless_rest"
BAKE_MODIFIER = "rigless bake"


def evaluated_mesh(obj, depsgraph):
    """``(V (n,3) float64, F (m,3) int32)`` of ``obj``'s evaluated mesh in object space.

    The bridge's own bake modifier is left out, so a baked object still sends its rest shape.
    """
    bake = obj.modifiers.get(BAKE_MODIFIER)
    shown = bake is not None and bake.show_viewport
    if shown:
        bake.show_viewport = False
        depsgraph.update()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        V = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", V)
        F = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", F)
    finally:
        evaluated.to_mesh_clear()
        if shown:
            bake.show_viewport = True
    return V.reshape(-1, 3).astype(np.float64), F.reshape(-1, 3)


def group_weights(obj):
    """``{group name: (vertex ids (k,) int32, weights (k,) float32)}``, weights > 0 only."""
    # Blender has no bulk accessor for vertex-group weights; this runs once per send, not per frame.
    groups = {g.index: ([], []) for g in obj.vertex_groups}
    for v in obj.data.vertices:
        for g in v.groups:
            if g.weight > 0 and g.group in groups:
                groups[g.group][0].append(v.index)
                groups[g.group][1].append(min(g.weight, 1.0))
    return {obj.vertex_groups[i].name: (np.array(ids, dtype=np.int32), np.array(w, dtype=np.float32))
            for i, (ids, w) in groups.items() if ids}


def weighted_centroid(V, ids, weights):
    """``(3,)`` weight-averaged position of a group's vertices."""
    return (V[ids] * weights[:, None]).sum(axis=0) / weights.sum()


def handle_empty(obj, handle):
    """The empty that moves ``handle`` of ``obj``, or None."""
    for other in bpy.data.objects:
        if other.get("rigless_mesh") == obj.name and other.get("rigless_handle") == handle:
            return other
    other = bpy.data.objects.get(handle)
    if other is not None and other.type == "EMPTY" and other.parent == obj:
        return other
    return None


def matrix(m):
    """``(4,4)`` numpy array of a mathutils matrix (rows are rows)."""
    return np.array([list(row) for row in m], dtype=np.float64)


def bind_empty(obj, empty, handle):
    """Link ``empty`` to ``handle`` and record where it is now as the handle's rest."""
    empty["rigless_mesh"] = obj.name
    empty["rigless_handle"] = handle
    empty["rigless_rest"] = rig.rest_local(matrix(obj.matrix_world), matrix(empty.matrix_world)).ravel().tolist()


def empty_rest(empty):
    """``(4,4)`` rest matrix of a bound empty in its mesh object's space."""
    return np.asarray(empty["rigless_rest"], dtype=np.float64).reshape(4, 4)


def handle_transforms(obj, handles):
    """``{handle: (4,4)}`` for each of ``handles`` that has a bound empty."""
    W = matrix(obj.matrix_world)
    out = {}
    for h in handles:
        empty = handle_empty(obj, h)
        if empty is not None and "rigless_rest" in empty:
            out[h] = rig.handle_transform(W, matrix(empty.matrix_world), empty_rest(empty))
    return out


def drag_constraints(obj, handles):
    """``drag`` constraints: each bound empty's rest location is pulled to where it is now."""
    W = matrix(obj.matrix_world)
    out = []
    for h in handles:
        empty = handle_empty(obj, h)
        if empty is not None and "rigless_rest" in empty:
            now = rig.rest_local(W, matrix(empty.matrix_world))
            out.append({"handle": h, "point": empty_rest(empty)[:3, 3].tolist(), "target": now[:3, 3].tolist()})
    return out


def set_positions(obj, V):
    """Write ``V (n,3)`` into ``obj``'s mesh data and refresh it."""
    mesh = obj.data
    if len(V) != len(mesh.vertices):
        raise ValueError(f"the engine sent {len(V)} vertices but '{obj.name}' has {len(mesh.vertices)}; "
                         "apply modifiers that add or remove vertices, then send the mesh again")
    mesh.vertices.foreach_set("co", np.ascontiguousarray(V, dtype=np.float32).ravel())
    mesh.update()


def store_rest(obj, V):
    """Keep ``V (n,3)`` as the rest shape in a point attribute (so it survives saving)."""
    mesh = obj.data
    if len(V) != len(mesh.vertices):
        return
    attribute = mesh.attributes.get(REST_ATTRIBUTE) or mesh.attributes.new(REST_ATTRIBUTE, "FLOAT_VECTOR", "POINT")
    attribute.data.foreach_set("vector", np.ascontiguousarray(V, dtype=np.float32).ravel())


def rest_positions(obj):
    """``(n,3)`` stored rest shape, or None."""
    attribute = obj.data.attributes.get(REST_ATTRIBUTE)
    if attribute is None:
        return None
    V = np.empty(len(attribute.data) * 3, dtype=np.float32)
    attribute.data.foreach_get("vector", V)
    return V.reshape(-1, 3)
