"""How long to wait for the engine, and what to say when it does not answer (no bpy, no zmq).

The engine's gateway answers ``ping`` at once however busy the engine is, with its health
(``engine``: ``requests`` idle/busy, ``busy_seconds``, ...). A call that timed out is followed by
such a ping, so the message tells an engine that is running but slow from one that is not there.
"""

#: Seconds an upload may take per vertex and per face beyond the base timeout (an artist's 1M
#: vertices took 8.4 s: 20 s are allowed), and ``rig.humanoid`` per vertex (5 500 take 0.6 s).
UPLOAD_SECONDS = {"vertex": 1e-5, "face": 5e-6, "rig_vertex": 4e-4}


def upload_timeout(base, vertices, faces):
    """Seconds to wait for ``mesh.upload`` of ``vertices`` and ``faces``: ``base`` plus their share."""
    return base + vertices * UPLOAD_SECONDS["vertex"] + faces * UPLOAD_SECONDS["face"]


def rig_timeout(base, vertices):
    """Seconds to wait for ``rig.humanoid`` on a mesh of ``vertices``: ``base`` plus their share."""
    return base + vertices * UPLOAD_SECONDS["rig_vertex"]


def timeout_message(cmd, endpoint, waited, ping):
    """The message of a call to ``cmd`` that got no reply within ``waited`` seconds.

    Parameters
    ----------
    ping : dict or None
        The engine's answer to the ``ping`` sent after the timeout (``ping``'s result, or
        ``{"error": {...}}``), None when it did not answer either.
    """
    if ping is None:
        also = "" if cmd == "ping" else ", nor to a ping"
        return (f"no engine answers at {endpoint} (no reply to '{cmd}' within {waited:.3g} s{also}); "
                "is the engine running (`rigless serve`), and are the CURVE keys its own?")
    if "error" in ping:
        return (f"the engine at {endpoint} is running but stuck ({ping['error'].get('message', '')}); "
                f"'{cmd}' got no reply within {waited:.3g} s: restart the engine")
    engine = ping.get("engine", {})
    busy = engine.get("busy_seconds")
    doing = f", busy for {busy:.1f} s" if engine.get("requests") == "busy" and busy is not None else ""
    return (f"the engine at {endpoint} is running but slow: '{cmd}' got no reply within {waited:.3g} s "
            f"(it answers ping{doing}); try again, or raise Timeout in the add-on preferences")


def lost_message(endpoint, waited):
    """The message when the engine stopped answering pings for ``waited`` seconds."""
    return (f"the engine at {endpoint} went away (no answer to ping for {waited:.3g} s); "
            "start it again, then Connect and Send the mesh")


def stuck_message(endpoint, detail):
    """The message when the engine's gateway answers ping with ``engine_unresponsive`` (``detail``)."""
    return (f"the engine at {endpoint} is stuck ({detail}); restart it, then Connect and Send the mesh")
