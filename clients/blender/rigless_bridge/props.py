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
    left_foot: StringProperty(name="Left foot", default="left_foot", description="Vertex group of the left foot")
    right_foot: StringProperty(name="Right foot", default="right_foot", description="Vertex group of the right foot")
    root: StringProperty(name="Root", default="", description="Optional vertex group that travels with the body")
    steps: IntProperty(name="Steps", default=4, min=1, max=200)
    step_length: FloatProperty(name="Step length", default=0.3, min=0.001, unit="LENGTH")
    slope_deg: FloatProperty(name="Slope", default=0.0, min=-59.0, max=59.0,
                             description="Ground slope in degrees along the walk; positive walks downhill")
    cadence: FloatProperty(name="Cadence", default=1.8, min=0.05, description="Steps per second")
    up: FloatVectorProperty(name="Up", default=(0.0, 0.0, 1.0), size=3, description="Up axis, world space")
    direction: FloatVectorProperty(name="Direction", default=(0.0, -1.0, 0.0), size=3,
                                   description="Walking direction, world space")
    bake_refine: IntProperty(name="Bake quality", default=2, min=0, max=30,
                             description="Refinement iterations per baked frame: 2 (default, the engine's own "
                                         "for jobs) reaches ARAP-level shapes at about three solves a frame; 0 is "
                                         "the paper's one solve, as live editing shows")
    bake_volume: BoolProperty(name="Keep volume", default=False,
                              description="Keep each baked frame's enclosed volume (closed meshes)")
    bake_to: EnumProperty(name="Bake to", items=[
        ("MESH_CACHE", "Mesh Cache", "A PC2 file played by a Mesh Cache modifier"),
        ("SHAPE_KEYS", "Shape keys", "One shape key per frame, keyed on its frame")], default="MESH_CACHE")
    cache_dir: StringProperty(name="Cache folder", subtype="DIR_PATH", default="",
                              description="Where baked PC2 files go; default //rigless_cache or a temporary folder")


CLASSES = (RiglessPose, RiglessObject, RiglessSettings)


def register():
    bpy.types.Scene.rigless = PointerProperty(type=RiglessSettings)
    bpy.types.Object.rigless = PointerProperty(type=RiglessObject)


def unregister():
    del bpy.types.Object.rigless
    del bpy.types.Scene.rigless
