"""``scene.save`` / ``scene.load`` on the engine's state: scene files (``engine.core.export.scenefile``) as ops.

Loading builds the whole scene first (:func:`engine.core.export.scenefile.read_scene` checks every
part), so a bad scene changes nothing; then one op per mesh, handle and library is committed.
"""

from engine.core.export.scenefile import SceneMesh, read_scene, write_scene
from engine.server.state import mesh_op


def save(state, path, workspace, names=None):
    """Write the named meshes (default all) of ``state`` to the JSON scene ``path``; returns the path."""
    meshes = []
    for name in names or list(state.meshes):
        entry = state.entry(name)
        meshes.append(SceneMesh(name, entry.mesh, None if entry.source is None else workspace.root / entry.source,
                                list(entry.handles.values()), dict(entry.rules),
                                None if entry.poses is None else entry.poses.to_dict(),
                                entry.pin_unconstrained, dict(entry.settings)))
    return write_scene(path, meshes, workspace)


def load(state, path, workspace):
    """Add the scene's meshes to ``state`` (replacing same-named ones); returns their names."""
    meshes = read_scene(path, workspace)
    for m in meshes:
        source = None if m.source is None else workspace.relative(m.source)
        state.commit(mesh_op(m.name, m.mesh, source, m.pin_unconstrained, m.settings))
        for h in m.handles:
            spec = h.to_dict()
            if h.name in m.rules:
                spec["select"] = m.rules[h.name]
            state.commit({"op": "handle.put", "mesh": m.name, "handle": spec})
        if m.poses is not None:
            state.commit({"op": "poses.put", "mesh": m.name, "library": m.poses})
    return [m.name for m in meshes]
