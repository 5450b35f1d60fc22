"""The bridge's runtime: one engine session, live deformation and bakes driven by timers.

Each runner has a ``tick()`` that does only non-blocking work (read the empties, send a request,
handle the replies that have arrived) and returns the seconds until the next tick, or None when
it is finished; :func:`start_timer` hands it to ``bpy.app.timers``.
"""

import os
import time

import bpy
import numpy as np

from . import pc2, remote, rig, scene


class Session:
    """A connection to one engine: a blocking client for one-off commands, a channel for timers."""

    def __init__(self, endpoint, curve=None, timeout=5.0):
        self.client, self.info = remote.connect(endpoint, curve=curve, timeout=timeout)
        self.channel = remote.Channel(endpoint, curve=curve)
        self.endpoint = endpoint
        self.live = None
        self.bakes = []
        self.status = f"connected to {endpoint} (engine {self.info.get('version', '?')})"

    def close(self):
        if self.live is not None:
            self.live.stop()
        for bake in self.bakes:
            bake.cancel()
        self.channel.close()
        self.client.close()


#: The current session (None when not connected); Blender properties cannot hold sockets.
session = None


def connect(endpoint, curve=None, timeout=5.0):
    global session
    disconnect()
    session = Session(endpoint, curve=curve, timeout=timeout)
    return session


def disconnect():
    global session
    if session is not None:
        session.close()
    session = None


def send_mesh(obj, depsgraph, pin_unconstrained=True):
    """Upload ``obj``'s evaluated mesh as engine mesh ``obj.name`` and one handle per vertex group.

    Handle centres are the bound empties' rest locations, else the groups' weighted centroids;
    empties found for a handle are (re)bound at where they are now.
    Returns ``{"vertices": n, "faces": m, "handles": [names]}``.
    """
    V, F = scene.evaluated_mesh(obj, depsgraph)
    if len(V) != len(obj.data.vertices):
        raise ValueError(f"'{obj.name}' evaluates to {len(V)} vertices but its mesh has {len(obj.data.vertices)}: "
                         "apply the modifiers that add or remove vertices first")
    groups = scene.group_weights(obj)
    if not groups:
        raise ValueError(f"'{obj.name}' has no vertex groups; paint one group per handle (weight = rigidity)")
    c = session.client
    report = c.upload(obj.name, V, F, pin_unconstrained=pin_unconstrained)
    W = scene.matrix(obj.matrix_world)
    for name, (ids, weights) in groups.items():
        empty = scene.handle_empty(obj, name)
        if empty is not None:
            scene.bind_empty(obj, empty, name)
            center = rig.rest_local(W, scene.matrix(empty.matrix_world))[:3, 3]
        else:
            center = scene.weighted_centroid(V, ids, weights)
        c.set_handle(obj.name, name, ids, weights=weights, center=center)
    scene.store_rest(obj, V)
    obj["rigless_handles"] = sorted(groups)
    return {"vertices": report["vertices"], "faces": report["faces"], "handles": sorted(groups)}


def add_empties(obj, size=0.1):
    """An empty per vertex group without one, at the group's weighted centroid, parented to ``obj``."""
    V = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", V)
    V = V.reshape(-1, 3).astype(np.float64)
    made = []
    for name, (ids, weights) in scene.group_weights(obj).items():
        if scene.handle_empty(obj, name) is not None:
            continue
        empty = bpy.data.objects.new(f"{obj.name}.{name}", None)
        empty.empty_display_type = "SPHERE"
        empty.empty_display_size = size
        for collection in obj.users_collection:
            collection.objects.link(empty)
        empty.parent = obj
        empty.matrix_parent_inverse.identity()
        empty.location = scene.weighted_centroid(V, ids, weights).tolist()
        made.append((name, empty))
    bpy.context.view_layer.update()  # matrix_world of the new empties
    for name, empty in made:
        scene.bind_empty(obj, empty, name)
    return [empty for _, empty in made]


def store_pose(obj, pose):
    """Create engine pose ``pose`` from the empties' current offsets (one ``pose.step`` per moved handle)."""
    c = session.client
    c.pose_create(obj.name, pose)
    steps = 0
    for h, M in scene.handle_transforms(obj, obj.get("rigless_handles", [])).items():
        rotate, translate = rig.pose_step(M, scene.empty_rest(scene.handle_empty(obj, h))[:3, 3])
        if rotate is not None or translate is not None:
            c.pose_step(obj.name, pose, [h], rotate=rotate, translate=translate)
            steps += 1
    return steps


def start_timer(runner, first=0.0):
    """Run ``runner.tick`` on Blender's timer until it returns None."""
    def tick():
        return runner.tick()

    runner.timer = tick
    bpy.app.timers.register(tick, first_interval=first)


def stop_timer(runner):
    timer = getattr(runner, "timer", None)
    if timer is not None and bpy.app.timers.is_registered(timer):
        bpy.app.timers.unregister(timer)


class LiveDeform:
    """Stream the empties to the engine and write the deformed mesh back, one request in flight.

    Parameters
    ----------
    obj : bpy.types.Object
        A mesh object sent with :func:`send_mesh`.
    mode : {"deform", "drag"}
        ``deform`` sends the empties' transforms; ``drag`` pulls the empties' rest points to their
        current locations through the engine's pose library.
    interval : float
        Seconds between ticks.
    """

    def __init__(self, obj, mode="deform", interval=1 / 30):
        self.obj_name, self.mode, self.interval = obj.name, mode, interval
        self.handles = list(obj.get("rigless_handles", []))
        self.last_sent = None
        self.in_flight = False
        self.applied = 0
        self.latency = None
        self.error = None
        self.drag = None
        self.running = True

    @property
    def obj(self):
        return bpy.data.objects.get(self.obj_name)

    def _request(self):
        obj = self.obj
        if self.mode == "drag":
            args = {"constraints": scene.drag_constraints(obj, self.handles), "mode": "step"}
            parts = [c["target"] for c in args["constraints"]]
        else:
            args = {"transforms": scene.handle_transforms(obj, self.handles)}
            parts = [M.ravel() for M in args["transforms"].values()]
        return args, (np.concatenate(parts) if parts else None)  # None: no bound empty, nothing to send

    def tick(self):
        """One non-blocking step; returns the next interval, or None when stopped."""
        if not self.running or session is None or self.obj is None:
            self.running = False
            return None
        session.channel.poll()
        if not self.in_flight:
            args, key = self._request()
            changed = key is not None and (self.last_sent is None or key.shape != self.last_sent.shape
                                           or not np.allclose(key, self.last_sent, atol=1e-7))
            if changed:
                self.last_sent = key
                self.in_flight = True
                sent = time.monotonic()
                session.channel.request("deform" if self.mode == "deform" else "drag",
                                        lambda ok, r: self._reply(ok, r, sent), mesh=self.obj_name, **args)
        return self.interval

    def _reply(self, ok, result, sent):
        self.in_flight = False
        self.latency = time.monotonic() - sent
        if not ok:
            self.error = f"{result.get('code')}: {result.get('message')}"
            session.status = f"live: {self.error}"
            return
        self.error = None
        if self.mode == "drag":
            self.drag = {k: result[k] for k in ("weights", "error", "reached") if k in result}
        obj = self.obj
        if obj is not None:
            scene.set_positions(obj, result["vertices"])
            self.applied += 1

    def stop(self):
        self.running = False
        stop_timer(self)


class WalkBake:
    """Run a ``walk`` job, then write its frames to a PC2 file read by a Mesh Cache modifier.

    Parameters
    ----------
    obj : bpy.types.Object
    walk : dict
        ``walk`` command arguments besides ``mesh`` (feet, steps, step_length, slope_deg, ...).
    cache_dir : str
        Folder for ``<object>.pc2``.
    frame_start : int
        Scene frame of the first baked frame.
    """

    def __init__(self, obj, walk, cache_dir, frame_start=1, interval=0.25):
        self.obj_name, self.walk, self.cache_dir = obj.name, dict(walk), cache_dir
        self.frame_start, self.interval = frame_start, interval
        self.job = None
        self.state = "starting"
        self.progress = 0.0
        self.waiting = False
        self.error = None
        self.path = None
        self.frames = None

    def tick(self):
        """One non-blocking step; returns the next interval, or None when done or failed."""
        if session is None:
            self._fail("disconnected")
        if self.state in ("done", "failed", "cancelled"):
            return None
        session.channel.poll()
        if not self.waiting:
            self.waiting = True
            if self.job is None:
                session.channel.request("walk", self._started, mesh=self.obj_name, **self.walk)
            elif self.state == "fetching":
                session.channel.request("job.result", self._result, job=self.job, vertices=True)
            else:
                session.channel.request("job.status", self._status, job=self.job)
        return self.interval if self.state not in ("done", "failed", "cancelled") else None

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
        if session is not None:
            session.status = f"walk job {self.job}: {self.state} {self.progress:.0%}"

    def _result(self, ok, result):
        self.waiting = False
        if not ok:
            return self._fail(result)
        obj = bpy.data.objects.get(self.obj_name)
        if obj is None:
            return self._fail({"code": "gone", "message": f"object '{self.obj_name}' was deleted"})
        self.frames = np.asarray(result["vertices"])
        self.path = bake_pc2(obj, self.frames, self.cache_dir, self.frame_start)
        self.state = "done"
        if session is not None:
            session.status = f"baked {len(self.frames)} frames to {self.path}"

    def _fail(self, error):
        if isinstance(error, str):
            error = {"code": "error", "message": error}
        self.error = f"{error.get('code')}: {error.get('message')}"
        self.state = "failed"
        if session is not None:
            session.status = f"bake failed: {self.error}"

    def cancel(self):
        if self.job is not None and self.state not in ("done", "failed") and session is not None:
            session.channel.request("job.cancel", lambda ok, r: None, job=self.job)
        self.state = "cancelled"
        stop_timer(self)


def bake_pc2(obj, frames, cache_dir, frame_start=1):
    """Write ``frames (N,n,3)`` (object space) to ``cache_dir/<obj>.pc2`` and play it with a Mesh Cache.

    The modifier maps scene frame ``frame_start`` to the first sample; the scene's end frame is
    extended to cover the bake. Returns the file path.
    """
    os.makedirs(cache_dir, exist_ok=True)
    path = os.path.join(cache_dir, f"{bpy.path.clean_name(obj.name)}.pc2")
    pc2.write_pc2(path, frames, start_frame=frame_start, sample_rate=1.0)
    modifier = obj.modifiers.get(scene.BAKE_MODIFIER) or obj.modifiers.new(scene.BAKE_MODIFIER, "MESH_CACHE")
    modifier.cache_format = "PC2"
    modifier.filepath = bpy.path.relpath(path) if bpy.data.filepath else path
    modifier.time_mode = "FRAME"
    modifier.play_mode = "SCENE"
    modifier.frame_start = float(frame_start)
    modifier.frame_scale = 1.0
    modifier.interpolation = "NONE"
    modifier.deform_mode = "OVERWRITE"
    modifier.forward_axis, modifier.up_axis = "POS_Y", "POS_Z"
    try:
        modifier.flip_axis = (False, False, False)  # a boolean vector in Blender 5
    except (TypeError, ValueError):
        modifier.flip_axis = set()  # an enum set before
    modifier.factor = 1.0
    modifier.show_viewport = modifier.show_render = True
    scn = bpy.context.scene
    scn.frame_end = max(scn.frame_end, int(frame_start) + len(frames) - 1)
    return path
