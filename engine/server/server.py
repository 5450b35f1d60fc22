"""The engine process: state, commands and jobs, behind a gateway process that owns the sockets.

``rigless serve`` starts :class:`Server`, which recovers the state, starts the gateway
(:mod:`engine.server.gateway`: the ``ROUTER`` and ``PUB`` sockets, ordering, the cheap
commands) and then serves what the gateway forwards. The main thread receives from the
gateway; one worker thread answers the forwarded requests one at a time in arrival order
(:func:`engine.server.requests.answer`), so every command sees the state as the previous one
left it and replies to a connection keep the order of its requests; jobs run on their own
threads (:mod:`engine.server.jobs`). Replies and events go back through one
:class:`~engine.server.outbox.Outbox`. Any failure inside a command becomes an error reply,
and nothing a request does ends the request loop: whatever escapes a request (even a
``BaseException``) is answered as ``internal_error``, and should the worker thread die all
the same, the main thread logs it and starts another. Every :data:`HEARTBEAT` seconds the
main thread sends the gateway the engine's health (:meth:`Server.health`), which ``ping``
reports, so a gateway never answers for an engine that has stopped.
"""

import json
import logging
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zmq
from zmq.utils.monitor import recv_monitor_message

import engine
from engine.core.files import Workspace
from engine.errors import RiglessError
from engine.pluginhost.registry import Registry
from engine.pluginhost.views import frozen_map
from engine.server.commands import builtin_commands
from engine.server.context import Context, Limits
from engine.server.gateway import CANCEL, FAILED, READY, REQUEST, link_socket
from engine.server.jobs import Jobs
from engine.server.outbox import Outbox
from engine.server.protocol import Args
from engine.server.requests import answer, error_reply
from engine.server.security import Curve, check_binds
from engine.server.state import State
from engine.server.warmup import WarmUp
from engine.wire import DEFAULT_ENDPOINT, DEFAULT_EVENTS

log = logging.getLogger(__name__)

#: Seconds the main loop waits before re-checking whether it should stop.
POLL_SECONDS = 0.1
#: Seconds the gateway may take to bind its sockets.
GATEWAY_START = 30.0
#: Seconds a request still running at shutdown may take before the engine stops without a snapshot.
SHUTDOWN_WAIT = 30.0
#: Seconds between two heartbeats (the engine's health) sent to the gateway.
HEARTBEAT = 0.5


@dataclass
class Config:
    """Everything ``rigless serve`` takes (see ``rigless serve --help``)."""

    endpoint: str = DEFAULT_ENDPOINT
    events: str = DEFAULT_EVENTS
    state: str = None
    workspace: str = "."
    plugins: object = None  # a directory, several joined by os.pathsep, or a list of them
    limits: Limits = field(default_factory=Limits)
    workers: int = 2
    curve_secret: str = None
    curve_clients: str = None
    warm_up: bool = True   # load the readers and kernels a first request reaches, on a thread (engine.server.warmup)


class _EventLogHandler(logging.Handler):
    """Forwards engine warnings and errors to the ``log`` topic; a record's ``extra`` ``event``
    map is added to the payload, and ``sticky`` makes it reach later subscribers too."""

    def __init__(self, publish):
        super().__init__(logging.WARNING)
        self.publish = publish

    def emit(self, record):
        payload = {"level": record.levelname.lower(), "message": record.getMessage(), **getattr(record, "event", {})}
        self.publish("log", payload, sticky=getattr(record, "sticky", False))


class Server:
    """Recovers the state, starts the gateway and serves until ``shutdown`` or a signal.

    Raises
    ------
    SecurityError
        ``insecure_bind`` for a non-loopback endpoint without CURVE keys, ``curve_keys_missing``.
    StateError
        ``state_corrupt`` for a damaged snapshot.
    RiglessError
        ``gateway_failed`` when the sockets cannot be bound.
    """

    def __init__(self, config):
        curve = Curve(config.curve_secret, config.curve_clients) if config.curve_secret else None
        check_binds([config.endpoint, config.events], curve)  # the gateway binds and applies the keys
        state = State(config.state)
        self.config = config
        self.context = zmq.Context()
        self.inbox, outbox, self.gateway = self._start_gateway(config)
        self.outbox = Outbox(outbox)
        self._log_handler = _EventLogHandler(self.outbox.publish)
        logging.getLogger("engine").addHandler(self._log_handler)
        self.commands = builtin_commands()
        self.plugins = Registry(self.commands, _directories(config.plugins), publish=self.outbox.publish)
        jobs = Jobs(self.outbox.publish, config.limits, config.workers, on_finish=self._after_job,
                    on_forget=lambda ids: self.outbox.meta({"forget": ids}), before_fork=lambda: self.warm_up.wait())
        self.warm_up = WarmUp(config.warm_up)   # after Jobs, which puts BLAS on one thread for the forks
        self.ctx = Context(state=state, jobs=jobs, workspace=Workspace(config.workspace),
                           publish=self.outbox.publish, commands=self.commands, plugins=self.plugins,
                           limits=config.limits, health=self.health)
        self.plugins.reload()
        tail = state.recovery["corrupt_tail"]
        if tail:
            message = (f"state: {tail['bytes']} byte(s) of the journal at offset {tail['offset']} were set aside "
                       f"({tail['reason']}), see {tail['moved_to']}")
            log.error("%s", message, extra={"event": {"recovery": tail}, "sticky": True})
        self._requests = queue.SimpleQueue()
        self._current = None   # time.monotonic() when the request being answered began
        self._envelope = None  # the connection awaiting that request's reply
        self._restarts = 0
        self._worker = self._start_worker()
        self._ping = None
        self._send_ping()

    def _start_gateway(self, config):
        """Bind the private link, start the gateway process, wait until it has bound the client
        sockets; ``(inbox PULL, outbox PUSH, process)``."""
        folder = tempfile.mkdtemp(prefix="rigless-link-")  # mode 0700: only this user can connect
        addresses = {name: f"ipc://{folder}/{name}" for name in ("to_engine", "from_engine")}
        inbox, outbox = link_socket(self.context, zmq.PULL), link_socket(self.context, zmq.PUSH)
        monitor = None
        try:
            for socket, name in ((inbox, "to_engine"), (outbox, "from_engine")):
                socket.bind(addresses[name])
            monitor = outbox.get_monitor_socket(zmq.EVENT_ACCEPTED)   # before the gateway can connect
            spec = {**addresses, "endpoint": config.endpoint, "events": config.events, "parent": os.getpid(),
                    "max_message": config.limits.max_message, "max_backlog": config.limits.max_backlog_bytes,
                    "curve_secret": config.curve_secret,
                    "curve_clients": config.curve_clients}
            package = str(Path(engine.__file__).resolve().parents[1])  # the gateway runs this same code
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [package, os.environ.get("PYTHONPATH")]))}
            process = subprocess.Popen([sys.executable, "-m", "engine.server.gateway"], stdin=subprocess.PIPE, env=env)
            process.stdin.write(json.dumps(spec).encode())
            process.stdin.close()
            self._await_gateway(inbox, outbox, monitor, process)
        except BaseException:
            for socket in (monitor, inbox, outbox):
                if socket is not None:
                    socket.close(0)
            self.context.term()
            raise
        finally:
            shutil.rmtree(folder, ignore_errors=True)  # both links are up (or failed): the names are not needed
        return inbox, outbox, process

    def _await_gateway(self, inbox, outbox, monitor, process):
        """Wait for the gateway's ``READY`` on ``inbox`` and for its connection to ``outbox``
        (``monitor``, its accept events, which this closes):
        ``connect`` is asynchronous, and a ``READY`` sent before the gateway had reached the
        outbox's address, removed once this returns, left the engine's replies and heartbeats
        with no peer (a test engine in about 1 in 20 starts under load)."""
        poller = zmq.Poller()
        poller.register(inbox, zmq.POLLIN)
        poller.register(monitor, zmq.POLLIN)
        try:
            accepted = ready = False
            deadline = time.monotonic() + GATEWAY_START
            while not (accepted and ready):
                events = dict(poller.poll(POLL_SECONDS * 1000))
                if monitor in events:
                    accepted |= recv_monitor_message(monitor)["event"] == zmq.EVENT_ACCEPTED
                if inbox in events:
                    message = inbox.recv_multipart()
                    if message[0] == FAILED:
                        process.wait(10)
                        raise RiglessError(message[1].decode(), code="gateway_failed")
                    assert message[0] == READY, message
                    ready = True
                if not (accepted and ready) and (process.poll() is not None or time.monotonic() > deadline):
                    process.kill()
                    raise RiglessError("the gateway process did not start", code="gateway_failed")
        finally:
            outbox.disable_monitor()
            monitor.close(0)

    def run(self):
        """Serve until ``shutdown`` or a signal; returns after a clean snapshot."""
        log.info("rigless engine: requests on %s, events on %s, workspace %s%s", self.config.endpoint,
                 self.config.events, self.ctx.workspace.root,
                 f", state in {self.config.state}" if self.config.state else "")
        beat = 0.0
        try:
            while not self.ctx.stopping:
                if self.gateway.poll() is not None:
                    log.error("the gateway process exited (status %s); stopping", self.gateway.returncode)
                    break
                if not self._worker.is_alive() and not self.ctx.stopping:
                    self._restart_worker()
                if time.monotonic() - beat >= HEARTBEAT:
                    beat = time.monotonic()
                    self.outbox.meta({"health": self.health()})
                if not self.inbox.poll(POLL_SECONDS * 1000):
                    continue
                message = self.inbox.recv_multipart(copy=False)
                kind = message[0].bytes
                if kind == REQUEST:
                    self._requests.put((message[1], message[2]))
                elif kind == CANCEL:
                    self._cancel(message[1].bytes.decode())
        finally:
            self.close()

    def _start_worker(self):
        worker = threading.Thread(target=self._serve_requests, name="requests", daemon=True)
        worker.start()
        return worker

    def _restart_worker(self):
        """Start a new request worker after one died, answering the request it died in."""
        self._restarts += 1
        log.error("the request loop died; starting it again (restart %d)", self._restarts)
        if self._envelope is not None:
            self.outbox.reply(self._envelope, error_reply(None, {"code": "internal_error",
                                                                 "message": "the request loop died answering it"}))
        self._current = self._envelope = None
        self._worker = self._start_worker()

    def _serve_requests(self):
        """The request worker: answer forwarded requests in arrival order until ``shutdown``."""
        while not self.ctx.stopping:
            item = self._requests.get()
            if item is None:
                return
            envelope, frame = item
            self._current, self._envelope = time.monotonic(), envelope
            try:
                reply = answer(self.ctx, frame.buffer)
            except BaseException as exc:  # noqa: B036 -- SystemExit, a stray Interrupted: the loop goes on
                log.exception("a request escaped its handler")
                reply = error_reply(None, {"code": "internal_error", "message": f"{type(exc).__name__}: {exc}"})
            try:
                self._send_ping()  # before the reply, so a ping that follows it sees this request's effect
            except Exception:  # a ping that cannot be built must not cost this request its reply
                log.exception("the ping result could not be updated")
            self.outbox.reply(envelope, reply)
            self._current = self._envelope = None

    def health(self):
        """The engine's health: ``requests`` (``idle``, ``busy`` or ``dead``), ``busy_seconds``
        (how long the current request has run), ``queued`` (requests waiting for it),
        ``restarts`` (of the request loop), ``jobs`` (:meth:`engine.server.jobs.Jobs.health`) and
        ``warm_up`` (:attr:`engine.server.warmup.WarmUp.state`)."""
        started = self._current
        alive = self._worker.is_alive()
        return {"requests": "dead" if not alive else "idle" if started is None else "busy",
                "busy_seconds": 0.0 if started is None else time.monotonic() - started,
                "queued": self._requests.qsize(), "restarts": self._restarts, "jobs": self.ctx.jobs.health(),
                "warm_up": self.warm_up.state}

    def _cancel(self, job_id):
        """``job.cancel`` answered by the gateway: stop the job (gone already is fine)."""
        try:
            self.ctx.jobs.cancel(job_id)
        except RiglessError:
            pass

    def _send_ping(self):
        ping = self.commands.dispatch(self.ctx, "ping", Args({}))
        ping.pop("engine", None)  # the gateway adds the latest heartbeat's
        if ping != self._ping:
            self._ping = ping
            self.outbox.meta({"ping": ping})

    def _after_job(self, job):
        if self.plugins.wants("after_job"):
            result = job.result if job.state == "done" else None
            self.plugins.emit("after_job", {"job": job.status(),
                                            "result": None if result is None else frozen_map(result)})

    def stop(self, *_):
        self.ctx.stopping = True

    def close(self):
        self.ctx.stopping = True
        self._requests.put(None)
        self._worker.join(SHUTDOWN_WAIT)
        self.ctx.jobs.shutdown()
        if self._worker.is_alive():  # every acknowledged change is in the journal already
            log.warning("a request was still running at shutdown; stopping without a snapshot")
        else:
            self.ctx.state.close()
        logging.getLogger("engine").removeHandler(self._log_handler)
        self.outbox.stop()
        try:
            self.gateway.wait(5)
        except subprocess.TimeoutExpired:
            self.gateway.kill()
        self.inbox.close()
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
    sys.setswitchinterval(0.001)  # keep the request worker responsive while job threads compute
    try:
        server = Server(config)
    except RiglessError as exc:
        log.error("%s", exc.message)
        return 2
    signal.signal(signal.SIGTERM, server.stop)
    signal.signal(signal.SIGINT, server.stop)
    server.run()
    return 0
