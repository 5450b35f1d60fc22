"""rigless bridge: drive a rigless engine from Blender as a remote, skeleton-free deformer.

Handles are vertex groups (group weight = rigidity), each moved by an empty; the engine deforms
the rest of the mesh. The rest shape stays in the ``Basis`` shape key and results go to shape
keys or a Mesh Cache, never into the mesh. The sidebar panel (N, tab "rigless") and the Object
menu connect, rig a humanoid, send the active mesh, stream live deformation on a timer, drag
poses and bake walks, retargeted clips and timelines. A Blender 4.2+ extension
(``blender_manifest.toml``): pyzmq and msgpack come as bundled wheels, the engine client is
bundled by ``clients/blender/build.py``.
"""


def _modules():
    # Imported here, not above, so that the bpy-free modules (pc2, rig, remote, ...) load outside Blender.
    from . import caches, operators, prefs, props, ui

    return prefs, props, operators, ui, caches


def register():
    import bpy

    for module in _modules():
        for cls in module.CLASSES:
            bpy.utils.register_class(cls)
        if hasattr(module, "register"):
            module.register()


def unregister():
    import bpy

    from . import session

    session.disconnect()
    for module in reversed(_modules()):
        if hasattr(module, "unregister"):
            module.unregister()
        for cls in reversed(module.CLASSES):
            bpy.utils.unregister_class(cls)
