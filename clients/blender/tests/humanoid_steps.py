"""The humanoid half of the scripted Blender session (issue 30), run by ``blender_session.py``.

In a new, unsaved file: the generated biped (a Y-up OBJ) turned 45 degrees is rigged, rigged
again with hints and accepted; it walks with the rig's settings and in place with hold and lift;
a path curve is mapped; its caches move beside the .blend when it is saved; a BVH is retargeted;
a linked duplicate is refused; vertices deleted during live editing, before a bake and while
one runs are caught; a second engine, started and killed here, is lost during live editing and
during a bake, then comes back; a slow engine's timeout is told from a missing one.
"""

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import bpy
import numpy as np

#: The session module (``blender_session.py``): its helpers, ``log``, ``arrays`` and the add-on ``rb``.
S = None


def run(session):
    """Run the steps with ``session``'s helpers."""
    global S
    S = session
    humanoid()


def stop_engines():
    """Kill the second engines still running (the session ends, whatever failed)."""
    for proc in list(ENGINES):
        kill(proc)


BIPED = "biped"


def biped():
    return bpy.data.objects[BIPED]


def group_table(obj):
    """``{group: {vertex id: weight}}`` of ``obj``'s vertex groups."""
    table = {g.name: {} for g in obj.vertex_groups}
    for v in obj.data.vertices:
        for g in v.groups:
            table[obj.vertex_groups[g.group].name][v.index] = round(g.weight, 5)
    return table


def finish(runner, what, timeout=240):
    S.tick(runner, lambda: runner.state in ("done", "failed"), what, timeout=timeout)
    return runner


#: Second engines started and not killed yet (killed when the session ends, whatever happens).
ENGINES = []


def start_engine2():
    """Start the second engine (on the same endpoint each time); returns its process once it answers."""
    proc = subprocess.Popen(S.CONFIG["engine2"]["command"], cwd=S.CONFIG["repo"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    ENGINES.append(proc)
    deadline = time.monotonic() + 60
    while True:
        health = S.rb.remote.engine_health(S.CONFIG["engine2"]["endpoint"], wait=0.5)
        if health is not None and "pong" in health:
            return proc
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError("the second engine did not start")


def kill(proc):
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    ENGINES.remove(proc)


def scene():
    """The current scene (a new file, undo and redo make new scene data)."""
    return bpy.context.scene


def humanoid():
    @S.step("humanoid_import")
    def _():
        S.NAME = BIPED  # fingerprint() and shown() look at the biped now
        bpy.ops.wm.read_homefile(use_empty=True)
        assert bpy.ops.wm.obj_import(filepath=S.CONFIG["biped"]) == {"FINISHED"}
        obj = biped()
        obj.rotation_euler[2] = math.radians(45.0)  # turned: the rig must find its own front
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
        bpy.context.view_layer.update()
        S.log["biped_world"] = [list(r) for r in obj.matrix_world]
        S.rb.prefs.get().workspace = ""   # the rig's groups come through the protocol, not the folder
        S.log["unsaved"] = bpy.data.filepath

    @S.step("rig")
    def _():
        S.undoable("rig_humanoid")
        S.log["rig_status"] = S.rb.session.current.status
        obj = biped()
        S.arrays["biped_rest"] = S.positions(obj.data.shape_keys.reference_key.data)
        S.arrays["biped_faces"] = S.rb.meshdata.triangles(obj.data)
        S.log["rig_groups"] = group_table(obj)
        S.log["rig_joint_empties"] = {o[S.rb.rigging.JOINT]: list(S.rb.empties.matrix(o.matrix_world)[:3, 3])
                                    for o in S.rb.rigging.joint_empties(obj)}
        S.log["rig_state"] = S.rb.rigging.state(obj)
        S.log["drawn_rig"] = S.draw(S.rb.ui.RIGLESS_PT_panel)
        settings = scene().rigless
        settings.rig_hints, settings.rig_up = True, (0.0, 0.0, 1.0)
        front = np.array(S.log["rig_state"]["front"])  # object space, from the detection
        W = np.array(S.log["biped_world"])[:3, :3]
        settings.rig_front = tuple(W @ front / np.linalg.norm(W @ front))
        S.op("rig_humanoid")
        S.log["rig_hinted"] = S.rb.rigging.state(biped())
        settings.rig_hints = False
        S.undoable("rig_accept")
        obj = biped()  # undo and redo made new data
        S.log["rig_accepted"] = {"state": S.rb.rigging.state(obj)["state"], "joints": len(S.rb.rigging.joint_empties(obj)),
                               "handle_empties": sorted(S.rb.empties.bound(obj, obj["rigless_handles"]))}

    @S.step("rig_walk")
    def _():
        S.log["path_world"] = [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0]]
        settings, sc = scene().rigless, scene()
        sc.frame_start, sc.frame_end, sc.render.fps = 1, 2, 24
        settings.steps, settings.bake_refine, settings.bake_to = 2, 0, "MESH_CACHE"
        S.log["rig_walk_defaults"] = {k: getattr(settings, k) for k in ("left_foot", "right_foot", "root", "walk_axes",
                                                                       "in_place", "lift", "hold")}
        runner = S.bake("bake_walk")
        S.log["rig_walk"] = {"job": runner.job, "args": runner.args, "figures": runner.figures, "path": runner.path,
                           "modifier": biped().modifiers[S.rb.results.BAKE_MODIFIER].filepath}
        S.arrays["rig_walk_played_world"] = np.stack([to_world_of(biped(), P) for P in S.play(len(runner.frames))])
        S.arrays["biped_rest_world"] = to_world_of(biped(), S.positions(biped().data.shape_keys.reference_key.data))
        settings = scene().rigless  # undo and redo made new scene data
        settings.in_place, settings.lift, settings.hold = True, 0.05, "left_elbow_flexion=0.5"
        runner = finish(op_bake("bake_walk"), "in-place walk")
        S.log["in_place_walk"] = {"job": runner.job, "args": runner.args, "state": runner.state, "error": runner.error,
                                "figures": runner.figures}
        settings.in_place, settings.lift, settings.hold = False, 0.0, ""
        curve = bpy.data.curves.new("path", "CURVE")
        spline = curve.splines.new("POLY")
        spline.points.add(1)
        for point, xyz in zip(spline.points, S.log["path_world"]):
            point.co = (*xyz, 1.0)
        path = bpy.data.objects.new("path", curve)
        scene().collection.objects.link(path)
        settings.walk_path = path
        S.log["path_request"] = S.rb.bake.walk_request(biped(), settings, scene())["path"]
        settings.walk_path = None
        bpy.data.objects.remove(path)

    @S.step("save_caches")
    def _():
        waiting = S.log["rig_walk"]["modifier"]
        blend = S.work / f"{BIPED}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend))
        path = biped().modifiers[S.rb.results.BAKE_MODIFIER].filepath
        S.log["caches_saved"] = {"waiting": waiting, "waiting_left": os.path.exists(waiting), "path": path,
                               "beside": sorted(p.name for p in (S.work / "rigless_cache").iterdir())}

    @S.step("retarget")
    def _():
        S.rb.prefs.get().workspace = S.CONFIG["workspace"]   # clips must lie in the engine's workspace
        settings = scene().rigless
        settings.clip = S.CONFIG["clip"]
        S.log["clip_takes"] = S.rb.clips.takes(S.CONFIG["clip"])
        settings.take = S.log["clip_takes"][0]
        runner = S.bake("bake_retarget")
        settings = scene().rigless
        S.log["retarget"] = {"job": runner.job, "args": runner.args, "figures": runner.figures,
                           "path": biped().modifiers[S.rb.results.BAKE_MODIFIER].filepath,
                           "beside": sorted(p.name for p in (S.work / "rigless_cache").iterdir())}
        S.arrays["retarget_played"] = S.play(len(runner.frames))
        settings.clip = str(S.work / "outside.bvh")
        Path(settings.clip).write_text(Path(S.CONFIG["clip"]).read_text())
        S.log["retarget_outside"] = S.failure("bake_retarget")

    @S.step("shared_mesh")
    def _():
        twin = biped().copy()  # a linked duplicate: the same mesh datablock
        twin.name = "twin"
        scene().collection.objects.link(twin)
        S.log["shared"] = {name: S.failure(name) for name in ("send_mesh", "live_start", "bake_walk")}
        bpy.data.objects.remove(twin)

    @S.step("topology")
    def _():
        obj = biped()
        S.op("live_start")
        runner = S.rb.session.current.live
        keys_before = [k.name for k in obj.data.shape_keys.key_blocks]
        settings = scene().rigless
        delete_vertices(obj, 40)  # "delete an eye"
        for _ in range(3):
            runner.tick()
        S.log["topology_live"] = {"running": runner.running, "error": runner.error, "status": S.rb.session.current.status}
        refused = {}
        for target in ("SHAPE_KEYS", "MESH_CACHE"):
            settings.bake_to = target
            refused[target] = S.failure("bake_walk")
        S.log["topology_bakes"] = refused
        S.log["topology_keys"] = [keys_before, [k.name for k in obj.data.shape_keys.key_blocks]]
        S.op("send_mesh")  # sending again makes it whole
        settings.bake_to = "SHAPE_KEYS"
        S.op("bake_walk")
        runner = S.rb.session.current.bakes[-1]
        finish(runner, "walk after sending again")
        S.log["topology_after_send"] = [runner.state, [k.name for k in obj.data.shape_keys.key_blocks][-1]]
        S.op("bake_walk")
        runner = S.rb.session.current.bakes[-1]
        delete_vertices(obj, 10)  # edited while the job runs: its landing writes nothing
        keys = [k.name for k in obj.data.shape_keys.key_blocks]
        finish(runner, "walk landing on an edited mesh")
        S.log["topology_landing"] = {"state": runner.state, "error": runner.error, "status": S.rb.session.current.status,
                                   "keys_unchanged": keys == [k.name for k in obj.data.shape_keys.key_blocks]}
        S.op("send_mesh")

    @S.step("lost_engine")
    def _():
        preferences = S.rb.prefs.get()
        preferences.endpoint, preferences.workspace, preferences.timeout = (S.CONFIG["engine2"]["endpoint"],
                                                                            S.CONFIG["engine2"]["workspace"], 2.0)
        proc = start_engine2()
        S.op("connect")
        S.op("send_mesh")
        S.op("live_start")
        runner = S.rb.session.current.live
        S.tick(runner, lambda: runner.applied >= 1 or runner.error, "live on engine 2")
        hand = S.rb.empties.handle_empty(biped(), "left_hand")
        kill(proc)
        hand.location = tuple(np.add(hand.location, (0.05, 0.0, 0.05)))
        bpy.context.view_layer.update()
        start = time.monotonic()
        while runner.running and time.monotonic() - start < 5:
            runner.tick()
            time.sleep(0.02)
        S.log["lost_live"] = {"seconds": time.monotonic() - start, "running": runner.running, "error": runner.error,
                            "status": S.rb.session.current.status, "in_flight_sent": runner.sent["deform"]}
        S.log["lost_send"] = S.failure("send_mesh")
        proc = start_engine2()
        S.op("connect")
        S.op("send_mesh")
        S.log["recovered_status"] = S.rb.session.current.status
        scene().rigless.bake_refine = 2  # long enough to be killed while it runs
        scene().rigless.steps = 6
        S.op("bake_walk")
        runner = S.rb.session.current.bakes[-1]
        S.tick(runner, lambda: runner.state == "running" or runner.state in ("done", "failed"), "walk to run")
        kill(proc)
        start = time.monotonic()
        S.tick(runner, lambda: runner.state in ("done", "failed"), "lost S.bake", timeout=10)
        S.log["lost_bake"] = {"seconds": time.monotonic() - start, "state": runner.state, "error": runner.error,
                            "status": S.rb.session.current.status}
        proc = start_engine2()
        S.op("connect")
        S.op("send_mesh")
        S.log["recovered_again"] = S.rb.session.current.status
        S.rb.session.current.timeout = 1e-4  # an engine slower than the timeout: it still answers ping
        zero = dict(S.rb.health.UPLOAD_SECONDS)
        S.rb.health.UPLOAD_SECONDS.update(vertex=0.0, face=0.0, rig_vertex=0.0)
        S.log["slow_send"] = S.failure("send_mesh")
        S.rb.health.UPLOAD_SECONDS.update(zero)
        kill(proc)
        preferences.endpoint, preferences.workspace, preferences.timeout = S.endpoint, S.CONFIG["workspace"], 5.0
        S.op("connect")


def delete_vertices(obj, count):
    """Delete ``obj``'s first ``count`` vertices in Object Mode, as a modelling edit would."""
    import bmesh

    bm = bmesh.new()
    bm.from_mesh(obj.data)
    bm.verts.ensure_lookup_table()
    bmesh.ops.delete(bm, geom=list(bm.verts[:count]), context="VERTS")
    bm.to_mesh(obj.data)
    bm.free()
    obj.data.update()


def to_world_of(obj, P):
    W = np.array([list(r) for r in obj.matrix_world])
    return P @ W[:3, :3].T + W[:3, 3]


def op_bake(name, **props):
    S.op(name, **props)
    return S.rb.session.current.bakes[-1]
