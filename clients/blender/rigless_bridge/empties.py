"""The empties that move handles: finding, binding and reading them, in the mesh object's space.

Handle ``h`` of mesh object ``obj`` is moved by an object with custom properties
``rigless_mesh == obj.name`` and ``rigless_handle == h``, or else by an empty child of ``obj``
named ``h``. Binding records the empty's rest matrix (``rigless_rest``, mesh space); an empty
keeps that rest until it is unbound, so sending a posed mesh does not move its rest.
"""

import bpy
import numpy as np

from . import rig

REST = "rigless_rest"


def matrix(m):
    """``(4,4)`` numpy array of a mathutils matrix (rows are rows)."""
    return np.array([list(row) for row in m], dtype=np.float64)


def handle_empty(obj, handle):
    """The empty that moves ``handle`` of ``obj``, or None."""
    for other in bpy.data.objects:
        if other.get("rigless_mesh") == obj.name and other.get("rigless_handle") == handle:
            return other
    other = bpy.data.objects.get(handle)
    if other is not None and other.type == "EMPTY" and other.parent == obj:
        return other
    return None


def bind(obj, empty, handle):
    """Link ``empty`` to ``handle``; an unbound empty's current placement becomes its rest."""
    empty["rigless_mesh"] = obj.name
    empty["rigless_handle"] = handle
    if REST not in empty:
        empty[REST] = rig.rest_local(matrix(obj.matrix_world), matrix(empty.matrix_world)).ravel().tolist()


def new(obj, name, location, display, size):
    """A new empty ``name`` parented to ``obj`` at ``location (3,)`` (object space), shown as
    ``display`` of ``size``, in ``obj``'s collections."""
    empty = bpy.data.objects.new(name, None)
    empty.empty_display_type = display
    empty.empty_display_size = size
    for collection in obj.users_collection:
        collection.objects.link(empty)
    empty.parent = obj
    empty.matrix_parent_inverse.identity()
    empty.location = [float(x) for x in location]
    return empty


def bind_new(obj, made):
    """Bind each new empty of ``made`` ``[(handle, empty)]`` where it is now placed."""
    bpy.context.view_layer.update()  # matrix_world of the new empties
    for handle, empty in made:
        bind(obj, empty, handle)


def rest(empty):
    """``(4,4)`` rest matrix of a bound empty in its mesh object's space."""
    return np.asarray(empty[REST], dtype=np.float64).reshape(4, 4)


def bound(obj, handles):
    """``{handle: empty}`` for each of ``handles`` that has a bound empty."""
    found = {h: handle_empty(obj, h) for h in handles}
    return {h: e for h, e in found.items() if e is not None and REST in e}


def handle_transforms(obj, handles):
    """``{handle: (4,4)}``: each bound empty's placement relative to its rest, mesh space."""
    W = matrix(obj.matrix_world)
    return {h: rig.handle_transform(W, matrix(e.matrix_world), rest(e)) for h, e in bound(obj, handles).items()}


def drag_constraints(obj, handles):
    """``drag`` constraints: each bound empty's rest location is pulled to where it is now."""
    W = matrix(obj.matrix_world)
    return [{"handle": h, "point": rest(e)[:3, 3].tolist(),
             "target": rig.rest_local(W, matrix(e.matrix_world))[:3, 3].tolist()}
            for h, e in bound(obj, handles).items()]


def put_back(obj, handles):
    """Move every bound empty of ``handles`` back to its rest placement."""
    from mathutils import Matrix

    W = matrix(obj.matrix_world)
    for e in bound(obj, handles).values():
        e.matrix_world = Matrix((W @ rest(e)).tolist())
