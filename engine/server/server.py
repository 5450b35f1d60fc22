"""The engine process: a ROUTER socket answering requests and a PUB socket broadcasting events.

One thread runs the request loop (decode, dispatch through :mod:`engine.server.commands`, reply);
jobs run on worker threads and publish through :class:`Events`, whose own thread owns the PUB
socket (ZeroMQ sockets are not thread-safe). Any failure inside a command becomes an error
reply; the loop itself never stops on bad input.
"""

import logging
import os
import queue
import signal
import sys
import threading
from dataclasses import dataclass

import zmq

from engine.core.files import Workspace
from engine.errors import RiglessError
from engine.pluginhost.registry import Registry
from engine.pluginhost.views import frozen_map
from engine.server.commands import builtin_commands
from engine.server.context import MAX_JOBS, MAX_MESSAGE, MAX_VERTICES, Context, Limits
from engine.server.jobs import Jobs
from engine.server.requests import answer
from engine.server.security import Curve, check_binds
from engine.server.state import State
from engine.wire import DEFAULT_ENDPOINT, DEFAULT_EVENTS
from engine.wire.codec import pack

log = logging.getLogger(__name__)

#: Seconds the request loop waits before re-checking whether it should stop.
POLL_SECONDS = 0.1


@dataclass
class Config:
    """Everything ``rigless serve`` takes (see ``rigless serve --help``)."""

    endpoint: str = DEFAULT_ENDPOINT
    events: str = DEFAULT_EVENTS
    state: str = None
    workspace: str = "."
    plugins: object = None  # a directory, several joined by os.pathsep, or a list of them
    max_message: int = MAX_MESSAGE
    max_vertices: int = MAX_VERTICES
    max_jobs: int = MAX_JOBS
    workers: int = 2
    curve_secret: str = None
    curve_clients: str = None


class Events:
    """Thread-safe publisher: ``publish(topic, payload)`` from any thread; one thread sends."""

    def __init__(self, socket):
        self._socket = socket
        self._queue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._send_all, name="events", daemon=True)
        self._thread.start()

    def publish(self, topic, payload):
        self._queue.put((topic, payload))

    def close(self):
        self._queue.put(None)
        self._thread.join(2.0)

    def _send_all(self):
        while (item := self._queue.get()) is not None:
            topic, payload = item
            try:
                self._socket.send_multipart([topic.encode(), pack(payload)])
            except (zmq.ZMQError, TypeError) as exc:
                log.warning("could not publish on %s: %s", topic, exc)


class _EventLogHandler(logging.Handler):
    """Forwards engine warnings and errors to the ``log`` topic."""

    def __init__(self, events):
        super().__init__(logging.WARNING)
        self.events = events

    def emit(self, record):
        self.events.publish("log", {"level": record.levelname.lower(), "message": record.getMessage()})


class Server:
    """Binds the sockets and answers requests until ``shutdown`` or a signal.

    Raises
    ------
    SecurityError
        ``insecure_bind`` for a non-loopback endpoint without CURVE keys.
    """

    def __init__(self, config):
        curve = Curve(config.curve_secret, config.curve_clients) if config.curve_secret else None
        check_binds([config.endpoint, config.events], curve)
        state = State(config.state)
        self.config = config
        self.context = zmq.Context()
        self.curve = curve
        if curve is not None:
            curve.start(self.context)
        self.router = self._socket(zmq.ROUTER, config.endpoint, {zmq.MAXMSGSIZE: 2 * config.max_message})
        self.pub = self._socket(zmq.PUB, config.events)
        self.events = Events(self.pub)
        self._log_handler = _EventLogHandler(self.events)
        logging.getLogger("engine").addHandler(self._log_handler)
        limits = Limits(config.max_message, config.max_vertices, config.max_jobs)
        self.commands = builtin_commands()
        self.plugins = Registry(self.commands, _directories(config.plugins), publish=self.events.publish)
        jobs = Jobs(self.events.publish, config.max_jobs, config.workers, on_finish=self._after_job)
        self.ctx = Context(state=state, jobs=jobs, workspace=Workspace(config.workspace),
                           publish=self.events.publish, commands=self.commands, plugins=self.plugins,
                           limits=limits)
        self.plugins.reload()
        recovery = self.ctx.state.recovery
        if recovery["corrupt_tail"]:
            log.error("state: a corrupt journal tail was set aside, see %s", recovery["corrupt_tail"]["moved_to"])

    def _socket(self, kind, endpoint, options=None):
        socket = self.context.socket(kind)
        socket.setsockopt(zmq.LINGER, 1000)
        for option, value in (options or {}).items():
            socket.setsockopt(option, value)
        if self.curve is not None:
            self.curve.apply(socket)
        socket.bind(endpoint)
        return socket

    def run(self):
        """Serve until ``shutdown``; returns after a clean snapshot."""
        log.info("rigless engine: requests on %s, events on %s, workspace %s%s", self.config.endpoint,
                 self.config.events, self.ctx.workspace.root,
                 f", state in {self.config.state}" if self.config.state else "")
        try:
            while not self.ctx.stopping:
                if not self.router.poll(POLL_SECONDS * 1000):
                    continue
                frames = self.router.recv_multipart()
                self.router.send_multipart(frames[:-1] + [self.handle(frames[-1])])
        finally:
            self.close()

    def handle(self, frame):
        """The reply frame for one request frame; never raises."""
        return answer(self.ctx, frame)

    def _after_job(self, job):
        if self.plugins.wants("after_job"):
            result = job.result if job.state == "done" else None
            self.plugins.emit("after_job", {"job": job.status(),
                                            "result": None if result is None else frozen_map(result)})

    def stop(self, *_):
        self.ctx.stopping = True

    def close(self):
        self.ctx.jobs.shutdown()
        self.ctx.state.close()
        logging.getLogger("engine").removeHandler(self._log_handler)
        self.events.close()
        self.router.close()
        self.pub.close()
        if self.curve is not None:
            self.curve.stop()
        self.context.term()
        log.info("rigless engine stopped")


def _directories(spec):
    """Plugin directories from ``Config.plugins``: None, a path (or several joined by os.pathsep), or a list."""
    if not spec:
        return []
    return [d for d in (spec.split(os.pathsep) if isinstance(spec, str) else spec) if d]


def serve(config):
    """Run an engine in this process for ``config``; returns the exit status for ``rigless serve``."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    sys.setswitchinterval(0.001)  # keep the request loop responsive while job threads compute
    try:
        server = Server(config)
    except RiglessError as exc:
        log.error("%s", exc.message)
        return 2
    except zmq.ZMQError as exc:
        log.error("cannot bind %s / %s: %s", config.endpoint, config.events, exc)
        return 2
    signal.signal(signal.SIGTERM, server.stop)
    signal.signal(signal.SIGINT, server.stop)
    server.run()
    return 0
