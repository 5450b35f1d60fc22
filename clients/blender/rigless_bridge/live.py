"""Live editing: stream the handle empties to the engine and show its result in the live shape key.

One request is in flight at a time and nothing is sent while the empties stay put. In drag mode
each move sends one cheap search step; once the empties have been still for ``settle_delay``
seconds, the converging search runs once (:data:`SETTLE_MODE`), so a released empty settles.
Live editing stops, saying why in the status line, when the mesh's topology is no longer the one
sent (nothing is written) or when the engine goes away (:class:`remote.Channel` notices it).
"""

import time

import bpy
import numpy as np

from . import binding, empties, results, session

#: ``drag`` mode for each move of an empty: one search step, fast enough to follow the mouse.
STEP_MODE = "step"
#: ``drag`` mode once the empties are still: search to convergence. The engine's coming ``"settle"``
#: mode (with ``budget_ms``) replaces it here.
SETTLE_MODE = "converge"


class LiveDeform:
    """Stream the empties and write the engine's result into the live shape key.

    Parameters
    ----------
    obj : bpy.types.Object
        A mesh object sent with :func:`binding.send_mesh`.
    mode : {"deform", "drag"}
        ``deform`` sends the empties' transforms; ``drag`` pulls the empties' rest points to their
        current locations through the engine's pose library.
    interval : float
        Seconds between ticks.
    settle_delay : float
        Drag: seconds of stillness before the converging search.
    """

    def __init__(self, obj, mode="deform", interval=1 / 30, settle_delay=0.2):
        self.obj_name, self.mode, self.interval, self.settle_delay = obj.name, mode, interval, settle_delay
        self.handles = list(obj.get("rigless_handles", []))
        self.last_sent = None
        self.last_move = time.monotonic()
        self.settled = True  # nothing to settle before the first move
        self.in_flight = False
        self.sent = {STEP_MODE: 0, SETTLE_MODE: 0, "deform": 0}
        self.applied = 0
        self.latency = None
        self.error = None
        self.drag = None
        self.running = True
        self.started = time.monotonic()

    @property
    def obj(self):
        return bpy.data.objects.get(self.obj_name)

    def _pose(self):
        """``(request args, key)``: what to send for the empties now; key None when none is bound."""
        obj = self.obj
        if self.mode == "drag":
            args = {"constraints": empties.drag_constraints(obj, self.handles)}
            parts = [c["target"] for c in args["constraints"]]
        else:
            args = {"transforms": empties.handle_transforms(obj, self.handles)}
            parts = [M.ravel() for M in args["transforms"].values()]
        return args, (np.concatenate(parts) if parts else None)

    def tick(self):
        """One non-blocking step; returns the next interval, or None when stopped."""
        if not self.running or session.current is None or self.obj is None:
            self.running = False
            return None
        channel = session.current.channel
        channel.poll()
        if self.running and channel.lost_at is not None and channel.lost_at > self.started:
            self._halt(channel.lost)
        if self.running and self.obj.mode == "OBJECT":
            try:
                binding.check_topology(self.obj, digest=False)
            except binding.TopologyChanged as exc:
                self._halt(str(exc))
        if not self.running:
            return None
        if self.in_flight or self.obj.mode != "OBJECT":  # shape keys are not written in Edit Mode
            return self.interval
        args, key = self._pose()
        now = time.monotonic()
        moved = key is not None and (self.last_sent is None or key.shape != self.last_sent.shape
                                     or not np.allclose(key, self.last_sent, atol=1e-7))
        if moved:
            self.last_sent, self.last_move, self.settled = key, now, False
            self._send(args, STEP_MODE if self.mode == "drag" else "deform")
        elif self.mode == "drag" and not self.settled and now - self.last_move >= self.settle_delay:
            self.settled = True
            self._send(args, SETTLE_MODE)
        return self.interval

    def _send(self, args, mode):
        self.in_flight = True
        self.sent[mode] += 1
        sent = time.monotonic()
        if mode != "deform":
            args = {**args, "mode": mode}
        session.current.channel.request("drag" if self.mode == "drag" else "deform",
                                        lambda ok, r: self._reply(ok, r, sent), mesh=self.obj_name, **args)

    def _reply(self, ok, result, sent):
        self.in_flight = False
        self.latency = time.monotonic() - sent
        if not ok and result.get("code") == "engine_lost":
            return self._halt(result.get("message"))
        if not ok:
            self.error = f"{result.get('code')}: {result.get('message')}"
            session.current.status = f"live: {self.error}"
            return
        self.error = None
        if self.mode == "drag":
            self.drag = {k: result[k] for k in ("weights", "error", "reached") if k in result}
            self.drag["settled"] = self.settled
        obj = self.obj
        if obj is not None and self.running:
            try:
                binding.check_topology(obj, digest=False)
                results.set_live(obj, result["vertices"])  # refuses a result of another vertex count
            except ValueError as exc:
                return self._halt(str(exc))
            self.applied += 1

    def _halt(self, why):
        """Stop on the next tick, saying ``why`` in the status line."""
        self.running = False
        self.error = f"live stopped: {why}"
        if session.current is not None:
            session.current.status = self.error

    def stop(self):
        self.running = False
        session.stop_timer(self)
