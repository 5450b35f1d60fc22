"""The engine connection: the shared rigless client, plus a non-blocking request channel.

The client module is imported from the copy that ``clients/blender/build.py`` bundles into the
extension zip (``<package>.client``); in a repository checkout whose root is importable it is
``clients.python.client``. Either way there is one client and one codec in the
project. pyzmq and msgpack come from the wheels the extension bundles.

:class:`Channel` is what Blender's timers use: requests go out on a DEALER socket at once and
replies are collected by :meth:`Channel.poll` with a zero timeout, so the UI never waits. While
it is polled it pings the engine on a socket of its own (the engine's gateway answers ``ping`` at
once, however busy the engine is): an engine that does not answer within :data:`LOST_AFTER`
seconds is gone (one whose gateway says it is unresponsive is stuck), and every request still
waiting is answered ``engine_lost``.
"""

import importlib
import importlib.util
import itertools
import time


def _import_client():
    """The bundled client and codec, else (in a repository checkout) the project's own."""
    if importlib.util.find_spec(f"{__package__}.client") is not None:
        return (importlib.import_module(f"{__package__}.client"),
                importlib.import_module(f"{__package__}.codec"))
    return importlib.import_module("clients.python.client"), importlib.import_module("engine.wire.codec")


client, codec = _import_client()
import zmq  # noqa: E402  (after the client, whose import error says what is missing)

from . import health  # noqa: E402

RemoteError = client.RemoteError
ClientTimeout = client.ClientTimeout

#: Seconds between two pings while a channel is polled.
PING_EVERY = 0.25
#: Seconds without an answer to a ping after which the engine is taken for gone.
LOST_AFTER = 1.5
#: Seconds a timed-out call's diagnosis waits for the engine's ``ping``.
DIAGNOSE_WAIT = 1.0


def curve_option(server_public, client_secret):
    """The client's ``curve`` argument from two key file paths, or None when both are empty."""
    if not server_public and not client_secret:
        return None
    if not (server_public and client_secret):
        raise ValueError("CURVE needs both the server's public key file and this client's secret key file")
    return {"server_public": server_public, "client_secret": client_secret}


def _socket(endpoint, curve):
    socket = zmq.Context.instance().socket(zmq.DEALER)
    socket.setsockopt(zmq.LINGER, 0)
    if curve is not None:
        keys = client._curve_keys(curve)  # the client's own key loading, not a second copy
        socket.curve_serverkey, socket.curve_publickey, socket.curve_secretkey = keys
    socket.connect(endpoint)
    return socket


def connect(endpoint, curve=None, timeout=5.0):
    """A :class:`client.Client` on ``endpoint`` that answered ``ping``; returns ``(client, ping)``."""
    c = client.Client(endpoint, timeout=timeout, curve=curve)
    try:
        return c, call(c, "ping", timeout=timeout, curve=curve)
    except Exception:
        c.close()
        raise


def engine_health(endpoint, curve=None, wait=DIAGNOSE_WAIT):
    """The engine's ``ping`` answer on a fresh socket within ``wait`` seconds, or None if none came.

    An error answer (``engine_unresponsive``) is returned as ``{"error": {code, message, details}}``.
    """
    socket = _socket(endpoint, curve)
    try:
        socket.send(codec.pack({"id": 0, "cmd": "ping"}), zmq.NOBLOCK)
        if not socket.poll(wait * 1000):
            return None
        reply = codec.unpack(socket.recv())
        return reply.get("result", {}) if reply.get("ok") else {"error": reply.get("error") or {}}
    except zmq.Again:
        return None
    finally:
        socket.close()


def call(c, cmd, timeout, curve=None, **args):
    """``c.call(cmd, timeout=timeout, **args)``; a timeout says whether the engine is slow or missing.

    Raises
    ------
    ClientTimeout
        No reply within ``timeout``; its message (:func:`health.timeout_message`) tells an engine
        that is running but busy from one that does not answer at all.
    """
    try:
        return c.call(cmd, timeout=timeout, **args)
    except ClientTimeout:
        ping = None if cmd == "ping" else engine_health(c.endpoint, curve)
        raise ClientTimeout(health.timeout_message(cmd, c.endpoint, timeout, ping)) from None


class Channel:
    """Requests whose replies are handled later, from a timer, without blocking.

    Parameters
    ----------
    endpoint : str
    curve : dict, optional
        As for :class:`client.Client`.
    """

    def __init__(self, endpoint, curve=None):
        self.endpoint = endpoint
        self._socket = _socket(endpoint, curve)
        self._pinger = _socket(endpoint, curve)
        self._ids = itertools.count(1)
        self._pending = {}
        self._ping = None  # the id of the ping without an answer yet (sent at _pinged)
        self._pinged = 0.0
        #: ``time.monotonic()`` when the engine was last found gone (or stuck), else None, and why.
        self.lost_at, self.lost = None, None
        #: The engine's health from its last ``ping`` (``ping``'s ``engine`` map).
        self.health = {}

    def request(self, cmd, on_reply, **args):
        """Send ``cmd`` now; ``on_reply(ok, result_or_error)`` runs in a later :meth:`poll`."""
        request_id = next(self._ids)
        self._pending[request_id] = on_reply
        self._socket.send(codec.pack({"id": request_id, "cmd": cmd, "args": args}, float_dtype="<f8"),
                          zmq.NOBLOCK)
        return request_id

    @property
    def waiting(self):
        """Number of requests still without a reply."""
        return len(self._pending)

    def poll(self):
        """Handle every reply that has arrived (never waits) and ping; returns how many were handled."""
        self._heartbeat()
        handled = 0
        while self._socket.poll(0):
            reply = codec.unpack(self._socket.recv())
            on_reply = self._pending.pop(reply.get("id"), None)
            if on_reply is None:
                continue
            handled += 1
            if reply.get("ok"):
                on_reply(True, codec.decode_arrays(reply.get("result", {})))
            else:
                on_reply(False, reply.get("error") or {"code": "error", "message": ""})
        return handled

    def _heartbeat(self):
        """Ping every :data:`PING_EVERY` s; no answer within :data:`LOST_AFTER` s fails what waits."""
        now = time.monotonic()
        while self._pinger.poll(0):
            reply = codec.unpack(self._pinger.recv())
            if self._ping is None or reply.get("id") != self._ping:
                continue  # an answer that came after the engine was given up
            self._ping = None
            if not reply.get("ok"):  # engine_unresponsive: the gateway is there, the engine is stuck
                return self._lose(now, health.stuck_message(self.endpoint, (reply.get("error") or {}).get("message")))
            self.health = reply["result"].get("engine", {})
        if self._ping is not None and now - self._pinged > LOST_AFTER:
            self._lose(now, health.lost_message(self.endpoint, LOST_AFTER))
        elif self._ping is None and now - self._pinged >= PING_EVERY:
            request_id = next(self._ids)
            self._pinger.send(codec.pack({"id": request_id, "cmd": "ping"}), zmq.NOBLOCK)
            self._ping, self._pinged = request_id, now

    def _lose(self, now, message):
        self._ping, self.lost_at, self.lost = None, now, message
        error = {"code": "engine_lost", "message": message}
        pending, self._pending = self._pending, {}
        for on_reply in pending.values():
            on_reply(False, error)

    def close(self):
        self._socket.close()
        self._pinger.close()
        self._pending.clear()
