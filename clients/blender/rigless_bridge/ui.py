"""Blender UI of the bridge: settings, operators and the sidebar panel (3D View > N > rigless)."""

import importlib
import os
import subprocess
import sys
import tempfile

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty,
                       PointerProperty, StringProperty)

DEPENDENCIES = ("pyzmq", "msgpack")


def _live():
    """The runtime module, or None when pyzmq/msgpack are missing (the panel offers to install them)."""
    try:
        return importlib.import_module(f"{__package__}.live")
    except ImportError:
        return None


def _missing():
    missing = []
    for module, package in (("zmq", "pyzmq"), ("msgpack", "msgpack"), ("numpy", "numpy")):
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(package)
    return missing


class RiglessSettings(bpy.types.PropertyGroup):
    endpoint: StringProperty(name="Endpoint", default="tcp://127.0.0.1:5557",
                             description="The engine's request endpoint (rigless serve --endpoint)")
    server_key: StringProperty(name="Server key", subtype="FILE_PATH",
                               description="CURVE: the engine's public key file (rigless keys); empty for loopback")
    client_key: StringProperty(name="Client key", subtype="FILE_PATH",
                               description="CURVE: this client's secret key file (rigless keys)")
    timeout: FloatProperty(name="Timeout", default=5.0, min=0.1, unit="TIME_ABSOLUTE",
                           description="Seconds to wait for one-off commands (connect, send)")
    pin_unconstrained: BoolProperty(name="Pin free parts", default=True,
                                    description="Hold mesh parts that no handle reaches instead of failing")
    live_mode: EnumProperty(name="Live", items=[
        ("DEFORM", "Deform", "Send the empties' transforms (deform)"),
        ("DRAG", "Drag to pose", "Pull the empties' rest points to them through the pose library (drag)")],
        default="DEFORM")
    interval: FloatProperty(name="Interval", default=1 / 30, min=0.005, max=1.0, unit="TIME_ABSOLUTE",
                            description="Seconds between live updates")
    pose_name: StringProperty(name="Pose", default="pose", description="Name of the pose to store")
    left_foot: StringProperty(name="Left foot", default="left_foot", description="Vertex group of the left foot")
    right_foot: StringProperty(name="Right foot", default="right_foot", description="Vertex group of the right foot")
    root: StringProperty(name="Root", default="", description="Optional vertex group that travels with the body")
    steps: IntProperty(name="Steps", default=4, min=1, max=200)
    step_length: FloatProperty(name="Step length", default=0.3, min=0.001, unit="LENGTH")
    slope_deg: FloatProperty(name="Slope", default=0.0, min=-59.0, max=59.0,
                             description="Ground slope in degrees along the walk; positive walks downhill")
    cadence: FloatProperty(name="Cadence", default=1.8, min=0.05, description="Steps per second")
    up: FloatVectorProperty(name="Up", default=(0.0, 0.0, 1.0), size=3, description="Up axis, object space")
    direction: FloatVectorProperty(name="Direction", default=(0.0, -1.0, 0.0), size=3,
                                   description="Walking direction, object space")
    cache_dir: StringProperty(name="Cache folder", subtype="DIR_PATH", default="",
                              description="Where baked PC2 files go; default //rigless_cache or a temporary folder")


def _settings(context):
    return context.scene.rigless


def _curve(settings):
    live = _live()
    return live.remote.curve_option(bpy.path.abspath(settings.server_key) if settings.server_key else "",
                                    bpy.path.abspath(settings.client_key) if settings.client_key else "")


def _cache_dir(settings):
    if settings.cache_dir:
        return bpy.path.abspath(settings.cache_dir)
    if bpy.data.filepath:
        return bpy.path.abspath("//rigless_cache")
    return os.path.join(tempfile.gettempdir(), "rigless_cache")


class _EngineOperator:
    """Operators that need a connected engine and report its errors instead of raising them."""

    @classmethod
    def poll(cls, context):
        live = _live()
        return live is not None and live.session is not None

    def execute(self, context):
        live = _live()
        try:
            return self.run(context, live)
        except (live.remote.RemoteError, ValueError, KeyError) as exc:
            self.report({"ERROR"}, str(exc))
            if live.session is not None:
                live.session.status = f"error: {exc}"
            return {"CANCELLED"}


class _MeshOperator(_EngineOperator):
    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return super().poll(context) and obj is not None and obj.type == "MESH"


class RIGLESS_OT_connect(bpy.types.Operator):
    """Connect to a rigless engine (ping it)"""
    bl_idname = "rigless.connect"
    bl_label = "Connect"

    def execute(self, context):
        live = _live()
        if live is None:
            self.report({"ERROR"}, f"missing Python packages: {', '.join(_missing())}; use Install dependencies")
            return {"CANCELLED"}
        s = _settings(context)
        try:
            session = live.connect(s.endpoint, curve=_curve(s), timeout=s.timeout)
        except (live.remote.RemoteError, ValueError, OSError) as exc:
            self.report({"ERROR"}, f"cannot connect to {s.endpoint}: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, session.status)
        return {"FINISHED"}


class RIGLESS_OT_disconnect(_EngineOperator, bpy.types.Operator):
    """Stop live updates and bakes and close the connection"""
    bl_idname = "rigless.disconnect"
    bl_label = "Disconnect"

    def run(self, context, live):
        live.disconnect()
        return {"FINISHED"}


class RIGLESS_OT_send_mesh(_MeshOperator, bpy.types.Operator):
    """Send the active mesh (evaluated, object space) and one handle per vertex group"""
    bl_idname = "rigless.send_mesh"
    bl_label = "Send mesh and handles"

    def run(self, context, live):
        obj = context.active_object
        sent = live.send_mesh(obj, context.evaluated_depsgraph_get(), _settings(context).pin_unconstrained)
        live.session.status = (f"sent '{obj.name}': {sent['vertices']} vertices, "
                               f"handles {', '.join(sent['handles'])}")
        self.report({"INFO"}, live.session.status)
        return {"FINISHED"}


class RIGLESS_OT_add_empties(bpy.types.Operator):
    """Add an empty at the weighted centre of each vertex group that has none; move it to pose"""
    bl_idname = "rigless.add_empties"
    bl_label = "Add handle empties"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return _live() is not None and obj is not None and obj.type == "MESH" and len(obj.vertex_groups) > 0

    def execute(self, context):
        made = _live().add_empties(context.active_object)
        self.report({"INFO"}, f"added {len(made)} empties")
        return {"FINISHED"}


class RIGLESS_OT_live_start(_MeshOperator, bpy.types.Operator):
    """Stream the handle empties to the engine and show the deformed mesh, on a timer"""
    bl_idname = "rigless.live_start"
    bl_label = "Start live"

    def run(self, context, live):
        obj = context.active_object
        if "rigless_handles" not in obj:
            raise ValueError(f"send '{obj.name}' first")
        if live.session.live is not None:
            live.session.live.stop()
        bake = obj.modifiers.get(live.scene.BAKE_MODIFIER)
        if bake is not None:
            bake.show_viewport = False  # it would overwrite the live shape
        s = _settings(context)
        runner = live.LiveDeform(obj, mode=s.live_mode.lower(), interval=s.interval)
        live.session.live = runner
        live.start_timer(runner)
        live.session.status = f"live {runner.mode} on '{obj.name}'"
        return {"FINISHED"}


class RIGLESS_OT_live_stop(_EngineOperator, bpy.types.Operator):
    """Stop streaming (the mesh keeps its last shape)"""
    bl_idname = "rigless.live_stop"
    bl_label = "Stop live"

    def run(self, context, live):
        if live.session.live is not None:
            live.session.live.stop()
            live.session.live = None
        return {"FINISHED"}


class RIGLESS_OT_restore_rest(bpy.types.Operator):
    """Put the mesh back in the rest shape it had when it was sent"""
    bl_idname = "rigless.restore_rest"
    bl_label = "Restore rest shape"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return _live() is not None and obj is not None and obj.type == "MESH"

    def execute(self, context):
        live = _live()
        obj = context.active_object
        V = live.scene.rest_positions(obj)
        if V is None:
            self.report({"ERROR"}, f"'{obj.name}' has no stored rest shape; send it first")
            return {"CANCELLED"}
        if live.session is not None and live.session.live is not None:
            live.session.live.stop()
            live.session.live = None
        live.scene.set_positions(obj, V)
        return {"FINISHED"}


class RIGLESS_OT_store_pose(_MeshOperator, bpy.types.Operator):
    """Store the empties' current offsets as an example pose in the engine's pose library"""
    bl_idname = "rigless.store_pose"
    bl_label = "Store pose"

    def run(self, context, live):
        obj, name = context.active_object, _settings(context).pose_name
        steps = live.store_pose(obj, name)
        live.session.status = f"stored pose '{name}' ({steps} handle steps)"
        self.report({"INFO"}, live.session.status)
        return {"FINISHED"}


class RIGLESS_OT_bake_walk(_MeshOperator, bpy.types.Operator):
    """Run a walk job on the engine and bake it into a Mesh Cache (PC2) that plays without the engine"""
    bl_idname = "rigless.bake_walk"
    bl_label = "Bake walk"

    def run(self, context, live):
        obj, s = context.active_object, _settings(context)
        if "rigless_handles" not in obj:
            raise ValueError(f"send '{obj.name}' first")
        if live.session.live is not None:
            live.session.live.stop()
            live.session.live = None
        fps = context.scene.render.fps / context.scene.render.fps_base
        walk = {"left_foot": s.left_foot, "right_foot": s.right_foot, "steps": s.steps,
                "step_length": s.step_length, "slope_deg": s.slope_deg, "cadence": s.cadence,
                "fps": fps, "up": list(s.up), "direction": list(s.direction)}
        if s.root:
            walk["root"] = s.root
        runner = live.WalkBake(obj, walk, _cache_dir(s), frame_start=context.scene.frame_start)
        live.session.bakes = [b for b in live.session.bakes if b.state not in ("done", "failed", "cancelled")]
        live.session.bakes.append(runner)
        live.start_timer(runner)
        live.session.status = "walk job starting"
        return {"FINISHED"}


class RIGLESS_OT_install_dependencies(bpy.types.Operator):
    """Install pyzmq and msgpack into Blender's Python (user modules folder), without freezing the UI"""
    bl_idname = "rigless.install_dependencies"
    bl_label = "Install dependencies"

    queue = []
    process = None
    target = None

    def execute(self, context):
        cls = RIGLESS_OT_install_dependencies
        if cls.process is not None:
            return {"CANCELLED"}
        cls.target = target = bpy.utils.user_resource("SCRIPTS", path="modules", create=True)
        cls.queue = [[sys.executable, "-m", "ensurepip", "--upgrade"],
                     [sys.executable, "-m", "pip", "install", "--upgrade", "--target", target, *DEPENDENCIES]]
        cls.process = subprocess.Popen(cls.queue.pop(0))
        bpy.app.timers.register(_install_step, first_interval=1.0)
        self.report({"INFO"}, f"installing {', '.join(DEPENDENCIES)} into {target}")
        return {"FINISHED"}


def _install_step():
    """Timer: wait for the current install command, then start the next (ensurepip may fail harmlessly)."""
    cls = RIGLESS_OT_install_dependencies
    if cls.process is None or cls.process.poll() is None:
        return 1.0 if cls.process is not None else None
    if cls.queue:
        cls.process = subprocess.Popen(cls.queue.pop(0))
        return 1.0
    code, cls.process = cls.process.returncode, None
    if cls.target not in sys.path:  # a modules folder created just now is not on the path yet
        sys.path.append(cls.target)
    importlib.invalidate_caches()
    print(f"rigless: dependency install exited with {code}; missing now: {', '.join(_missing()) or 'nothing'}")
    return None


class RIGLESS_PT_panel(bpy.types.Panel):
    bl_label = "rigless"
    bl_idname = "RIGLESS_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "rigless"

    def draw(self, context):
        layout, s = self.layout, _settings(context)
        live = _live()
        if live is None:
            layout.label(text=f"Missing: {', '.join(_missing())}", icon="ERROR")
            busy = RIGLESS_OT_install_dependencies.process is not None
            layout.operator("rigless.install_dependencies",
                            text="Installing..." if busy else "Install dependencies", icon="IMPORT")
            return
        box = layout.box()
        box.prop(s, "endpoint")
        box.prop(s, "server_key")
        box.prop(s, "client_key")
        if live.session is None:
            box.operator("rigless.connect", icon="LINKED")
            box.label(text="not connected", icon="UNLINKED")
            return
        box.operator("rigless.disconnect", icon="UNLINKED")
        box.label(text=live.session.status, icon="INFO")

        box = layout.box()
        box.prop(s, "pin_unconstrained")
        box.operator("rigless.add_empties", icon="EMPTY_AXIS")
        box.operator("rigless.send_mesh", icon="EXPORT")

        box = layout.box()
        box.prop(s, "live_mode")
        box.prop(s, "interval")
        runner = live.session.live
        if runner is not None and runner.running:
            box.operator("rigless.live_stop", icon="PAUSE")
            latency = f"{runner.latency * 1000:.0f} ms" if runner.latency is not None else "-"
            box.label(text=f"{runner.applied} updates, last {latency}")
            if runner.drag:
                box.label(text=f"drag error {runner.drag.get('error', 0):.4f}")
        else:
            box.operator("rigless.live_start", icon="PLAY")
        box.operator("rigless.restore_rest", icon="LOOP_BACK")
        row = box.row()
        row.prop(s, "pose_name", text="")
        row.operator("rigless.store_pose")

        box = layout.box()
        box.label(text="Walk bake")
        for name in ("left_foot", "right_foot", "root", "steps", "step_length", "slope_deg", "cadence",
                     "up", "direction", "cache_dir"):
            box.prop(s, name)
        box.operator("rigless.bake_walk", icon="RENDER_ANIMATION")
        for bake in live.session.bakes[-3:]:
            box.label(text=f"{bake.state} {bake.progress:.0%}" + (f" {bake.error}" if bake.error else ""))


CLASSES = (RiglessSettings, RIGLESS_OT_connect, RIGLESS_OT_disconnect, RIGLESS_OT_send_mesh,
           RIGLESS_OT_add_empties, RIGLESS_OT_live_start, RIGLESS_OT_live_stop, RIGLESS_OT_restore_rest,
           RIGLESS_OT_store_pose, RIGLESS_OT_bake_walk, RIGLESS_OT_install_dependencies, RIGLESS_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.rigless = PointerProperty(type=RiglessSettings)


def unregister():
    live = _live()
    if live is not None:
        live.disconnect()
    del bpy.types.Scene.rigless
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
