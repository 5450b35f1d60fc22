"""A small synchronous client for the rigless engine (numpy in, numpy out).

Only numpy, msgpack and pyzmq are needed (and :mod:`engine.wire`, which needs no more). One :class:`Client` per thread.

Examples
--------
>>> with Client() as c:                                           # doctest: +SKIP
...     c.upload("grid", V, F)
...     c.set_handle("grid", "tip", c.select("grid", sphere={"center": [1, 0, 0], "radius": .2}))
...     P = c.deform("grid", {"tip": M})                          # (n,3) float32
"""

import itertools
import time

import numpy as np
import zmq

from engine.wire import DEFAULT_ENDPOINT, DEFAULT_EVENTS
from engine.wire.codec import decode_arrays, pack, unpack
FINISHED = ("done", "failed", "cancelled")


class RemoteError(Exception):
    """An error reply from the engine; ``code`` is stable, ``message`` is for people."""

    def __init__(self, code, message, details=None):
        super().__init__(f"{code}: {message}")
        self.code, self.message, self.details = code, message, details or {}


class ClientTimeout(RemoteError):
    """No reply within the timeout (code ``timeout``)."""

    def __init__(self, message):
        super().__init__("timeout", message)


class Client:
    """Connection to one engine.

    Parameters
    ----------
    endpoint, events : str
        The engine's request and event endpoints.
    timeout : float
        Seconds to wait for each reply (override per call with ``timeout=``).
    curve : dict, optional
        ``{"server_public": path, "client_secret": path}`` certificate files from
        ``rigless keys``, for engines bound beyond loopback.
    """

    def __init__(self, endpoint=DEFAULT_ENDPOINT, events=DEFAULT_EVENTS, timeout=30.0, curve=None):
        self.endpoint, self.events_endpoint, self.timeout = endpoint, events, timeout
        self._context = zmq.Context.instance()
        self._curve = _curve_keys(curve) if curve else None
        self._socket = self._connect(zmq.DEALER, endpoint)
        self._sub = None
        self._topics = set()
        self._ids = itertools.count(1)

    def _connect(self, kind, endpoint):
        socket = self._context.socket(kind)
        socket.setsockopt(zmq.LINGER, 0)
        if self._curve is not None:
            socket.curve_serverkey, socket.curve_publickey, socket.curve_secretkey = self._curve
        socket.connect(endpoint)
        return socket

    def close(self):
        self._socket.close()
        if self._sub is not None:
            self._sub.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the protocol ---------------------------------------------------------------------

    def call(self, cmd, timeout=None, **args):
        """Send ``cmd`` with ``args`` and return its ``result`` (arrays as numpy).

        Raises
        ------
        RemoteError
            The engine's error reply.
        ClientTimeout
            No reply within ``timeout`` seconds (default the client's).
        """
        request_id = next(self._ids)
        wait = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        # the request waits for a connection within the timeout too: a DEALER holds a send
        # while it has no peer, and an engine that refuses the CURVE handshake never becomes one
        try:
            if not self._socket.poll(wait * 1000, zmq.POLLOUT):
                raise zmq.Again()
            self._socket.send(pack({"id": request_id, "cmd": cmd, "args": args}, float_dtype="<f8"), zmq.NOBLOCK)
        except zmq.Again:   # no connection, or it went between the poll and the send
            raise ClientTimeout(f"could not send '{cmd}' to {self.endpoint} within {wait:g} s; is the engine "
                                "running (`rigless serve`), and are the CURVE keys its own?") from None
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not self._socket.poll(left * 1000):
                raise ClientTimeout(f"no reply to '{cmd}' from {self.endpoint} within {wait:g} s; "
                                    "is the engine running (`rigless serve`)?")
            reply = unpack(self._socket.recv())
            if reply.get("id") != request_id and not (reply.get("id") is None and not reply.get("ok")):
                continue  # a late reply to an earlier call that timed out
            if reply.get("ok"):
                return decode_arrays(reply.get("result", {}))
            error = reply.get("error") or {}
            raise RemoteError(error.get("code", "error"), error.get("message", ""), error.get("details"))

    def events(self, topics=("",), timeout=None):
        """Iterate ``(topic, payload)`` events; stops after ``timeout`` seconds without one."""
        self._listen(topics)
        while self._sub.poll(None if timeout is None else timeout * 1000):
            topic, payload = self._sub.recv_multipart()
            yield topic.decode(), decode_arrays(unpack(payload))

    def _listen(self, topics):
        """Subscribe to ``topics`` (prefixes), keeping the events already received."""
        if self._sub is None:
            self._sub = self._connect(zmq.SUB, self.events_endpoint)
        for topic in set(topics) - self._topics:
            self._sub.setsockopt(zmq.SUBSCRIBE, topic.encode())
            self._topics.add(topic)

    def subscribe(self, topics=("",)):
        """Start receiving ``topics`` now (so a following job's early events are not missed)."""
        for _ in self.events(topics, timeout=0):
            pass

    def wait(self, job, on_progress=None, timeout=None, poll=0.5):
        """Block until ``job`` finishes; ``on_progress(status)`` sees each progress event.

        Returns the final ``job.status`` map (check its ``state``).
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        topic = f"job.{job}"
        self._listen([topic])   # not subscribe(): that drops what an earlier subscription holds
        status = self.call("job.status", job=job)
        if status["state"] in FINISHED and on_progress is not None:
            # it finished before this look: the events already sent (to an earlier subscription)
            # still go to on_progress, the last of them its end
            for name, event in self.events([topic], timeout=poll):
                if name == topic:
                    on_progress(event)
                    if event["state"] in FINISHED:
                        break
        while status["state"] not in FINISHED:
            if deadline is not None and time.monotonic() > deadline:
                raise ClientTimeout(f"job {job} did not finish within {timeout:g} s")
            for name, event in self.events([topic], timeout=poll):
                if name != topic:   # another job's, through a wider subscription
                    continue
                status = event
                if on_progress is not None:
                    on_progress(status)
                if status["state"] in FINISHED:
                    break
            else:
                status = self.call("job.status", job=job)
        if topic in self._topics:
            self._sub.setsockopt(zmq.UNSUBSCRIBE, topic.encode())
            self._topics.discard(topic)
        return status

    # -- typed helpers, one per command ---------------------------------------------------

    def ping(self, timeout=None):
        return self.call("ping", timeout=timeout)

    def load(self, mesh, path, **extra):
        return self.call("mesh.load", mesh=mesh, path=str(path), **extra)

    def upload(self, mesh, vertices, faces, **extra):
        """Upload ``vertices (n,3)`` and ``faces (m,3)`` (arrays or lists; sent as binary arrays,
        which the engine's structure limits never count)."""
        return self.call("mesh.upload", mesh=mesh, vertices=_binary(vertices), faces=_binary(faces), **extra)

    def get(self, mesh, deformed=True, precision="f4"):
        """``(vertices (n,3), faces (m,3))``."""
        r = self.call("mesh.get", mesh=mesh, deformed=deformed, precision=precision)
        return r["vertices"], r["faces"]

    def meshes(self):
        return self.call("mesh.list")["meshes"]

    def delete_mesh(self, mesh):
        return self.call("mesh.delete", mesh=mesh)

    def set_handle(self, mesh, handle, vertices, weights=None, center=None, parent=None):
        """Set handle ``handle`` to vertex ids ``(k,)`` (sent as a binary array, like ``weights``),
        hanging from the handle named ``parent`` if given."""
        args = {"mesh": mesh, "handle": handle, "vertices": _binary(vertices)}
        if weights is not None:
            args["weights"] = _binary(weights)
        if center is not None:
            args["center"] = center
        if parent is not None:
            args["parent"] = parent
        return self.call("handle.set", **args)

    def select(self, mesh, **rule):
        """Vertex ids for one rule: ``sphere={center, radius}``, ``box={min, max}``, ``component=id``."""
        return self.call("handle.select", mesh=mesh, **rule)["vertices"]

    def handles(self, mesh):
        return self.call("handle.list", mesh=mesh)["handles"]

    def delete_handle(self, mesh, handle):
        return self.call("handle.delete", mesh=mesh, handle=handle)

    def deform(self, mesh, transforms, precision="f4"):
        """Deformed ``(n,3)`` positions for ``{handle: (4,4)}``."""
        return self.call("deform", mesh=mesh, transforms=transforms, precision=precision)["vertices"]

    def pose_create(self, mesh, pose):
        return self.call("pose.create", mesh=mesh, pose=pose)

    def pose_step(self, mesh, pose, handles, rotate=None, translate=None):
        args = {"mesh": mesh, "pose": pose, "handles": list(handles)}
        if rotate is not None:
            args["rotate"] = rotate
        if translate is not None:
            args["translate"] = translate
        return self.call("pose.step", **args)

    def pose_undo(self, mesh, pose):
        return self.call("pose.undo", mesh=mesh, pose=pose)

    def poses(self, mesh):
        return self.call("pose.list", mesh=mesh)["poses"]

    def pose_delete(self, mesh, pose):
        return self.call("pose.delete", mesh=mesh, pose=pose)

    def blend(self, mesh, weights, order=None):
        args = {"mesh": mesh, "weights": weights}
        if order is not None:
            args["order"] = order
        return self.call("pose.blend", **args)["vertices"]

    def drag(self, mesh, constraints, energy=None, mode="step", bounds="default", budget_ms=None, **extra):
        """Drag constraints ``[{handle, vertex, target}]`` through the pose library.

        ``mode``: ``"step"`` (one pass, per move of the target), ``"converge"``, or ``"settle"``
        (passes until nothing improves or ``budget_ms`` runs out: once the target stops).
        ``bounds``: ``"default"`` leaves them to the engine (``[0, 1]``, or on a mesh rigged by
        ``rig.humanoid`` its joints' ranges), weight bounds ``(lo, hi)``, ``None`` for the
        paper's unbounded search, or ``{pose: (lo, hi) or None}`` per pose (the others ``[0, 1]``).
        ``extra``: more ``drag`` arguments (``poses``, ``chain``, ``refine``, ...).
        """
        args = {"mesh": mesh, "constraints": constraints, "mode": mode, **extra}
        if isinstance(bounds, dict):
            args["bounds"] = {name: None if pair is None else list(pair) for name, pair in bounds.items()}
        elif bounds != "default":
            args["bounds"] = None if bounds is None else list(bounds)
        if energy is not None:
            args["energy"] = energy
        if budget_ms is not None:
            args["budget_ms"] = budget_ms
        return self.call("drag", **args)

    def animate(self, mesh, frames, fps=None, **extra):
        """Start an ``animate`` job of transform maps ``frames``; ``fps`` default the engine's;
        ``extra``: more ``animate`` arguments (``refine``, ``volume``, ...)."""
        if fps is not None:
            extra["fps"] = fps
        return self.call("animate", mesh=mesh, frames=frames, **extra)["job"]

    def walk(self, mesh, left_foot, right_foot, steps, step_length, slope_deg=0.0, **extra):
        return self.call("walk", mesh=mesh, left_foot=left_foot, right_foot=right_foot, steps=steps,
                         step_length=step_length, slope_deg=slope_deg, **extra)["job"]

    def job_status(self, job):
        return self.call("job.status", job=job)

    def job_result(self, job, vertices=True):
        return self.call("job.result", job=job, vertices=vertices)

    def job_cancel(self, job):
        return self.call("job.cancel", job=job)

    def save_scene(self, path, meshes=None):
        return self.call("scene.save", path=str(path), **({"meshes": meshes} if meshes else {}))

    def load_scene(self, path):
        return self.call("scene.load", path=str(path))

    def shutdown(self):
        return self.call("shutdown")


def _binary(value):
    """``value`` as a numpy array when it is numbers (sent as one binary array map), else as it is
    (for the engine to refuse with its coded error)."""
    try:
        array = np.asarray(value)
    except ValueError:  # ragged lists
        return value
    return array if array.dtype.kind in "iuf" else value


def _curve_keys(curve):
    import zmq.auth

    server_public, _ = zmq.auth.load_certificate(curve["server_public"])
    client_public, client_secret = zmq.auth.load_certificate(curve["client_secret"])
    return server_public, client_public, client_secret
