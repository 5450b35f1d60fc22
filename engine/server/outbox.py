"""Everything the engine process sends to its gateway, in the order it was produced.

Replies, events, ``ping`` updates and the final stop go out through one queue and one thread
that owns the socket (ZeroMQ sockets are not thread-safe). One queue matters: a job's
``queued`` event is produced before the reply carrying its id, so the gateway knows every job
a client can name.
"""

import logging
import queue
import threading

import zmq

from engine.server.gateway import EVENT, META, REPLY, STOP
from engine.wire.codec import pack

log = logging.getLogger(__name__)

#: Milliseconds a send may wait for the gateway before the gateway is taken to be gone.
SEND_TIMEOUT_MS = 2000


class Outbox:
    """Thread-safe sender to the gateway over ``socket`` (a connected ``PUSH``)."""

    def __init__(self, socket):
        self._socket = socket
        self._queue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._send_all, name="outbox", daemon=True)
        self._thread.start()

    def publish(self, topic, payload, sticky=False):
        """Broadcast event ``payload`` (a map) on ``topic``; a ``sticky`` one also reaches later subscribers."""
        try:
            frame = pack(payload)
        except (TypeError, ValueError) as exc:
            log.warning("could not publish on %s: %s", topic, exc)
            return
        self._queue.put([EVENT, topic.encode(), frame, b"1" if sticky else b"0"])

    def reply(self, envelope, frame):
        """Send the reply ``frame`` to the connection ``envelope`` (packed routing frames)."""
        self._queue.put([REPLY, envelope, frame])

    def meta(self, values):
        """Tell the gateway ``{"ping": result}`` and/or ``{"forget": [job ids]}``."""
        self._queue.put([META, pack(values)])

    def stop(self, timeout=5.0):
        """Send what is queued, then the stop message; wait up to ``timeout`` seconds."""
        self._queue.put([STOP])
        self._queue.put(None)
        self._thread.join(timeout)

    def _send_all(self):
        self._socket.setsockopt(zmq.SNDTIMEO, SEND_TIMEOUT_MS)
        gone = False
        while (message := self._queue.get()) is not None:
            if gone:
                continue
            try:
                self._socket.send_multipart(message, copy=False)
            except zmq.ZMQError as exc:  # the gateway is gone: drop the rest rather than block
                log.warning("could not send to the gateway (%s); dropping what follows", exc)
                gone = True
        self._socket.close()
