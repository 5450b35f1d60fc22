"""Run by Blender's Python (bpy): import a glTF and print, per requested frame, how many mesh
objects are shown (non-zero scale) and the shown one's world positions, as JSON.

Usage: python blender_gltf_play.py <file.glb> <frame> [<frame> ...]   (frames may be fractional)
"""

import json
import math
import sys

import bpy

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=sys.argv[1])
scene = bpy.context.scene
objects = [o for o in scene.objects if o.type == "MESH"]
played = []
for frame in map(float, sys.argv[2:]):
    scene.frame_set(math.floor(frame), subframe=frame - math.floor(frame))
    graph = bpy.context.evaluated_depsgraph_get()
    shown = [o.evaluated_get(graph) for o in objects if o.evaluated_get(graph).matrix_world.to_scale()[0] > 1e-9]
    mesh = shown[0].to_mesh() if shown else None
    positions = [list(shown[0].matrix_world @ v.co) for v in mesh.vertices] if shown else []
    played.append({"frame": frame, "shown": len(shown), "positions": positions})
print("PLAYED " + json.dumps({"fps": scene.render.fps, "frames": played}))
