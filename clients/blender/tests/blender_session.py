"""A scripted Blender session for tests/test_blender.py, run by Blender's Python (bpy as a module).

Installs the add-on zip, builds a two-legged sheet with vertex-group handles, poses it live,
drags it, bakes a walk and plays the bake back; writes what Blender shows to ``OUT.npz``.

Usage: ``python blender_session.py ENDPOINT ADDON_ZIP OUT.npz CACHE_DIR``
"""

import json
import math
import sys
import time

import bpy
import numpy as np

endpoint, addon_zip, out_path, cache_dir = sys.argv[1:5]
log = {}


def wait(runner, done, what, timeout=120.0):
    """Tick ``runner`` as Blender's timer would, until ``done()``; returns the slowest tick (s)."""
    slowest, deadline = 0.0, time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise SystemExit(f"{what} did not finish within {timeout} s (status: {live.session.status})")
        start = time.monotonic()
        runner.tick()
        slowest = max(slowest, time.monotonic() - start)
        time.sleep(0.005)
    return slowest


def ok(result, what):
    if result != {"FINISHED"}:
        raise SystemExit(f"{what} returned {result} (status: {live.session and live.session.status})")


def positions(mesh):
    V = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", V)
    return V.reshape(-1, 3)


def two_legged_sheet(width=0.6, height=1.2, step=0.05, gap=(0.2, 0.4), crotch=0.6):
    """A vertical (x, z) sheet shaped like the letter n: two legs joined at the top."""
    nx, nz = round(width / step) + 1, round(height / step) + 1
    x, z = np.meshgrid(np.linspace(0, width, nx), np.linspace(0, height, nz), indexing="ij")
    V = np.c_[x.ravel(), np.zeros(nx * nz), z.ravel()]
    i, k = np.meshgrid(np.arange(nx - 1), np.arange(nz - 1), indexing="ij")
    a = (i * nz + k).ravel()
    quads = np.c_[a, a + nz, a + nz + 1, a + 1]
    centre = V[quads].mean(axis=1)
    keep = ~((centre[:, 0] > gap[0]) & (centre[:, 0] < gap[1]) & (centre[:, 2] < crotch))
    quads = quads[keep]
    used = np.unique(quads)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[quads]


# -- install and enable the add-on exactly as a user would (Install from Disk) -------------------
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_install(filepath=addon_zip, overwrite=True)
bpy.ops.preferences.addon_enable(module="rigless_bridge")
import rigless_bridge  # noqa: E402
from rigless_bridge import live, pc2, remote  # noqa: E402

log["client_module"] = remote.client.__name__
log["addon_file"] = rigless_bridge.__file__
log["numpy"] = np.__version__
log["blender"] = bpy.app.version_string
assert hasattr(bpy.types, "RIGLESS_PT_panel") and bpy.types.RIGLESS_PT_panel.bl_category == "rigless"

# -- the mesh: an object away from the origin, three vertex-group handles -----------------------
V, Q = two_legged_sheet()
mesh = bpy.data.meshes.new("walker")
mesh.from_pydata(V.tolist(), [], Q.tolist())
mesh.update()
obj = bpy.data.objects.new("walker", mesh)
bpy.context.scene.collection.objects.link(obj)
obj.location = (1.0, 2.0, 0.5)
obj.rotation_euler = (0.0, 0.0, math.radians(30))
bpy.context.view_layer.objects.active = obj
obj.select_set(True)
groups = {
    "left_foot": (V[:, 0] >= 0.4 - 1e-6) & (V[:, 2] <= 0.1 + 1e-6),
    "right_foot": (V[:, 0] <= 0.2 + 1e-6) & (V[:, 2] <= 0.1 + 1e-6),
    "hips": V[:, 2] >= 1.1 - 1e-6,
}
for name, mask in groups.items():
    group = obj.vertex_groups.new(name=name)
    for vid in np.flatnonzero(mask):
        rigidity = 0.5 if name == "hips" and V[vid, 2] < 1.15 - 1e-6 else 1.0
        group.add([int(vid)], rigidity, "REPLACE")
bpy.context.view_layer.update()

settings = bpy.context.scene.rigless
settings.endpoint = endpoint
ok(bpy.ops.rigless.connect(), "connect")
log["status_connected"] = live.session.status
ok(bpy.ops.rigless.add_empties(), "add_empties")
ok(bpy.ops.rigless.send_mesh(), "send_mesh")
rest = positions(mesh).copy()

# -- live deform: move and turn the hips empty, tick the timer until the shape comes back ---------
hips = rigless_bridge.scene.handle_empty(obj, "hips")
log["hips_rest_location"] = list(hips.location)
move, turn = (0.1, -0.2, 0.05), 20.0
hips.location = tuple(np.add(hips.location, move))
hips.rotation_euler = (0.0, math.radians(turn), 0.0)
bpy.context.view_layer.update()
settings.live_mode = "DEFORM"
ok(bpy.ops.rigless.live_start(), "live_start")
runner = live.session.live
slowest = wait(runner, lambda: runner.applied >= 1, "live deform")
log["live_slowest_tick"] = slowest
log["live_error"] = runner.error
deformed = positions(mesh).copy()
# an unchanged pose sends nothing more
sent_before = runner.last_sent.copy()
for _ in range(5):
    runner.tick()
assert not runner.in_flight and np.array_equal(sent_before, runner.last_sent)
ok(bpy.ops.rigless.live_stop(), "live_stop")
log["move"], log["turn_deg"] = move, turn

# -- drag to pose: store the moved empties as a pose, go back halfway and drag -------------------
settings.pose_name = "lean"
ok(bpy.ops.rigless.store_pose(), "store_pose")
hips.location = tuple(np.subtract(hips.location, np.multiply(move, 0.5)))
hips.rotation_euler = (0.0, math.radians(turn / 2), 0.0)
bpy.context.view_layer.update()
settings.live_mode = "DRAG"
ok(bpy.ops.rigless.live_start(), "live_start (drag)")
runner = live.session.live
wait(runner, lambda: runner.applied >= 1 or runner.error, "drag")
log["drag"] = {"runner_error": runner.error, **({k: v for k, v in runner.drag.items()} if runner.drag else {})}
dragged = positions(mesh).copy()
ok(bpy.ops.rigless.live_stop(), "live_stop (drag)")
ok(bpy.ops.rigless.restore_rest(), "restore_rest")
restored = positions(mesh).copy()

# -- bake a walk and play it back frame by frame -------------------------------------------------
settings.left_foot, settings.right_foot, settings.root = "left_foot", "right_foot", "hips"
settings.steps, settings.step_length, settings.cadence = 2, 0.15, 2.0
settings.up, settings.direction = (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)
settings.cache_dir = cache_dir
scn = bpy.context.scene
scn.frame_start, scn.frame_end, scn.render.fps = 1, 2, 24
ok(bpy.ops.rigless.bake_walk(), "bake_walk")
bake = live.session.bakes[-1]
wait(bake, lambda: bake.state in ("done", "failed"), "walk bake", timeout=240)
log["bake_state"], log["bake_error"], log["job"] = bake.state, bake.error, bake.job
if bake.state != "done":
    np.savez(out_path, log=json.dumps(log))
    raise SystemExit(f"bake failed: {bake.error}")
modifier = obj.modifiers["rigless bake"]
log["modifier"] = {"type": modifier.type, "cache_format": modifier.cache_format, "filepath": modifier.filepath,
                   "frame_start": modifier.frame_start}
log["frame_range"] = (scn.frame_start, scn.frame_end)
played = []
for frame in range(scn.frame_start, scn.frame_start + len(bake.frames)):
    scn.frame_set(frame)
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    m = evaluated.to_mesh()
    played.append(positions(m))
    evaluated.to_mesh_clear()
log["pc2_path"] = bake.path
log["pc2_header_start"], log["pc2_header_rate"] = pc2.read_pc2(bake.path)[1:]

ok(bpy.ops.rigless.disconnect(), "disconnect")
bpy.ops.preferences.addon_disable(module="rigless_bridge")
log["unregistered"] = not hasattr(bpy.types, "RIGLESS_PT_panel") and not hasattr(bpy.types.Scene, "rigless")
np.savez(out_path, log=json.dumps(log), rest=rest, deformed=deformed, dragged=dragged, restored=restored,
         played=np.stack(played), matrix_world=np.array([list(r) for r in obj.matrix_world]))
print("blender session done")
