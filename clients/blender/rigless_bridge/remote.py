"""The engine connection: the shared rigless client, plus a non-blocking request channel.

The client module is imported from the copy that ``clients/blender/build.py`` bundles into the
extension zip (``<package>.client``); in a repository checkout whose root is importable it is
``clients.python.client``. Either way there is one client and one codec in the
project. pyzmq and msgpack come from the wheels the extension bundles.

:class:`Channel` is what Blender's timers use: requests go out on a DEALER socket at once and
replies are collected by :meth:`Channel.poll` with a zero timeout, so the UI never waits.
"""

import importlib
import importlib.util
import itertools


def _import_client():
    """The bundled client and codec, else (in a repository checkout) the project's own."""
    if importlib.util.find_spec(f"{__package__}.client") is not None:
        return (importlib.import_module(f"{__package__}.client"),
                importlib.import_module(f"{__package__}.codec"))
    return importlib.import_module("clients.python.client"), importlib.import_module("engine.wire.codec")


client, codec = _import_client()
import zmq  # noqa: E402  (after the client, whose import error says what is missing)

RemoteError = client.RemoteError


def curve_option(server_public, client_secret):
    """The client's ``curve`` argument from two key file paths, or None when both are empty."""
    if not server_public and not client_secret:
        return None
    if not (server_public and client_secret):
        raise ValueError("CURVE needs both the server's public key file and this client's secret key file")
    return {"server_public": server_public, "client_secret": client_secret}


def connect(endpoint, curve=None, timeout=5.0):
    """A :class:`client.Client` on ``endpoint`` that answered ``ping``; returns ``(client, ping)``."""
    c = client.Client(endpoint, timeout=timeout, curve=curve)
    try:
        return c, c.ping(timeout=timeout)
    except Exception:
        c.close()
        raise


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
        self._socket = zmq.Context.instance().socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        if curve is not None:
            keys = client._curve_keys(curve)  # the client's own key loading, not a second copy
            self._socket.curve_serverkey, self._socket.curve_publickey, self._socket.curve_secretkey = keys
        self._socket.connect(endpoint)
        self._ids = itertools.count(1)
        self._pending = {}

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
        """Handle every reply that has arrived (never waits); returns how many were handled."""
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

    def close(self):
        self._socket.close()
        self._pending.clear()
