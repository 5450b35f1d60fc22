"""Where the bridge shows up: the sidebar panel (3D View > N > rigless) and the Object menus.

The Object menu and the object context menu (right click) get a "rigless" submenu with every
operator; the panel adds the settings.
"""

import bpy

from . import figures, prefs, rigging, session


def _bake_entries(layout):
    layout.operator("rigless.bake_walk", icon="RENDER_ANIMATION")
    layout.operator("rigless.bake_retarget", icon="ARMATURE_DATA")
    layout.operator("rigless.bake_timeline", text="Bake Keyframed Empties", icon="EMPTY_AXIS").source = "HANDLES"
    layout.operator("rigless.bake_timeline", text="Bake Pose Weights", icon="SHAPEKEY_DATA").source = "POSES"


def _rig_box(layout, obj, s):
    box = layout.box()
    box.label(text="Humanoid rig")
    box.prop(s, "rig_hints")
    if s.rig_hints:
        box.prop(s, "rig_up")
        box.prop(s, "rig_front")
    box.operator("rigless.rig_humanoid", icon="OUTLINER_OB_ARMATURE")
    rig = rigging.state(obj)
    if rig is not None:
        box.label(text=f"{rig['state']} ({rig['source']}): {len(rig['handles'])} handles")
        if rig["state"] == "proposed":
            box.operator("rigless.rig_accept", icon="CHECKMARK")


class RIGLESS_MT_object(bpy.types.Menu):
    """Every bridge operator, in the Object menu and the object context menu"""
    bl_idname = "RIGLESS_MT_object"
    bl_label = "rigless"

    def draw(self, context):
        layout = self.layout
        if session.current is None:
            layout.operator("rigless.connect", icon="LINKED")
        else:
            layout.operator("rigless.disconnect", icon="UNLINKED")
        layout.separator()
        layout.operator("rigless.rig_humanoid", icon="OUTLINER_OB_ARMATURE")
        layout.operator("rigless.rig_accept", icon="CHECKMARK")
        layout.operator("rigless.add_empties", icon="EMPTY_AXIS")
        layout.operator("rigless.send_mesh", icon="EXPORT")
        layout.separator()
        layout.operator("rigless.live_start", icon="PLAY")
        layout.operator("rigless.live_stop", icon="PAUSE")
        layout.operator("rigless.restore_rest", icon="LOOP_BACK")
        layout.operator("rigless.store_pose")
        layout.separator()
        _bake_entries(layout)


def _menu_entry(self, context):
    self.layout.menu(RIGLESS_MT_object.bl_idname)


#: The menus that get the "rigless" submenu.
MENUS = ("VIEW3D_MT_object", "VIEW3D_MT_object_context_menu")


class RIGLESS_PT_panel(bpy.types.Panel):
    bl_label = "rigless"
    bl_idname = "RIGLESS_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "rigless"

    def draw(self, context):
        layout, s = self.layout, context.scene.rigless
        box = layout.box()
        box.label(text=prefs.get(context).endpoint, icon="URL")
        if session.current is None:
            box.operator("rigless.connect", icon="LINKED")
            box.label(text="not connected (endpoint and keys: add-on preferences)", icon="UNLINKED")
            return
        box.operator("rigless.disconnect", icon="UNLINKED")
        box.label(text=session.current.status, icon="INFO")
        engine = session.current.channel.health
        if engine.get("requests") == "busy" and engine.get("busy_seconds", 0) >= 1:
            box.label(text=f"engine busy for {engine['busy_seconds']:.0f} s", icon="TIME")
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            layout.label(text="select a mesh object")
            return

        _rig_box(layout, obj, s)
        box = layout.box()
        box.prop(obj.rigless, "handle_groups")
        box.prop(s, "pin_unconstrained")
        box.operator("rigless.add_empties", icon="EMPTY_AXIS")
        box.operator("rigless.send_mesh", icon="EXPORT")
        box.prop(obj.rigless, "display", expand=True)

        box = layout.box()
        box.prop(s, "live_mode")
        box.prop(s, "interval")
        if s.live_mode == "DRAG":
            box.prop(s, "settle_delay")
        runner = session.current.live
        if runner is not None and runner.running:
            box.operator("rigless.live_stop", icon="PAUSE")
            latency = f"{runner.latency * 1000:.0f} ms" if runner.latency is not None else "-"
            box.label(text=f"{runner.applied} updates, last {latency}")
            if runner.drag:
                state = "settled" if runner.drag.get("settled") else "searching"
                box.label(text=f"drag error {runner.drag.get('error', 0):.4f} ({state})")
        else:
            box.operator("rigless.live_start", icon="PLAY")
            if runner is not None and runner.error:
                box.label(text=runner.error, icon="ERROR")
        box.operator("rigless.restore_rest", icon="LOOP_BACK")
        row = box.row()
        row.prop(s, "pose_name", text="")
        row.operator("rigless.store_pose")
        for pose in obj.rigless.poses:
            box.prop(pose, "weight", text=pose.name, slider=True)

        box = layout.box()
        box.label(text="Bake")
        box.prop(s, "bake_refine")
        box.prop(s, "bake_volume")
        box.prop(s, "bake_to")
        if s.bake_to == "MESH_CACHE":
            box.prop(s, "cache_dir")
        for name in ("left_foot", "right_foot", "root", "steps", "step_length", "slope_deg", "cadence",
                     "in_place", "lift", "hold", "walk_path", "walk_axes"):
            box.prop(s, name)
        if s.walk_axes == "SET":
            box.prop(s, "up")
            box.prop(s, "direction")
        for name in ("clip", "take", "clip_in_place", "clip_volume"):
            box.prop(s, name)
        _bake_entries(box)
        for job in session.current.bakes[-3:]:
            box.label(text=f"{job.command} {job.state} {job.progress:.0%}" + (f" {job.error}" if job.error else ""))
            if job.figures:
                box.label(text=figures.describe(job.figures))


CLASSES = (RIGLESS_MT_object, RIGLESS_PT_panel)


def register():
    for name in MENUS:
        getattr(bpy.types, name).append(_menu_entry)


def unregister():
    for name in MENUS:
        getattr(bpy.types, name).remove(_menu_entry)
