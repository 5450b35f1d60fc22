"""Arrays read from a Blender mesh: its triangles, its topology and its vertex-group weights (object space)."""

import hashlib

import numpy as np


def triangles(mesh):
    """``(m,3) int32`` vertex ids of ``mesh``'s triangulated faces."""
    mesh.calc_loop_triangles()
    F = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", F)
    return F.reshape(-1, 3)


def topology(mesh, digest=True):
    """``"vertices/faces/loops/digest"``: what a result sent for ``mesh`` depends on.

    The digest hashes every face's vertex ids, so a mesh edited back to the same counts with other
    faces differs too; ``digest=False`` leaves it out (cheap enough for every live tick).
    """
    counts = f"{len(mesh.vertices)}/{len(mesh.polygons)}/{len(mesh.loops)}"
    if not digest:
        return counts
    ids = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", ids)
    return f"{counts}/{hashlib.sha1(ids.tobytes()).hexdigest()[:16]}"


def group_weights(obj):
    """``{group name: (vertex ids (k,) int32, weights (k,) float32)}`` for every vertex group, in order.

    Only weights > 0 count (clipped to 1); a group without any has ``k == 0``.
    """
    # Blender has no bulk accessor for vertex-group weights; this runs once per send, not per frame.
    groups = {g.index: ([], []) for g in obj.vertex_groups}
    for v in obj.data.vertices:
        for g in v.groups:
            if g.weight > 0 and g.group in groups:
                groups[g.group][0].append(v.index)
                groups[g.group][1].append(min(g.weight, 1.0))
    return {obj.vertex_groups[i].name: (np.array(ids, dtype=np.int32), np.array(w, dtype=np.float32))
            for i, (ids, w) in groups.items()}


def weighted_centroid(V, ids, weights):
    """``(3,)`` weight-averaged position of a group's vertices ``V[ids]``."""
    return (V[ids] * weights[:, None]).sum(axis=0) / weights.sum()
