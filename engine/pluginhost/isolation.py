"""Running plugin code so that it can neither crash nor stall the engine.

Every exception becomes a coded ``plugin_error`` (:func:`guard`); work runs on its own thread
and is abandoned, and interrupted, after a time limit or a cancellation (:func:`run_isolated`);
results are checked to be sendable (:func:`checked_result`).
"""

import ctypes
import threading
from contextlib import contextmanager

from engine.errors import Interrupted, PluginError, RiglessError
from engine.wire.codec import pack

#: Seconds a cancelled plugin job gets to stop by itself before it is interrupted.
CANCEL_GRACE = 0.5


@contextmanager
def guard(plugin, what):
    """Turn any non-coded exception inside the block into ``plugin_error`` naming ``plugin``."""
    try:
        yield
    except RiglessError:
        raise
    except Exception as exc:
        raise PluginError(f"plugin '{plugin}': {what} raised {type(exc).__name__}: {exc}",
                          plugin=plugin) from exc


def run_isolated(fn, plugin, what, timeout=None, cancelled=None, on_cancel=None):
    """``fn()`` on its own thread, guarded; abandoned (and interrupted) after ``timeout`` seconds
    or :data:`CANCEL_GRACE` seconds after ``cancelled()`` turns true.

    Raises ``plugin_timeout`` on timeout, ``on_cancel()`` (an exception) on cancellation,
    ``plugin_error`` for a plugin exception; coded errors pass through.
    """
    box = {}

    def target():
        try:
            with guard(plugin, what):
                box["value"] = fn()
        except Interrupted:
            pass
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            box["error"] = exc

    thread = threading.Thread(target=target, name=f"plugin-{plugin}", daemon=True)
    thread.start()
    waited, cancel_seen = 0.0, None
    while thread.is_alive():
        thread.join(0.02)
        waited += 0.02
        if cancelled is not None and cancel_seen is None and cancelled():
            cancel_seen = waited
        if cancel_seen is not None and waited - cancel_seen >= CANCEL_GRACE and thread.is_alive():
            interrupt(thread)
            raise on_cancel()
        if timeout is not None and waited >= timeout and thread.is_alive():
            interrupt(thread)
            raise PluginError(f"plugin '{plugin}': {what} ran longer than {timeout:g} s and was abandoned",
                              code="plugin_timeout", plugin=plugin)
    if "error" in box:
        raise box["error"]
    return box.get("value")


def interrupt(thread):
    """Raise :class:`~engine.errors.Interrupted` inside ``thread`` at its next bytecode (pure-Python
    loops stop; a call into compiled code finishes first)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread.ident), ctypes.py_object(Interrupted))


def checked_result(result, plugin, what):
    """``result`` if it is a map the protocol can send, else ``plugin_error``."""
    if not isinstance(result, dict) or not all(isinstance(k, str) for k in result):
        raise PluginError(f"plugin '{plugin}': {what} must return a map with string keys, "
                          f"got {type(result).__name__}", plugin=plugin)
    try:
        pack(result)
    except (TypeError, ValueError, OverflowError) as exc:
        raise PluginError(f"plugin '{plugin}': {what} returned something the protocol cannot send: {exc}",
                          plugin=plugin) from exc
    return result
