"""The wire: what engine and clients share. The msgpack codec (:mod:`engine.wire.codec`) and
the default endpoints, defined once here.

Importing this package loads numpy and msgpack only (never the engine's library), so thin
clients stay thin.
"""

#: Request socket (engine ROUTER, client DEALER) unless ``$RIGLESS_ENDPOINT`` says otherwise.
DEFAULT_ENDPOINT = "tcp://127.0.0.1:5557"
#: Event socket (engine PUB, client SUB) unless ``$RIGLESS_EVENTS`` says otherwise.
DEFAULT_EVENTS = "tcp://127.0.0.1:5558"
#: Environment variables that override the defaults in clients.
ENDPOINT_ENV, EVENTS_ENV = "RIGLESS_ENDPOINT", "RIGLESS_EVENTS"


def endpoints(environ=None):
    """``(request endpoint, event endpoint)``: the environment's overrides, else the defaults."""
    import os

    environ = os.environ if environ is None else environ
    return environ.get(ENDPOINT_ENV, DEFAULT_ENDPOINT), environ.get(EVENTS_ENV, DEFAULT_EVENTS)
