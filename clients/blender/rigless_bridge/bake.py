"""Bakes: engine jobs (a walk, a retargeted clip, ``animate`` of the timeline) landing in a Mesh Cache or shape keys.

:func:`walk_request`, :func:`handles_request` and :func:`poses_request` say what to ask the engine; :class:`JobBake`
runs the job from a timer and writes its frames (:mod:`results`). A bake lands outside any
operator, so it pushes its own undo step. It fails, writing nothing, when the engine goes away
or the object's mesh is no longer the one sent.
"""

import time

import bpy
import numpy as np

from . import binding, empties, figures, results, rig, session
from .empties import matrix

def fps(scene):
    """Frames per second of ``scene``."""
    return scene.render.fps / scene.render.fps_base


def walk_request(obj, settings, scene):
    """``walk`` arguments from the scene's walk settings, world-space values mapped to ``obj``'s space.

    Feet, root and axes left empty (axes *From the rig*) are not sent, so the engine takes them
    from the mesh's stored walk settings (``rig.humanoid`` stores them), else its defaults; the
    same for a lift of 0.
    """
    handles = obj.get("rigless_handles", [])
    named = [name for name in (settings.left_foot, settings.right_foot, settings.root) if name]
    missing = [name for name in named if name not in handles]
    if missing:
        raise ValueError(f"{', '.join(missing)} {'is' if len(missing) == 1 else 'are'} not a handle of "
                         f"'{obj.name}' (handles: {', '.join(handles)}); check the handle groups and send again")
    W = matrix(obj.matrix_world)
    walk = {"steps": settings.steps, "slope_deg": settings.slope_deg, "cadence": settings.cadence, "fps": fps(scene),
            "step_length": rig.object_length(W, settings.direction, settings.step_length),
            "in_place": settings.in_place}
    walk.update({k: getattr(settings, k) for k in ("left_foot", "right_foot", "root") if getattr(settings, k)})
    if settings.walk_axes == "SET":
        walk.update(rig.object_walk_axes(W, settings.up, settings.direction, settings.step_length))
    if settings.lift > 0:
        walk["lift"] = rig.object_length(W, settings.up, settings.lift)
    hold = rig.parse_hold(settings.hold)
    if hold:
        walk["hold"] = hold
    if settings.walk_path is not None:
        walk["path"] = {"points": rig.to_object(W, _curve_points(settings.walk_path)).tolist()}
    return walk


def _curve_points(curve):
    """``(k,3)`` world points along a curve object, as Blender evaluates it."""
    evaluated = curve.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    try:
        P = np.array([v.co[:] for v in mesh.vertices], float)
    finally:
        evaluated.to_mesh_clear()
    if len(P) < 2:
        raise ValueError(f"the walk path '{curve.name}' has fewer than 2 points")
    return rig.to_world(matrix(curve.matrix_world), P)


def _timeline(scene, read):
    """``[read() on every frame of scene's range]``; the current frame is restored afterwards.

    Setting each frame evaluates whatever animates the scene (keyframes, drivers, constraints).
    """
    current = scene.frame_current
    try:
        samples = []
        for frame in range(scene.frame_start, scene.frame_end + 1):
            scene.frame_set(frame)
            samples.append(read())
        return samples
    finally:
        scene.frame_set(current)


def handles_request(obj, scene):
    """``animate`` arguments: the bound empties' transforms on every frame of the scene's range."""
    handles = obj.get("rigless_handles", [])
    if not empties.bound(obj, handles):
        raise ValueError(f"'{obj.name}' has no bound handle empties; add them and send the mesh")
    return {"frames": _timeline(scene, lambda: empties.handle_transforms(obj, handles)), "fps": fps(scene)}


def poses_request(obj, scene, engine_poses):
    """``animate`` arguments: ``obj``'s pose weights on every frame of the scene's range.

    A pose at weight 0 on every frame adds nothing and is left out; the others must be among
    ``engine_poses`` (sending the mesh drops the engine's poses).
    """
    if not len(obj.rigless.poses):
        raise ValueError(f"'{obj.name}' has no poses; store one, then keyframe its weight")
    weights = _timeline(scene, lambda: binding.pose_weights(obj))
    used = [name for name in weights[0] if any(w[name] != 0.0 for w in weights)]
    missing = sorted(set(used) - set(engine_poses))
    if missing:
        raise ValueError(f"the engine has no pose {', '.join(missing)} (sending the mesh drops its poses); "
                         "store the poses again")
    return {"weights": [{name: w[name] for name in used} for w in weights], "fps": fps(scene)}


class JobBake:
    """Run one engine job, then bake its frames into ``obj``.

    Parameters
    ----------
    obj : bpy.types.Object
    command : {"walk", "motion.retarget", "animate"}
    args : dict
        The command's arguments besides ``mesh``.
    target : {"MESH_CACHE", "SHAPE_KEYS"}
    cache_dir : str
        Folder for ``<object>.pc2`` (Mesh Cache only).
    frame_start : int
        Scene frame of the first baked frame.
    """

    FINISHED = ("done", "failed", "cancelled")

    def __init__(self, obj, command, args, target, cache_dir, frame_start=1, interval=0.25):
        self.obj_name, self.command, self.args = obj.name, command, dict(args)
        self.target, self.cache_dir, self.frame_start, self.interval = target, cache_dir, frame_start, interval
        self.job = None
        self.state = "starting"
        self.progress = 0.0
        self.waiting = False
        self.error = None
        self.path = None
        self.frames = None
        self.figures = {}
        self.started = time.monotonic()

    def tick(self):
        """One non-blocking step; returns the next interval, or None when done or failed."""
        if session.current is None:
            self._fail("disconnected")
        if self.state in self.FINISHED:
            return None
        channel = session.current.channel
        channel.poll()
        if self.state not in self.FINISHED and channel.lost_at is not None and channel.lost_at > self.started:
            self._fail({"code": "engine_lost", "message": channel.lost})
        if self.state in self.FINISHED:
            return None
        if self.state == "landing":
            self._land()
        elif not self.waiting:
            self.waiting = True
            if self.job is None:
                channel.request(self.command, self._started, mesh=self.obj_name, **self.args)
            elif self.state == "fetching":
                channel.request("job.result", self._result, job=self.job, vertices=True)
            else:
                channel.request("job.status", self._status, job=self.job)
        return None if self.state in self.FINISHED else self.interval

    def _started(self, ok, result):
        self.waiting = False
        if not ok:
            return self._fail(result)
        self.job, self.state = result["job"], "queued"

    def _status(self, ok, result):
        self.waiting = False
        if not ok:
            return self._fail(result)
        self.progress = float(result.get("progress", 0.0))
        state = result["state"]
        if state == "done":
            self.state = "fetching"
        elif state in ("failed", "cancelled"):
            self._fail(result.get("error") or {"code": state, "message": result.get("message", "")})
        else:
            self.state = state
        self._say(f"{self.command} job {self.job}: {self.state} {self.progress:.0%}")

    def _result(self, ok, result):
        self.waiting = False
        if not ok:
            return self._fail(result)
        self.frames = result["vertices"]
        self.figures = figures.walk_figures(result)
        self.state = "landing"
        self._land()

    def _land(self):
        """Write the frames into the object, once it is in Object Mode (shape keys and modifiers change)."""
        obj = bpy.data.objects.get(self.obj_name)
        if obj is None:
            return self._fail({"code": "gone", "message": f"object '{self.obj_name}' was deleted"})
        if obj.mode != "OBJECT":
            return self._say(f"{self.command} job {self.job}: done, lands when '{obj.name}' is in Object Mode")
        try:
            binding.check_bound(obj)
            results.check_frames(obj, self.frames)
        except ValueError as exc:
            return self._fail({"code": "not_baked", "message": str(exc)})
        if self.target == "SHAPE_KEYS":
            results.bake_shape_keys(obj, self.frames, self.frame_start)
            where = f"{len(self.frames)} shape keys"
        else:
            self.path = results.bake_mesh_cache(obj, self.frames, self.cache_dir, self.frame_start)
            where = self.path
        obj.rigless.display = "BAKE"
        self.state = "done"
        bpy.ops.ed.undo_push(message=f"rigless: bake {self.command}")
        quality = f" ({figures.describe(self.figures)})" if self.figures else ""
        self._say(f"baked {len(self.frames)} frames to {where}{quality}")

    def _fail(self, error):
        if isinstance(error, str):
            error = {"code": "error", "message": error}
        self.error = f"{error.get('code')}: {error.get('message')}"
        self.state = "failed"
        self._say(f"bake failed: {self.error}")

    def _say(self, status):
        if session.current is not None:
            session.current.status = status

    def cancel(self):
        if self.job is not None and self.state not in self.FINISHED and session.current is not None:
            session.current.channel.request("job.cancel", lambda ok, r: None, job=self.job)
        self.state = "cancelled"
        session.stop_timer(self)
