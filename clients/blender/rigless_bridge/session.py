"""The one engine session of this Blender process, and the timers its runners tick on.

A runner (live deformation, a bake) has ``tick()``, which does only non-blocking work and returns
the seconds until its next tick, or None when it is finished; :func:`start_timer` hands it to
``bpy.app.timers``, so the UI never waits for the engine.
"""

import bpy

from . import remote


class Session:
    """A connection to one engine: a blocking client for one-off commands, a channel for timers."""

    def __init__(self, endpoint, curve=None, timeout=5.0):
        self.client, self.info = remote.connect(endpoint, curve=curve, timeout=timeout)
        self.channel = remote.Channel(endpoint, curve=curve)
        self.endpoint, self.curve, self.timeout = endpoint, curve, timeout
        self.live = None
        self.bakes = []
        self.status = f"connected to {endpoint} (engine {self.info.get('version', '?')})"

    def call(self, cmd, timeout=None, **args):
        """One blocking command (:func:`remote.call`: a timeout says whether the engine is slow or gone)."""
        return remote.call(self.client, cmd, self.timeout if timeout is None else timeout, self.curve, **args)

    def stop_live(self):
        if self.live is not None:
            self.live.stop()
            self.live = None

    def close(self):
        self.stop_live()
        for bake in self.bakes:
            bake.cancel()
        self.channel.close()
        self.client.close()


#: The current session (None when not connected); Blender properties cannot hold sockets.
current = None


def connect(endpoint, curve=None, timeout=5.0):
    global current
    disconnect()
    current = Session(endpoint, curve=curve, timeout=timeout)
    return current


def disconnect():
    global current
    if current is not None:
        current.close()
    current = None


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
