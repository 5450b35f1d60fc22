"""The engine's front door: a process of its own that owns the client sockets.

Whatever the engine process computes (a 2M-vertex mesh, a deformer build, a selection, a
scene), this process keeps receiving requests and answering the cheap ones, because it shares
no interpreter (and no GIL) with that work. It binds the ``ROUTER`` (requests) and ``XPUB``
(events) sockets, applies CURVE when configured, and talks to the engine over two private
``ipc`` sockets:

- a request is answered here, *inline*, only when it is small, its connection has no request
  waiting at the engine (so replies to one connection keep the order of its requests) and it
  is ``ping``, ``job.status``, ``job.list`` or ``job.cancel`` on a job this process knows;
  everything else, and anything it cannot parse, goes to the engine, which answers requests
  one at a time in arrival order;
- from the engine come replies, events (relayed to subscribers; ``job.*`` ones also keep the
  job table inline answers read), the current ``ping`` result and forgotten job ids;
- an event marked *sticky* (the start-up recovery report) is sent again whenever a subscriber
  subscribes to a prefix of its topic, so a subscriber that connected before start-up, or
  whose subscription arrived late, still gets it.

Run by :class:`engine.server.server.Server` as ``python -m engine.server.gateway`` with its
settings as JSON on stdin; it exits when told to, or with the engine process.
"""

import ctypes
import json
import logging
import os
import signal
import sys

import zmq

from engine.errors import RiglessError
from engine.server.protocol import decode_request, encode_reply
from engine.server.security import Curve
from engine.wire.codec import pack, unpack

log = logging.getLogger("engine.server.gateway")

#: Largest request frame the gateway itself decodes, bytes; bigger ones go to the engine unread.
INLINE_MAX = 64 << 10
#: Commands the gateway answers itself (see the module docstring).
INLINE = ("ping", "job.status", "job.list", "job.cancel")

# Message kinds on the engine link (first frame of each multipart message).
REQUEST, REPLY, EVENT, META, CANCEL, READY, FAILED, STOP = (b"R", b"P", b"E", b"M", b"C", b"O", b"F", b"S")


def link_socket(context, kind):
    """A socket of the engine-gateway link: unbounded queues (the engine bounds messages
    itself), two seconds to flush on close."""
    socket = context.socket(kind)
    socket.setsockopt(zmq.LINGER, 2000)
    socket.setsockopt(zmq.SNDHWM, 0)
    socket.setsockopt(zmq.RCVHWM, 0)
    return socket


class Gateway:
    """The gateway's sockets and tables (see the module docstring).

    Parameters
    ----------
    spec : dict
        ``endpoint``, ``events`` (client-facing addresses), ``to_engine`` and ``from_engine``
        (the engine link's ``ipc`` addresses), ``max_message`` (bytes), and ``curve_secret``
        / ``curve_clients`` (or None).
    """

    def __init__(self, spec):
        self.max_inline = min(INLINE_MAX, spec["max_message"])
        self.context = zmq.Context()
        self.to_engine = self._link(zmq.PUSH, spec["to_engine"])
        self.from_engine = self._link(zmq.PULL, spec["from_engine"])
        self.curve = Curve(spec["curve_secret"], spec["curve_clients"]) if spec["curve_secret"] else None
        self.pending = {}   # connection envelope -> requests waiting at the engine
        self.jobs = {}      # job id -> its last status, in submission order
        self.sticky = []    # (topic, payload frame) replayed to new subscribers
        self.ping = None    # the engine's current ping result
        try:
            if self.curve is not None:
                self.curve.start(self.context)
            self.router = self._socket(zmq.ROUTER, spec["endpoint"], {zmq.MAXMSGSIZE: 2 * spec["max_message"]})
            self.xpub = self._socket(zmq.XPUB, spec["events"], {zmq.XPUB_VERBOSE: 1})
        except (zmq.ZMQError, RiglessError) as exc:
            message = f"cannot bind {spec['endpoint']} / {spec['events']}: {exc}"
            self.to_engine.send_multipart([FAILED, message.encode()])
            self.close()  # delivers the failure before this process exits
            raise
        self.to_engine.send(READY)

    def _link(self, kind, address):
        socket = link_socket(self.context, kind)
        socket.connect(address)
        return socket

    def _socket(self, kind, endpoint, options):
        socket = self.context.socket(kind)
        socket.setsockopt(zmq.LINGER, 1000)
        for option, value in options.items():
            socket.setsockopt(option, value)
        try:
            if self.curve is not None:
                self.curve.apply(socket)
            socket.bind(endpoint)
        except BaseException:
            socket.close(0)  # an open socket would hold up the context's term(), and so the exit
            raise
        return socket

    def run(self):
        """Relay until the engine says stop; returns the exit status."""
        poller = zmq.Poller()
        for socket in (self.router, self.xpub, self.from_engine):
            poller.register(socket, zmq.POLLIN)
        try:
            while True:
                ready = dict(poller.poll(1000))
                if self.router in ready:
                    self._request(self.router.recv_multipart(copy=False))
                if self.xpub in ready:
                    self._subscription(self.xpub.recv())
                if self.from_engine in ready and not self._engine(self.from_engine.recv_multipart(copy=False)):
                    return 0
        finally:
            self.close()

    def _request(self, frames):
        envelope, frame = [f.bytes for f in frames[:-1]], frames[-1]
        key = tuple(envelope)
        if not self.pending.get(key) and len(frame) <= self.max_inline:
            reply = self._inline(frame.bytes)
            if reply is not None:
                self.router.send_multipart(envelope + [reply])
                return
        self.pending[key] = self.pending.get(key, 0) + 1
        self.to_engine.send_multipart([REQUEST, pack(envelope), frame], copy=False)

    def _inline(self, frame):
        """The reply frame if this process can answer ``frame`` itself, else None."""
        try:
            request_id, cmd, args = decode_request(frame)
        except RiglessError:
            return None  # the engine sends the coded error
        if cmd not in INLINE:
            return None
        job = args.get("job")
        if cmd == "ping" and self.ping is not None:
            return encode_reply(request_id, self.ping)
        if cmd == "job.list":
            return encode_reply(request_id, {"jobs": list(self.jobs.values())})
        if cmd in ("job.status", "job.cancel") and isinstance(job, str) and job in self.jobs:
            if cmd == "job.status":
                return encode_reply(request_id, self.jobs[job])
            self.to_engine.send_multipart([CANCEL, job.encode()])
            return encode_reply(request_id, {"job": job, "state": self.jobs[job]["state"]})
        return None

    def _subscription(self, message):
        """Replay sticky events to a new subscription (``\\x01`` + topic prefix)."""
        if message[:1] != b"\x01":
            return
        prefix = message[1:]
        for topic, payload in self.sticky:
            if topic.startswith(prefix):
                self.xpub.send_multipart([topic, payload])

    def _engine(self, frames):
        """Handle one message from the engine; False once it says stop."""
        kind = frames[0].bytes
        if kind == REPLY:
            envelope = unpack(frames[1].bytes)
            key = tuple(envelope)
            if self.pending.get(key, 1) > 1:
                self.pending[key] -= 1
            else:
                self.pending.pop(key, None)
            self.router.send_multipart(envelope + [frames[2]], copy=False)
        elif kind == EVENT:
            topic, payload, sticky = frames[1].bytes, frames[2].bytes, frames[3].bytes == b"1"
            if topic.startswith(b"job."):
                status = unpack(payload)
                self.jobs[status["job"]] = status
            if sticky:
                self.sticky.append((topic, payload))
            self.xpub.send_multipart([topic, payload])
        elif kind == META:
            meta = unpack(frames[1].bytes)
            self.ping = meta.get("ping", self.ping)
            for job in meta.get("forget", ()):
                self.jobs.pop(job, None)
        elif kind == STOP:
            return False
        return True

    def close(self):
        for name in ("router", "xpub", "to_engine", "from_engine"):
            if hasattr(self, name):
                getattr(self, name).close()
        if getattr(self, "curve", None) is not None:
            self.curve.stop()
        self.context.term()


def _die_with_parent(parent):
    """Ask Linux to kill this process when the engine process dies (even by ``kill -9``)."""
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the engine died before the request took effect
        sys.exit(1)


def main():
    spec = json.load(sys.stdin)
    _die_with_parent(spec["parent"])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the engine, which stops us in order
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    try:
        gateway = Gateway(spec)
    except (zmq.ZMQError, RiglessError):
        return 2
    return gateway.run()


if __name__ == "__main__":
    sys.exit(main())
