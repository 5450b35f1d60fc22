"""The bridge's settings stored in the .blend: per scene (live, walk, bake) and per mesh object.

Per object: which vertex groups are handles, the pose weights (animatable, for pose bakes) and
what the mesh shows (the original mesh, the live result or the bake).
"""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

#: What a bridged mesh shows; "OFF" is the original mesh, untouched by the bridge.
DISPLAY = [("OFF", "Original", "The mesh as modelled: the bridge's results are hidden"),
           ("LIVE", "Live", "The live result (shape key 'rigless')"),
           ("BAKE", "Bake", "The baked animation (Mesh Cache or 'rigless bake' shape keys)")]


def _takes(self, context, edit_text):
    from . import clips

    return [t for t in clips.takes(bpy.path.abspath(self.clip)) if edit_text.lower() in t.lower()]


def _show(self, context):
    from . import results

    results.show(self.id_data)


class RiglessPose(bpy.types.PropertyGroup):
    """One engine pose of the object and its blend weight (keyframe it to bake a pose animation)."""

    weight: FloatProperty(name="Weight", default=0.0, soft_min=0.0, soft_max=1.0,
                          description="Blend weight of this pose for 'Bake pose weights'")


class RiglessObject(bpy.types.PropertyGroup):
    handle_groups: StringProperty(
        name="Handle groups", default="",
        description="Comma-separated vertex groups or patterns (e.g. 'h_*') that are handles; empty: every group")
    poses: CollectionProperty(type=RiglessPose)
    display: EnumProperty(name="Show", items=DISPLAY, default="LIVE", update=_show,
                          description="What the mesh shows; Original turns the bridge's results off")


class RiglessSettings(bpy.types.PropertyGroup):
    pin_unconstrained: BoolProperty(name="Pin free parts", default=False,
                                    description="Hold loose parts without a handle at rest; off, they follow "
                                                "the body they touch or sit on, as in the engine")
    live_mode: EnumProperty(name="Live", items=[
        ("DEFORM", "Deform", "Send the empties' transforms (deform)"),
        ("DRAG", "Drag to pose", "Pull the empties' rest points to them through the pose library (drag)")],
        default="DEFORM")
    interval: FloatProperty(name="Interval", default=1 / 30, min=0.005, max=1.0, unit="TIME_ABSOLUTE",
                            description="Seconds between live updates")
    settle_delay: FloatProperty(name="Settle after", default=0.2, min=0.0, max=5.0, unit="TIME_ABSOLUTE",
                                description="Drag: once the empties have been still this long, search to convergence")
    pose_name: StringProperty(name="Pose", default="pose", description="Name of the pose to store")
    left_foot: StringProperty(name="Left foot", default="",
                              description="Handle of the left foot; empty: the rig's (or the mesh's walk settings)")
    right_foot: StringProperty(name="Right foot", default="",
                               description="Handle of the right foot; empty: the rig's (or the mesh's walk settings)")
    root: StringProperty(name="Root", default="",
                         description="Handle that travels with the body; empty: the rig's pelvis, or none")
    steps: IntProperty(name="Steps", default=4, min=1, max=200)
    step_length: FloatProperty(name="Step length", default=0.3, min=0.001, unit="LENGTH")
    slope_deg: FloatProperty(name="Slope", default=0.0, min=-59.0, max=59.0,
                             description="Ground slope in degrees along the walk; positive walks downhill")
    cadence: FloatProperty(name="Cadence", default=1.8, min=0.05, description="Steps per second")
    walk_axes: EnumProperty(name="Axes", items=[
        ("RIG", "From the rig", "The up axis and direction the rig found (the mesh's walk settings), else the "
                                "engine's defaults"),
        ("SET", "Set", "The up axis and walking direction below, world space")], default="RIG")
    up: FloatVectorProperty(name="Up", default=(0.0, 0.0, 1.0), size=3, description="Up axis, world space")
    direction: FloatVectorProperty(name="Direction", default=(0.0, -1.0, 0.0), size=3,
                                   description="Walking direction, world space")
    in_place: BoolProperty(name="In place", default=False,
                           description="One looping cycle on the spot (even steps), for game loops")
    lift: FloatProperty(name="Lift", default=0.0, min=0.0, unit="LENGTH",
                        description="How high swinging feet rise, world units; 0: the rig's (or the engine's)")
    hold: StringProperty(name="Hold", default="",
                         description="Poses held throughout the walk, as 'pose=weight, ...' (e.g. 'lean=0.5')")
    walk_path: PointerProperty(name="Path", type=bpy.types.Object, poll=lambda self, obj: obj.type == "CURVE",
                               description="A curve to walk along (world space); empty: straight ahead")
    rig_hints: BoolProperty(name="Hints", default=False,
                            description="Rig Humanoid with the up and front below instead of detecting them")
    rig_up: FloatVectorProperty(name="Up", default=(0.0, 0.0, 1.0), size=3,
                                description="Rig Humanoid: the character's up, world space")
    rig_front: FloatVectorProperty(name="Front", default=(0.0, -1.0, 0.0), size=3,
                                   description="Rig Humanoid: the way the character faces, world space")
    clip: StringProperty(name="Clip", subtype="FILE_PATH", default="",
                         description="A BVH, glTF or VRM motion clip inside the engine's workspace")
    take: StringProperty(name="Take", default="", search=_takes,
                         description="The clip's take (a glTF animation's name); empty: the first")
    clip_in_place: BoolProperty(name="In place", default=False,
                                description="Retarget: remove the root's travel across the ground")
    clip_volume: BoolProperty(name="Keep clip volume", default=True,
                              description="Retarget: keep each frame's enclosed volume (holes capped), as the "
                                          "engine does by default; off, the volume changes as the motion moves it")
    bake_refine: IntProperty(name="Bake quality", default=2, min=0, max=30,
                             description="Refinement iterations per baked frame: 2 (default, the engine's own "
                                         "for jobs) reaches ARAP-level shapes at about three solves a frame; 0 is "
                                         "the paper's one solve, as live editing shows")
    bake_volume: BoolProperty(name="Keep volume", default=False,
                              description="Keep each baked frame's enclosed volume (holes capped)")
    bake_to: EnumProperty(name="Bake to", items=[
        ("MESH_CACHE", "Mesh Cache", "A PC2 file played by a Mesh Cache modifier"),
        ("SHAPE_KEYS", "Shape keys", "One shape key per frame, keyed on its frame")], default="MESH_CACHE")
    cache_dir: StringProperty(name="Cache folder", subtype="DIR_PATH", default="",
                              description="Where baked PC2 files go; default //rigless_cache beside the .blend "
                                          "(an unsaved file's wait in a temporary folder and move there on save)")


CLASSES = (RiglessPose, RiglessObject, RiglessSettings)


def register():
    bpy.types.Scene.rigless = PointerProperty(type=RiglessSettings)
    bpy.types.Object.rigless = PointerProperty(type=RiglessObject)


def unregister():
    del bpy.types.Object.rigless
    del bpy.types.Scene.rigless
