"""rigless bridge: drive a rigless engine from Blender as a remote, skeleton-free deformer.

Handles are vertex groups (group weight = rigidity), each moved by an empty; the engine deforms
the rest of the mesh. The sidebar panel (N, tab "rigless") connects, sends the active mesh,
streams live deformation on a timer, drags poses and bakes walks into a Mesh Cache (PC2).

Only ``bpy``, numpy, pyzmq and msgpack are used; the engine client is either bundled into the
add-on zip by ``clients/blender/build.py`` or, in a repository checkout, ``clients.python``.
"""

bl_info = {
    "name": "rigless bridge",
    "author": "rigless",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "3D Viewport > Sidebar (N) > rigless",
    "description": "Pose meshes without a skeleton: vertex-group handles deformed by a rigless engine",
    "category": "Animation",
}


def register():
    # Imported here so that the bpy-free modules (pc2, rig, remote) load outside Blender too.
    from . import ui

    ui.register()


def unregister():
    from . import ui

    ui.unregister()
