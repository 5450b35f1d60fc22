"""A scripted Blender session for tests/clients/test_blender.py, run by Blender's Python (bpy as a module).

Installs the extension zip as a user would (``extensions.package_install_files``), imports a Y-up
OBJ with vertex groups, then goes through the bridge: send, live deform, store a pose, drag until
it settles, send while posed, restore rest, bake a walk, keyframed empties and animated pose
weights, save and reload. Operators run as buttons do (with an undo push) and each is undone
and redone. What Blender showed goes to ``OUT.npz``; the log says which step failed, if one did.

Then ``humanoid_steps.py`` goes on in a new unsaved file with a humanoid (``CONFIG["biped"]``):
the rig, walks from it, retargeting, caches, a shared mesh, topology changes and a second engine
(``CONFIG["engine2"]``) lost and recovered.

Usage: ``python blender_session.py ENDPOINT EXTENSION_ZIP OUT.npz WORK_DIR CONFIG.json``
"""

import hashlib
import importlib
import json
import math
import sys
import time
import traceback
import types
from pathlib import Path

import bpy
import numpy as np

import humanoid_steps  # beside this script

endpoint, extension_zip, out_path, work = sys.argv[1:5]
work = Path(work)
CONFIG = json.loads(Path(sys.argv[5]).read_text())
log = {"steps": {}, "undo": {}}
arrays = {}
NAME = "walker"


# -- helpers ---------------------------------------------------------------------------------

def walker():
    return bpy.data.objects[NAME]


def failure(name, **props):
    """Run operator ``name`` expecting it to fail; returns ``(its error report, the status line)``."""
    try:
        result = getattr(bpy.ops.rigless, name)("EXEC_DEFAULT", **props)
        report = f"no error: {sorted(result)}"
    except RuntimeError as exc:  # what Blender makes of an operator's error report
        report = str(exc)
    return report, rb.session.current.status


def positions(points):
    V = np.empty(len(points) * 3, dtype=np.float32)
    points.foreach_get("co", V)
    return V.reshape(-1, 3)


def shown():
    """``(n,3)`` what the walker shows now: its evaluated mesh, object space."""
    obj = walker()
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    try:
        return positions(mesh.vertices)
    finally:
        evaluated.to_mesh_clear()


def to_world(P):
    W = np.array([list(r) for r in walker().matrix_world])
    return P @ W[:3, :3].T + W[:3, 3]


def digest(values):
    return hashlib.sha1(np.ascontiguousarray(values).tobytes()).hexdigest()[:12]


def fingerprint():
    """What the scene holds for the walker, to compare before an operator, after it and after undo."""
    obj = walker()
    keys = obj.data.shape_keys
    return {
        "objects": sorted(o.name for o in bpy.data.objects),
        "keys": {k.name: [digest(positions(k.data)), k.mute] for k in keys.key_blocks} if keys else {},
        "modifiers": [[m.name, m.show_viewport] for m in obj.modifiers],
        "handles": list(obj.get("rigless_handles", [])),
        "poses": [p.name for p in obj.rigless.poses],
        "display": obj.rigless.display,
        "empties": {o.name: digest(np.array([list(r) for r in o.matrix_world])) for o in bpy.data.objects
                    if o.type == "EMPTY"},
        "mesh": digest(positions(obj.data.vertices)),
        "frame_end": bpy.context.scene.frame_end,
    }


def op(name, undo=False, **props):
    """Run ``bpy.ops.rigless.<name>``; ``undo`` as a button does (Blender pushes an undo step)."""
    result = getattr(bpy.ops.rigless, name)("EXEC_DEFAULT", undo, **props)
    if result != {"FINISHED"}:
        raise RuntimeError(f"{name} returned {result} (status: {rb.session.current and rb.session.current.status})")


def undo_check(name, before, after):
    """Undo must bring ``before`` back, redo ``after``; logs what happened under ``name``."""
    bpy.ops.ed.undo()
    undone = fingerprint()
    bpy.ops.ed.redo()
    redone = fingerprint()
    log["undo"][name] = {"changed": before != after, "undone": undone == before, "redone": redone == after}


def undoable(name, **props):
    """Run operator ``name`` as a button does, then check that undo and redo work on it."""
    bpy.ops.ed.undo_push(message=f"before {name}")
    before = fingerprint()
    op(name, undo=True, **props)
    undo_check(name, before, fingerprint())


def tick(runner, done, what, timeout=120.0):
    """Tick ``runner`` as Blender's timer would, until ``done()``; returns the slowest tick (s)."""
    slowest, deadline = 0.0, time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} did not finish within {timeout} s (status: {rb.session.current.status})")
        start = time.monotonic()
        runner.tick()
        slowest = max(slowest, time.monotonic() - start)
        time.sleep(0.005)
    return slowest


def bake(name, in_edit_mode=False, **props):
    """Run a bake operator, tick its job until it lands; checks undo of the landing. Returns the runner.

    ``in_edit_mode``: the walker is in Edit Mode while the job runs; the bake must wait for Object Mode.
    """
    bpy.ops.ed.undo_push(message=f"before {name}")
    op(name, undo=True, **props)
    runner = rb.session.current.bakes[-1]
    if in_edit_mode:
        bpy.ops.object.mode_set(mode="EDIT")
        tick(runner, lambda: runner.state in ("landing", "failed"), name)
        for _ in range(3):
            runner.tick()
        log["edit_mode_bake"] = {"state": runner.state, "status": rb.session.current.status}
        bpy.ops.object.mode_set(mode="OBJECT")
    before = fingerprint()
    tick(runner, lambda: runner.state in ("done", "failed"), name, timeout=240)
    if runner.state != "done":
        raise RuntimeError(f"{name} failed: {runner.error}")
    undo_check(":".join([name, *props.values()]), before, fingerprint())
    return runner


def play(count):
    """``(count, n, 3)``: what the walker shows on frames ``frame_start ..``."""
    scene = bpy.context.scene
    frames = []
    for frame in range(scene.frame_start, scene.frame_start + count):
        scene.frame_set(frame)
        frames.append(shown())
    return np.stack(frames)


class Layout:
    """Stands in for a UILayout: a draw function's props and operators must exist."""

    def __init__(self, seen):
        self.seen = seen

    def prop(self, data, name, **_):
        assert name in data.bl_rna.properties, f"drawn property {name} is not a property of {data}"
        self.seen.append(name)

    def operator(self, idname, **_):
        module, name = idname.split(".")
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        self.seen.append(idname)
        props = rna.properties.keys()

        class Properties:
            def __setattr__(self, key, value):
                assert key in props, f"{idname} has no property {key}"

        return Properties()

    def menu(self, idname, **_):
        assert hasattr(bpy.types, idname), idname
        self.seen.append(idname)

    def label(self, **_):
        pass

    def separator(self, **_):
        pass

    def box(self):
        return self

    row = box


def draw(cls):
    """Names of the props and operators ``cls.draw`` shows now."""
    seen = []
    cls.draw(types.SimpleNamespace(layout=Layout(seen)), bpy.context)
    return seen


def step(name):
    """Decorator: run the function now as the session step ``name``, timing it."""
    def run(fn):
        start = time.monotonic()
        fn()
        log["steps"][name] = round(time.monotonic() - start, 3)
    return run


def two_legged_sheet(width=0.6, height=1.2, spacing=0.05, gap=(0.2, 0.4), crotch=0.6):
    """A sheet shaped like the letter n in the OBJ's (x, y) plane, y up: two legs joined at the top."""
    nx, ny = round(width / spacing) + 1, round(height / spacing) + 1
    x, y = np.meshgrid(np.linspace(0, width, nx), np.linspace(0, height, ny), indexing="ij")
    V = np.c_[x.ravel(), y.ravel(), np.zeros(nx * ny)]
    i, k = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + k).ravel()
    quads = np.c_[a, a + ny, a + ny + 1, a + 1]
    centre = V[quads].mean(axis=1)
    quads = quads[~((centre[:, 0] > gap[0]) & (centre[:, 0] < gap[1]) & (centre[:, 1] < crotch))]
    used = np.unique(quads)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[quads]


def main():
    @step("install")
    def _():
        global rb
        bpy.ops.wm.read_factory_settings(use_empty=True)
        result = bpy.ops.extensions.package_install_files(filepath=extension_zip, repo="user_default",
                                                          enable_on_install=True)
        log["install"] = sorted(result)
        log["package"] = package = "bl_ext.user_default.rigless_bridge"
        rb = importlib.import_module(package)
        for name in ("operators", "results", "session", "ui", "prefs", "live", "bake", "remote", "pc2",
                     "meshdata", "rigging", "clips", "health"):
            importlib.import_module(f"{package}.{name}")
        import msgpack
        import zmq

        log["zmq_file"], log["msgpack_file"] = zmq.__file__, msgpack.__file__
        log["extensions_dir"] = bpy.utils.user_resource("EXTENSIONS")
        log["client_module"] = rb.remote.client.__name__
        log["blender"], log["numpy"] = bpy.app.version_string, np.__version__
        log["bl_options"] = {cls.bl_idname: sorted(cls.bl_options) for cls in rb.operators.CLASSES}
        log["drag_modes"] = [rb.live.STEP_MODE, rb.live.SETTLE_MODE]
        log["menus"] = [name for name in rb.ui.MENUS
                        if rb.ui._menu_entry in getattr(bpy.types, name)._dyn_ui_initialize()]
        log["scene_settings"] = sorted(bpy.types.Scene.bl_rna.properties["rigless"].fixed_type.properties.keys())
        preferences = rb.prefs.get()
        log["preferences"] = sorted(k for k in preferences.bl_rna.properties.keys() if k != "rna_type")
        preferences.endpoint = endpoint
        log["drawn_disconnected"] = draw(rb.ui.RIGLESS_PT_panel)

    @step("import")
    def _():
        V, Q = two_legged_sheet()
        obj_path = work / f"{NAME}.obj"
        obj_path.write_text(f"o {NAME}\n" + "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in V)
                            + "".join(f"f {a + 1} {b + 1} {c + 1} {d + 1}\n" for a, b, c, d in Q))
        assert bpy.ops.wm.obj_import(filepath=str(obj_path)) == {"FINISHED"}
        obj = walker()
        log["import_rotation_deg"] = [math.degrees(a) for a in obj.rotation_euler]
        obj.location = (1.0, 2.0, 0.5)
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
        P = positions(obj.data.vertices)
        groups = {
            "left_foot": (P[:, 0] >= 0.4 - 1e-6) & (P[:, 1] <= 0.1 + 1e-6),
            "right_foot": (P[:, 0] <= 0.2 + 1e-6) & (P[:, 1] <= 0.1 + 1e-6),
            "hips": P[:, 1] >= 1.1 - 1e-6,
            "mask": P[:, 1] >= 0.8 - 1e-6,  # a painted group that is no handle
            "spare": np.zeros(len(P), bool),  # an empty group
        }
        for name, mask in groups.items():
            group = obj.vertex_groups.new(name=name)
            for vid in np.flatnonzero(mask):
                rigidity = 0.5 if name == "hips" and P[vid, 1] < 1.15 - 1e-6 else 1.0
                group.add([int(vid)], rigidity, "REPLACE")
        obj.rigless.handle_groups = "*_foot, hips, spare"
        bpy.context.view_layer.update()
        arrays["original"] = P.copy()
        arrays["faces"] = Q

    @step("connect_send")
    def _():
        op("connect")
        log["status_connected"] = rb.session.current.status
        undoable("add_empties")
        undoable("send_mesh")
        log["status_sent"] = rb.session.current.status
        obj = walker()
        log["handles"] = list(obj["rigless_handles"])
        log["shape_keys"] = [k.name for k in obj.data.shape_keys.key_blocks]
        log["hips_rest"] = list(rb.empties.rest(rb.empties.handle_empty(obj, "hips"))[:3, 3])
        log["drawn_connected"] = draw(rb.ui.RIGLESS_PT_panel) + draw(rb.ui.RIGLESS_MT_object)

    move, turn, lift = (0.1, 0.05, -0.2), 20.0, np.array([0.1, 0.1, -0.05])

    @step("live")
    def _():
        hips = rb.empties.handle_empty(walker(), "hips")
        hips.location = tuple(np.add(hips.location, move))
        hips.rotation_euler = (0.0, 0.0, math.radians(turn))
        bpy.context.view_layer.update()
        bpy.context.scene.rigless.live_mode = "DEFORM"
        walker().rigless.display = "OFF"  # the bridge was off: starting live turns it on
        undoable("live_start")
        before_live = fingerprint()
        runner = rb.session.current.live
        log["live_slowest_tick"] = tick(runner, lambda: runner.applied >= 1, "live deform")
        log["live_error"] = runner.error
        arrays["deformed"] = shown()
        sent = dict(runner.sent)
        for _ in range(5):
            runner.tick()
        log["live_quiet"] = not runner.in_flight and runner.sent == sent
        op("live_stop", undo=True)  # undo after live editing goes back to before it
        undo_check("live_stop", before_live, fingerprint())
        arrays["mesh_after_live"] = positions(walker().data.vertices)
        arrays["basis_after_live"] = positions(walker().data.shape_keys.reference_key.data)
        log["move"], log["turn_deg"], log["turn_axis"] = move, turn, (0, 0, 1)

    @step("store_pose")
    def _():
        bpy.context.scene.rigless.pose_name = "lean"
        undoable("store_pose")

    @step("drag")
    def _():
        # a second pose whose handle motion is not orthogonal to the first: one search step per
        # move cannot find the blend of both, the converging search can
        hips = rb.empties.handle_empty(walker(), "hips")
        rest = np.array(log["hips_rest"])
        hips.location, hips.rotation_euler = tuple(rest + lift), (0.0, 0.0, 0.0)
        bpy.context.view_layer.update()
        bpy.context.scene.rigless.pose_name = "lift"
        op("store_pose")
        hips.location = tuple(rest + 0.5 * np.add(move, lift))
        bpy.context.view_layer.update()
        settings = bpy.context.scene.rigless
        settings.live_mode, settings.settle_delay = "DRAG", 0.1
        op("live_start")
        runner = rb.session.current.live
        tick(runner, lambda: runner.applied >= 1 or runner.error, "drag step")
        log["drag_step"] = {"error_text": runner.error, **runner.drag}
        log["drawn_drag"] = draw(rb.ui.RIGLESS_PT_panel)
        start = time.monotonic()
        tick(runner, lambda: (runner.drag or {}).get("settled") or runner.error, "drag settle")
        log["settle_seconds"] = time.monotonic() - start
        log["drag_settled"] = {"error_text": runner.error, **runner.drag}
        sent = dict(runner.sent)
        for _ in range(10):
            runner.tick()
            time.sleep(0.02)
        log["drag_sent"], log["drag_quiet"] = sent, runner.sent == sent
        arrays["dragged"] = shown()
        op("live_stop")

    @step("display")
    def _():
        walker().rigless.display = "OFF"
        arrays["display_off"] = shown()
        walker().rigless.display = "LIVE"
        arrays["display_live"] = shown()

    @step("send_posed")
    def _():
        op("send_mesh")
        obj = walker()
        log["hips_rest_after_posed_send"] = list(rb.empties.rest(rb.empties.handle_empty(obj, "hips"))[:3, 3])
        arrays["basis_after_posed_send"] = positions(obj.data.shape_keys.reference_key.data)
        undoable("restore_rest")
        arrays["restored"] = shown()
        hips = rb.empties.handle_empty(walker(), "hips")
        log["hips_after_restore"] = list(rb.empties.rest(hips)[:3, 3]), list(hips.location)

    @step("walk_bad_foot")
    def _():
        settings = bpy.context.scene.rigless
        settings.left_foot = "spare"
        try:
            op("bake_walk")
            log["walk_bad_foot"] = "no error"
        except RuntimeError as exc:
            log["walk_bad_foot"] = str(exc)
        settings.left_foot = "left_foot"

    @step("bake_walk")
    def _():
        settings, scene = bpy.context.scene.rigless, bpy.context.scene
        settings.right_foot, settings.root = "right_foot", "hips"
        settings.steps, settings.step_length, settings.cadence = 2, 0.15, 2.0
        settings.cache_dir, settings.bake_to = str(work / "cache"), "MESH_CACHE"
        log["walk_axes_default"] = [list(settings.up), list(settings.direction), settings.walk_axes]
        settings.walk_axes = "SET"  # the sheet has no rig: world up +Z, walking toward -Y
        scene.frame_start, scene.frame_end, scene.render.fps = 1, 2, 24
        runner = bake("bake_walk")
        log["walk"] = {"job": runner.job, "path": runner.path, "figures": runner.figures,
                       "status": rb.session.current.status}
        arrays["walk_cache"], *log["walk"]["cache_timing"] = rb.pc2.read_pc2(runner.path)
        modifier = walker().modifiers[rb.results.BAKE_MODIFIER]
        log["walk_modifier"] = {"type": modifier.type, "cache_format": modifier.cache_format,
                                "index": list(walker().modifiers).index(modifier)}
        log["walk_frame_range"] = [bpy.context.scene.frame_start, bpy.context.scene.frame_end]
        arrays["walk_played"] = play(len(runner.frames))
        arrays["walk_played_world"] = to_world(arrays["walk_played"])
        arrays["rest_world"] = to_world(arrays["original"])
        log["drawn_baked"] = draw(rb.ui.RIGLESS_PT_panel)

    frames = 6
    key_move = np.array([0.05, 0.1, 0.0])

    @step("bake_handles")
    def _():
        scene = bpy.context.scene
        scene.frame_start, scene.frame_end = 1, frames
        hips = rb.empties.handle_empty(walker(), "hips")
        rest = np.array(hips.location)
        for f in range(1, frames + 1):
            hips.location = tuple(rest + key_move * (f - 1) / (frames - 1))
            hips.keyframe_insert("location", frame=f)
        scene.rigless.bake_to = "SHAPE_KEYS"
        scene.rigless.bake_refine = 0  # the paper's solve: frames compare with interactive deforms
        runner = bake("bake_timeline", in_edit_mode=True, source="HANDLES")
        log["handles_bake"] = {"job": runner.job, "key_move": key_move.tolist(), "frames": frames,
                               "keys": [k.name for k in walker().data.shape_keys.key_blocks],
                               "modifiers": [m.name for m in walker().modifiers]}
        arrays["handles_played"] = play(frames)
        bpy.context.scene.frame_set(3)  # undo and redo made new scene data
        walker().rigless.display = "OFF"
        arrays["handles_off"] = shown()
        walker().rigless.display = "BAKE"

    @step("bake_poses")
    def _():
        scene = bpy.context.scene
        scene.frame_set(frames)  # the hips empty at its last key: store that as pose "lean"
        scene.rigless.pose_name = "lean"
        op("store_pose")
        obj = walker()
        for f in range(1, frames + 1):
            obj.rigless.poses["lean"].weight = (f - 1) / (frames - 1)
            obj.keyframe_insert('rigless.poses["lean"].weight', frame=f)
        scene.rigless.bake_to = "MESH_CACHE"
        runner = bake("bake_timeline", source="POSES")
        log["poses_bake"] = {"job": runner.job, "weights": [(f - 1) / (frames - 1) for f in range(1, frames + 1)],
                             "path": runner.path, "cache_files": sorted(p.name for p in (work / "cache").iterdir()),
                             "keys": [k.name for k in walker().data.shape_keys.key_blocks],
                             "modifiers": [m.name for m in walker().modifiers]}
        arrays["poses_played"] = play(frames)

    @step("reload")
    def _():
        blend = str(work / f"{NAME}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        bpy.ops.wm.open_mainfile(filepath=blend)
        obj = walker()
        bpy.context.view_layer.objects.active = obj
        arrays["basis_reloaded"] = positions(obj.data.shape_keys.reference_key.data)
        log["reloaded"] = {"keys": [k.name for k in obj.data.shape_keys.key_blocks], "display": obj.rigless.display,
                           "poses": [p.name for p in obj.rigless.poses]}
        op("restore_rest")
        arrays["restored_reloaded"] = shown()

    humanoid_steps.run(sys.modules[__name__])

    @step("disable")
    def _():
        op("disconnect")
        bpy.ops.preferences.addon_disable(module=log["package"])
        log["unregistered"] = {
            "panel": hasattr(bpy.types, "RIGLESS_PT_panel"),
            "scene": hasattr(bpy.types.Scene, "rigless"), "object": hasattr(bpy.types.Object, "rigless"),
            "save_handlers": [f.__name__ for f in bpy.app.handlers.save_pre
                              if getattr(f, "__module__", "").startswith(log["package"])],
            "menus": [name for name in ("VIEW3D_MT_object", "VIEW3D_MT_object_context_menu")
                      if any(getattr(f, "__module__", "").startswith(log["package"])
                             for f in getattr(bpy.types, name)._dyn_ui_initialize())]}


rb = None
try:
    main()
    log["ok"] = True
except Exception:
    log["ok"] = False
    log["failed_after"] = list(log["steps"])
    log["traceback"] = traceback.format_exc()
finally:
    humanoid_steps.stop_engines()
np.savez(out_path, log=json.dumps(log, default=lambda o: np.asarray(o).tolist()), **arrays)
print("blender session", "done" if log["ok"] else f"FAILED:\n{log['traceback']}")
sys.exit(0 if log["ok"] else 1)
