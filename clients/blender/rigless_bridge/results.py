"""Where the bridge's results go, never into the mesh itself, and which of them the mesh shows.

The rest shape is the mesh's reference shape key (``Basis``; made from the mesh on the first
send), so it is saved with the .blend and the engine is always sent the rest, however the mesh is
posed. Live results go to the shape key :data:`LIVE_KEY`; bakes go to a Mesh Cache modifier
(:data:`BAKE_MODIFIER`, a PC2 file) or to one shape key per frame (:data:`BAKE_PREFIX` + frame),
each keyed to 1 on its frame and 0 on the neighbouring frames. A new bake replaces the previous
one. ``obj.rigless.display`` picks what shows: the original mesh, the live key or the bake.
"""

import os

import bpy
import numpy as np

from . import caches, pc2

LIVE_KEY = "rigless"
BAKE_PREFIX = "rigless bake "
BAKE_MODIFIER = "rigless bake"


def _read(points, n):
    V = np.empty(n * 3, dtype=np.float32)
    points.foreach_get("co", V)
    return V.reshape(-1, 3).astype(np.float64)


def _write(points, V):
    points.foreach_set("co", np.ascontiguousarray(V, dtype=np.float32).ravel())


def rest_positions(obj):
    """``(n,3) float64`` rest shape in object space: the reference shape key, else the mesh."""
    keys = obj.data.shape_keys
    return _read(keys.reference_key.data if keys is not None else obj.data.vertices, len(obj.data.vertices))


def _add_key(obj, name):
    """A new shape key (a copy of the rest) that does not become the active one, so edits stay on yours."""
    active = obj.active_shape_key_index
    key = obj.shape_key_add(name=name, from_mix=False)
    obj.active_shape_key_index = active
    return key


def live_key(obj):
    """The live shape key of ``obj``, made (after a ``Basis`` from the mesh) when missing."""
    if obj.data.shape_keys is None:
        _add_key(obj, "Basis")
    key = obj.data.shape_keys.key_blocks.get(LIVE_KEY)
    if key is None:
        key = _add_key(obj, LIVE_KEY)
        key.value = 1.0
    return key


def check_frames(obj, frames):
    """Raise ValueError unless ``frames (..., n, 3)`` have as many vertices as ``obj``'s mesh."""
    if np.shape(frames)[-2] != len(obj.data.vertices):
        raise ValueError(f"the engine sent {np.shape(frames)[-2]} vertices but '{obj.name}' has "
                         f"{len(obj.data.vertices)}; nothing was written: send the mesh again")


def set_live(obj, V):
    """Show ``V (n,3)`` (object space) through the live shape key."""
    check_frames(obj, V)
    _write(live_key(obj).data, V)
    obj.data.update()


def reset_live(obj):
    """Put the live shape key back to the rest shape, exactly."""
    set_live(obj, rest_positions(obj))


def _bake_keys(obj):
    keys = obj.data.shape_keys
    return [] if keys is None else [k for k in keys.key_blocks if k.name.startswith(BAKE_PREFIX)]


def _fcurves(keys):
    """The F-curves animating shape keys ``keys`` (a Key); slotted actions keep them in a channelbag."""
    anim = keys.animation_data
    if anim is None or anim.action is None:
        return None
    if hasattr(anim.action, "fcurves"):  # Blender before 5.0
        return anim.action.fcurves
    from bpy_extras import anim_utils

    channelbag = anim_utils.action_get_channelbag_for_slot(anim.action, anim.action_slot)
    return None if channelbag is None else channelbag.fcurves


def clear_bake(obj):
    """Remove the previous bake: its shape keys with their keyframes, and its Mesh Cache modifier."""
    baked = _bake_keys(obj)
    fcurves = _fcurves(obj.data.shape_keys) if baked else None
    if fcurves is not None:
        paths = {k.path_from_id("value") for k in baked}
        for fcurve in [f for f in fcurves if f.data_path in paths]:
            fcurves.remove(fcurve)
    for key in baked:
        obj.shape_key_remove(key)
    modifier = obj.modifiers.get(BAKE_MODIFIER)
    if modifier is not None:
        obj.modifiers.remove(modifier)


def bake_shape_keys(obj, frames, frame_start):
    """Bake ``frames (N,n,3)`` into one shape key per frame, keyed to show on its own frame."""
    clear_bake(obj)
    live_key(obj)  # a Basis first
    for i, P in enumerate(frames):
        frame = int(frame_start) + i
        key = _add_key(obj, f"{BAKE_PREFIX}{frame:04d}")
        _write(key.data, P)
        for at, value in ((frame - 1, 0.0), (frame, 1.0), (frame + 1, 0.0)):
            key.value = value
            key.keyframe_insert("value", frame=at)
    for fcurve in _fcurves(obj.data.shape_keys):
        if fcurve.data_path.startswith(f'key_blocks["{BAKE_PREFIX}'):
            for point in fcurve.keyframe_points:
                point.interpolation = "LINEAR"  # sub-frames blend neighbouring frames
    _extend_scene(frame_start, len(frames))


def bake_mesh_cache(obj, frames, cache_dir, frame_start):
    """Write ``frames (N,n,3)`` to ``cache_dir/<obj>.pc2`` and play it with a Mesh Cache; returns the path.

    The object's one cache file is overwritten (written whole, then renamed over the old one), and
    the file of the bake it replaces is removed if it lay elsewhere (:mod:`caches`).
    """
    previous = obj.modifiers.get(BAKE_MODIFIER)
    old = bpy.path.abspath(previous.filepath) if previous is not None and previous.filepath else None
    clear_bake(obj)
    os.makedirs(cache_dir, exist_ok=True)
    path = caches.file_path(obj, cache_dir)
    pc2.write_pc2(path + ".part", frames, start_frame=frame_start, sample_rate=1.0)
    os.replace(path + ".part", path)
    caches.replace(old, path)
    modifier = obj.modifiers.new(BAKE_MODIFIER, "MESH_CACHE")
    obj.modifiers.move(len(obj.modifiers) - 1, 0)  # first: it replaces the rest, the user's modifiers follow
    modifier.cache_format = "PC2"
    modifier.filepath = bpy.path.relpath(path) if bpy.data.filepath else path
    modifier.time_mode = "FRAME"
    modifier.play_mode = "SCENE"
    modifier.frame_start = float(frame_start)
    modifier.frame_scale = 1.0
    modifier.interpolation = "NONE"
    modifier.deform_mode = "OVERWRITE"
    modifier.forward_axis, modifier.up_axis = "POS_Y", "POS_Z"
    try:
        modifier.flip_axis = (False, False, False)  # a boolean vector in Blender 5
    except (TypeError, ValueError):
        modifier.flip_axis = set()  # an enum set before
    modifier.factor = 1.0
    _extend_scene(frame_start, len(frames))
    return path


def _extend_scene(frame_start, count):
    scene = bpy.context.scene
    scene.frame_end = max(scene.frame_end, int(frame_start) + count - 1)


def show(obj):
    """Make ``obj`` show what ``obj.rigless.display`` says: the original mesh, the live key or the bake."""
    mode = obj.rigless.display
    keys = obj.data.shape_keys
    if keys is not None and LIVE_KEY in keys.key_blocks:
        keys.key_blocks[LIVE_KEY].mute = mode != "LIVE"
    for key in _bake_keys(obj):
        key.mute = mode != "BAKE"
    modifier = obj.modifiers.get(BAKE_MODIFIER)
    if modifier is not None:
        modifier.show_viewport = modifier.show_render = mode == "BAKE"
