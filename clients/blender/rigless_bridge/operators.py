"""The bridge's operators. Every one that changes the scene is undoable (``REGISTER``, ``UNDO``).

Engine errors are reported (and shown in the panel's status line) instead of raised; so are a
mesh edited since it was sent and a mesh whose data other objects share. Undo restores
Blender's side only: the engine keeps what it was sent.
"""

import bpy
from bpy.props import EnumProperty

from . import bake, binding, caches, clips, live, prefs, remote, results, rigging, session

UNDOABLE = {"REGISTER", "UNDO"}


def _settings(context):
    return context.scene.rigless


def _hints(settings):
    """The scene's Rig Humanoid hints (world space), or None to let the engine detect them."""
    return {"up": list(settings.rig_up), "front": list(settings.rig_front)} if settings.rig_hints else None


def _mesh_object(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "MESH" and context.mode == "OBJECT" else None


class _Reporting:
    """Runs ``run(context)`` and turns the errors a user can act on into a report."""

    def execute(self, context):
        try:
            return self.run(context)
        except (remote.RemoteError, ValueError, KeyError) as exc:
            self.report({"ERROR"}, str(exc))
            if session.current is not None:
                session.current.status = f"error: {exc}"
            return {"CANCELLED"}

    def done(self, status, level="INFO"):
        session.current.status = status
        self.report({level}, status)
        return {"FINISHED"}


class _MeshOperator(_Reporting):
    """Needs a connected engine and an active mesh object in Object Mode."""

    @classmethod
    def poll(cls, context):
        return session.current is not None and _mesh_object(context) is not None


class _SentMeshOperator(_MeshOperator):
    """Also needs the mesh to have been sent."""

    @classmethod
    def poll(cls, context):
        return super().poll(context) and "rigless_handles" in context.active_object


class RIGLESS_OT_connect(_Reporting, bpy.types.Operator):
    """Connect to the rigless engine set in the add-on's preferences (ping it)"""
    bl_idname = "rigless.connect"
    bl_label = "Connect"
    bl_options = {"REGISTER"}  # the scene does not change

    def run(self, context):
        p = prefs.get(context)
        try:
            current = session.connect(p.endpoint, curve=p.curve(), timeout=p.timeout)
        except (remote.RemoteError, OSError) as exc:
            raise ValueError(f"cannot connect to {p.endpoint}: {exc}") from exc
        return self.done(current.status)


class RIGLESS_OT_disconnect(bpy.types.Operator):
    """Stop live updates and bakes and close the connection"""
    bl_idname = "rigless.disconnect"
    bl_label = "Disconnect"
    bl_options = {"REGISTER"}  # the scene does not change

    @classmethod
    def poll(cls, context):
        return session.current is not None

    def execute(self, context):
        session.disconnect()
        return {"FINISHED"}


class RIGLESS_OT_add_empties(_Reporting, bpy.types.Operator):
    """Add an empty at the weighted centre of each handle group that has none; move it to pose"""
    bl_idname = "rigless.add_empties"
    bl_label = "Add Handle Empties"
    bl_options = UNDOABLE

    @classmethod
    def poll(cls, context):
        obj = _mesh_object(context)
        return obj is not None and len(obj.vertex_groups) > 0

    def run(self, context):
        made = binding.add_empties(context.active_object)
        self.report({"INFO"}, f"added {len(made)} empties")
        return {"FINISHED"}


class RIGLESS_OT_send_mesh(_MeshOperator, bpy.types.Operator):
    """Send the active mesh's rest shape and its handle groups to the engine"""
    bl_idname = "rigless.send_mesh"
    bl_label = "Send Mesh and Handles"
    bl_options = UNDOABLE

    def run(self, context):
        obj, pin = context.active_object, _settings(context).pin_unconstrained
        rigged = rigging.state(obj)
        if rigged is not None:  # sending replaces the engine's mesh: rig it again as it was
            result = rigging.rig_humanoid(session.current, obj, rigged["hints"], pin,
                                          accepted=rigged["state"] == "accepted")
            return self.done(f"sent '{obj.name}' and rigged it again: {len(result['handles'])} handles")
        sent = binding.send_mesh(session.current, obj, pin)
        status = f"sent '{obj.name}': {sent['vertices']} vertices, handles {', '.join(sent['handles'])}"
        if sent["empty"]:
            return self.done(f"{status}; empty vertex groups left out: {', '.join(sent['empty'])}", "WARNING")
        return self.done(status)


class RIGLESS_OT_live_start(_SentMeshOperator, bpy.types.Operator):
    """Stream the handle empties to the engine and show the result in the 'rigless' shape key, on a timer"""
    bl_idname = "rigless.live_start"
    bl_label = "Start Live"
    bl_options = UNDOABLE

    def run(self, context):
        obj, s = context.active_object, _settings(context)
        session.current.stop_live()
        binding.check_bound(obj)
        results.live_key(obj)
        obj.rigless.display = "LIVE"
        runner = live.LiveDeform(obj, mode=s.live_mode.lower(), interval=s.interval, settle_delay=s.settle_delay)
        session.current.live = runner
        session.start_timer(runner)
        return self.done(f"live {runner.mode} on '{obj.name}'")


class RIGLESS_OT_live_stop(bpy.types.Operator):
    """Stop streaming; the live shape stays (an undo step: undo goes back to before live editing)"""
    bl_idname = "rigless.live_stop"
    bl_label = "Stop Live"
    bl_options = UNDOABLE

    @classmethod
    def poll(cls, context):
        return session.current is not None and session.current.live is not None

    def execute(self, context):
        session.current.stop_live()
        return {"FINISHED"}


class RIGLESS_OT_restore_rest(_Reporting, bpy.types.Operator):
    """Show the exact rest shape and put the handle empties back at their rests"""
    bl_idname = "rigless.restore_rest"
    bl_label = "Restore Rest"
    bl_options = UNDOABLE

    @classmethod
    def poll(cls, context):
        obj = _mesh_object(context)
        return obj is not None and obj.data.shape_keys is not None

    def run(self, context):
        if session.current is not None:
            session.current.stop_live()
        binding.restore_rest(context.active_object)
        return {"FINISHED"}


class RIGLESS_OT_store_pose(_SentMeshOperator, bpy.types.Operator):
    """Store the empties' current offsets as an example pose (replacing one of the same name)"""
    bl_idname = "rigless.store_pose"
    bl_label = "Store Pose"
    bl_options = UNDOABLE

    def run(self, context):
        obj, name = context.active_object, _settings(context).pose_name
        steps = binding.store_pose(session.current, obj, name)
        return self.done(f"stored pose '{name}' ({steps} handle steps)")


class _BakeOperator(_SentMeshOperator):
    """Starts an engine job whose frames are baked where the scene's 'Bake to' says, when it is done."""

    def start(self, context, command, args):
        obj, s = context.active_object, _settings(context)
        binding.check_bound(obj)
        session.current.stop_live()
        args = {"refine": s.bake_refine, "volume": s.bake_volume, **args}   # a command's own settings first
        runner = bake.JobBake(obj, command, args, s.bake_to, caches.cache_dir(s), frame_start=context.scene.frame_start)
        session.current.bakes = [b for b in session.current.bakes if b.state not in bake.JobBake.FINISHED]
        session.current.bakes.append(runner)
        session.start_timer(runner)
        return self.done(f"{command} job starting")


class RIGLESS_OT_bake_walk(_BakeOperator, bpy.types.Operator):
    """Run a walk job on the engine and bake it (Mesh Cache or shape keys) to play without the engine"""
    bl_idname = "rigless.bake_walk"
    bl_label = "Bake Walk"
    bl_options = UNDOABLE

    def run(self, context):
        return self.start(context, "walk", bake.walk_request(context.active_object, _settings(context), context.scene))


class RIGLESS_OT_bake_timeline(_BakeOperator, bpy.types.Operator):
    """Bake the scene's frame range of keyframed handle empties or animated pose weights through the engine"""
    bl_idname = "rigless.bake_timeline"
    bl_label = "Bake Timeline"
    bl_options = UNDOABLE

    source: EnumProperty(name="Source", items=[
        ("HANDLES", "Handle Empties", "The empties' animation (keyframes, constraints, drivers)"),
        ("POSES", "Pose Weights", "The animated weights of the object's stored poses")], default="HANDLES")

    def run(self, context):
        obj, scene = context.active_object, context.scene
        if self.source == "HANDLES":
            return self.start(context, "animate", bake.handles_request(obj, scene))
        poses = session.current.call("pose.list", mesh=obj.name)["poses"]
        return self.start(context, "animate", bake.poses_request(obj, scene, poses))


class RIGLESS_OT_bake_retarget(_BakeOperator, bpy.types.Operator):
    """Play the scene's motion clip (BVH, glTF) on the rigged mesh through the engine and bake it"""
    bl_idname = "rigless.bake_retarget"
    bl_label = "Bake Retarget"
    bl_options = UNDOABLE

    def run(self, context):
        s, workspace = _settings(context), prefs.get(context).workspace
        if not s.clip:
            raise ValueError("pick a motion clip (BVH, glTF or VRM) first")
        clip = clips.engine_path(bpy.path.abspath(s.clip), bpy.path.abspath(workspace) if workspace else "")
        args = {"clip": clip, "in_place": s.clip_in_place, "fps": bake.fps(context.scene), "volume": s.clip_volume}
        if s.take:
            args["take"] = s.take
        return self.start(context, "motion.retarget", args)


class RIGLESS_OT_rig_humanoid(_MeshOperator, bpy.types.Operator):
    """Send the mesh and let the engine rig it as a humanoid: its handles become vertex groups, its joints empties"""
    bl_idname = "rigless.rig_humanoid"
    bl_label = "Rig Humanoid"
    bl_options = UNDOABLE

    def run(self, context):
        obj, s = context.active_object, _settings(context)
        session.current.stop_live()
        result = rigging.rig_humanoid(session.current, obj, _hints(s), s.pin_unconstrained)
        guessed = "".join(f"; guessed: {line}" for line in result.get("notes", []))
        return self.done(f"rig of '{obj.name}' proposed ({result['source']}): {len(result['handles'])} handles, "
                         f"{len(result['joints'])} joints; Accept Rig, or rig again with hints{guessed}",
                         "WARNING" if guessed else "INFO")


class RIGLESS_OT_rig_accept(_SentMeshOperator, bpy.types.Operator):
    """Keep the proposed rig: its joint empties give way to one handle empty per handle"""
    bl_idname = "rigless.rig_accept"
    bl_label = "Accept Rig"
    bl_options = UNDOABLE

    def run(self, context):
        obj = context.active_object
        made = rigging.accept(session.current, obj)
        return self.done(f"rig of '{obj.name}' accepted: {made} handle empties")


CLASSES = (RIGLESS_OT_connect, RIGLESS_OT_disconnect, RIGLESS_OT_add_empties, RIGLESS_OT_send_mesh,
           RIGLESS_OT_live_start, RIGLESS_OT_live_stop, RIGLESS_OT_restore_rest, RIGLESS_OT_store_pose,
           RIGLESS_OT_bake_walk, RIGLESS_OT_bake_timeline, RIGLESS_OT_bake_retarget, RIGLESS_OT_rig_humanoid,
           RIGLESS_OT_rig_accept)
