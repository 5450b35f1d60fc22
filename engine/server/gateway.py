"""The engine's front door: a process of its own that owns the client sockets.

Whatever the engine process computes (a 2M-vertex mesh, a deformer build, a selection, a
scene), this process keeps receiving requests and answering the cheap ones, because it shares
no interpreter (and no GIL) with that work. It binds the ``ROUTER`` (requests) and ``XPUB``
(events) sockets, applies CURVE when configured, and talks to the engine over two private
``ipc`` sockets:

- a request is answered here, *inline*, only when it is small, its connection has no request
  waiting at the engine (so replies to one connection keep the order of its requests) and it
  is ``ping``, ``job.status``, ``job.list`` or ``job.cancel`` on a job this process knows, or
  when it breaks the message limits (not msgpack, past the structure limits of
  :func:`engine.wire.codec.unpack_request`: checked here for frames up to :data:`SCAN_MAX`);
  everything else goes to the engine, which answers requests one at a time in arrival order;
- ``ping`` carries the engine's health (``engine``: its request loop idle, busy or dead, how
  long the current request has run, the age of its last heartbeat, jobs killed but still
  running); while the request loop is dead or silent past :data:`ENGINE_SILENT` seconds
  ``ping`` answers ``engine_unresponsive`` instead of a pong;
- replies to a client that does not read wait here, in order, up to ``max_backlog`` bytes
  per connection; past that bound each further reply gets a small ``overloaded`` error
  instead (so does a new request of that connection while none of its requests waits at the
  engine, without reaching it), and past the bound and :data:`OVERLOAD_BYTES` more nothing
  is queued (counted in ``ping`` and logged), so no reply is lost silently;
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
import time
from collections import deque

import msgpack
import zmq

from engine.errors import RiglessError
from engine.server.protocol import decode_request, encode_error, encode_reply
from engine.server.security import Curve
from engine.wire.codec import pack, unpack

log = logging.getLogger("engine.server.gateway")

#: Largest request frame the gateway answers itself, bytes.
INLINE_MAX = 64 << 10
#: Largest request frame the gateway checks against the message limits, bytes; bigger ones
#: (bulk array data) go to the engine unread, which checks them the same way.
SCAN_MAX = 16 << 20
#: Seconds without a heartbeat after which the engine is taken to be unresponsive.
ENGINE_SILENT = 30.0
#: Bytes of ``overloaded`` errors queued for a connection beyond its backlog bound.
OVERLOAD_BYTES = 1 << 20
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
        (the engine link's ``ipc`` addresses), ``max_message`` and ``max_backlog`` (bytes), and
        ``curve_secret`` / ``curve_clients`` (or None).
    """

    def __init__(self, spec):
        self.max_inline = min(INLINE_MAX, spec["max_message"])
        self.max_scan = min(SCAN_MAX, spec["max_message"])
        self.max_backlog = spec["max_backlog"]
        self.backlog = {}   # connection envelope -> [held bytes, deque of (envelope, frame)]
        self.dropped = 0    # replies not queued past the backlog and overload bounds
        self.health = {}    # the engine's last heartbeat
        self.beat = None    # time.monotonic() of that heartbeat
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
            self.router = self._socket(zmq.ROUTER, spec["endpoint"], {zmq.MAXMSGSIZE: 2 * spec["max_message"],
                                                                      zmq.ROUTER_MANDATORY: 1})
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
                ready = dict(poller.poll(10 if self.backlog else 1000))
                self._flush()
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
        if key in self.backlog and self.backlog[key][0] >= self.max_backlog and not self.pending.get(key):
            self._send(envelope, overloaded(_reply_id(frame.buffer), self.max_backlog))
            return
        if not self.pending.get(key) and len(frame) <= self.max_scan:
            reply = self._inline(frame.bytes, len(frame) <= self.max_inline)
            if reply is not None:
                self._send(envelope, reply)
                return
        self.pending[key] = self.pending.get(key, 0) + 1
        self.to_engine.send_multipart([REQUEST, pack(envelope), frame], copy=False)

    def _inline(self, frame, small):
        """The reply frame if this process can answer ``frame`` itself, else None: a coded
        error for a frame past the message limits, the answer to a cheap command if ``small``."""
        try:
            request_id, cmd, args = decode_request(frame)
        except RiglessError as exc:
            return encode_error(getattr(exc, "request_id", None), exc.to_dict())
        if cmd not in INLINE or not small:
            return None
        job = args.get("job")
        if cmd == "ping" and self.ping is not None:
            health = self._engine_health()
            if health["requests"] in ("dead", "unresponsive"):
                return encode_error(request_id, {"code": "engine_unresponsive", "details": health,
                                                 "message": f"the engine's request loop is {health['requests']}"})
            return encode_reply(request_id, {**self.ping, "engine": health})
        if cmd == "job.list":
            return encode_reply(request_id, {"jobs": list(self.jobs.values())})
        if cmd in ("job.status", "job.cancel") and isinstance(job, str) and job in self.jobs:
            if cmd == "job.status":
                return encode_reply(request_id, self.jobs[job])
            self.to_engine.send_multipart([CANCEL, job.encode()])
            state = self.jobs[job]["state"]
            if state == "queued":  # the engine cancels a queued job at once: say so before its event is back
                self.jobs[job] = {**self.jobs[job], "state": "cancelled"}
            return encode_reply(request_id, {"job": job, "state": state})
        return None

    def _engine_health(self):
        return engine_health(self.health, None if self.beat is None else time.monotonic() - self.beat, self.dropped)

    def _send(self, envelope, frame):
        """Send a reply, or queue it behind the connection's backlog (see the module docstring)."""
        key = tuple(envelope)
        if key not in self.backlog:
            try:
                self.router.send_multipart(envelope + [frame], flags=zmq.NOBLOCK, copy=False)
                return
            except zmq.Again:
                self.backlog[key] = [0, deque()]
            except zmq.ZMQError as exc:
                if exc.errno == zmq.EHOSTUNREACH:
                    return  # the client has gone: nobody to tell
                raise
        held = self.backlog[key]
        size = len(frame)
        if held[0] + size > self.max_backlog and held[1]:
            if held[0] > self.max_backlog + OVERLOAD_BYTES:
                self.dropped += 1
                if self.dropped & (self.dropped - 1) == 0:  # the 1st, 2nd, 4th, 8th...: a log, not a flood
                    log.warning("a client reads none of its replies: %d dropped past the backlog bound", self.dropped)
                return
            frame = overloaded(_reply_id(frame.buffer if isinstance(frame, zmq.Frame) else frame), self.max_backlog)
            size = len(frame)
        held[0] += size
        held[1].append(frame.bytes if isinstance(frame, zmq.Frame) else frame)

    def _flush(self):
        """Send what the backlogs hold, in order, until a client's queue is full again."""
        for key in list(self.backlog):
            held = self.backlog[key]
            while held[1]:
                try:
                    self.router.send_multipart(list(key) + [held[1][0]], flags=zmq.NOBLOCK)
                except zmq.Again:
                    break
                except zmq.ZMQError as exc:
                    if exc.errno != zmq.EHOSTUNREACH:
                        raise
                    held[1].clear()  # the client has gone
                    break
                held[0] -= len(held[1].popleft())
            if not held[1]:
                del self.backlog[key]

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
            self._send(envelope, frames[2])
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
            if "health" in meta:
                self.health, self.beat = meta["health"], time.monotonic()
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


def engine_health(beat, age, dropped):
    """``ping``'s ``engine`` map: the last heartbeat ``beat`` (a map, ``{}`` before the first),
    its ``age`` in seconds (None before the first) and the ``dropped`` replies; ``requests``
    reads ``unresponsive`` once the heartbeat is older than :data:`ENGINE_SILENT` seconds."""
    health = {"requests": "idle", **beat, "heartbeat_age": age, "dropped_replies": dropped}
    if age is not None and age > ENGINE_SILENT:
        health["requests"] = "unresponsive"
    return health


def overloaded(request_id, bound):
    """The ``overloaded`` error reply to ``request_id``."""
    return encode_error(request_id, {"code": "overloaded", "message": f"more than {bound} bytes of replies wait "
                                     "for this connection to read them: read replies before sending more"})


def _reply_id(buffer):
    """The ``id`` at the start of a request or reply frame (None if it cannot be read)."""
    try:
        unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
        unpacker.feed(bytes(buffer[:2048]))  # the id packs to at most 1 KiB and comes first in replies
        for _ in range(unpacker.read_map_header()):
            if unpacker.unpack() == "id":
                return unpacker.unpack()
            unpacker.skip()
    except Exception:  # a truncated or odd frame: reply without an id
        return None
    return None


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
