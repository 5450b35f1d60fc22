"""One request frame in, one reply frame out: decode, check, dispatch, encode; never raises.

This is the whole life of a request inside the engine, whichever thread runs it (the
engine's ordered request worker, or a test calling :func:`answer` directly): any failure
becomes a coded error reply, and a failure that is not a :class:`~engine.errors.RiglessError`
is an engine bug, answered as ``internal_error`` and logged. A result that cannot be encoded
(a number msgpack cannot hold, an object the codec does not know) is answered as
``reply_not_encodable``, so no result can stop the loop that sends it.
"""

import logging

from engine.errors import RiglessError
from engine.pluginhost.registry import DEFORMING
from engine.pluginhost.views import frozen
from engine.server.protocol import Args, decode_request, encode_error, encode_reply

log = logging.getLogger(__name__)

#: What the codec raises for a value it cannot pack.
UNENCODABLE = (TypeError, ValueError, OverflowError)


def answer(ctx, frame):
    """The reply frame for request ``frame`` against the engine context ``ctx``."""
    request_id = cmd = None
    try:
        request_id, cmd, args = decode_request(frame)
        if len(frame) > ctx.limits.max_message:
            raise RiglessError(f"request of {len(frame)} bytes is larger than the limit of "
                               f"{ctx.limits.max_message} (see --max-message)", code="message_too_large")
        result = ctx.commands.dispatch(ctx, cmd, Args(args))
        if cmd in ctx.commands.mutating:
            ctx.publish("state", {"cmd": cmd, "mesh": args.get("mesh")})
        if cmd in DEFORMING and ctx.plugins.wants("after_deform"):
            ctx.plugins.emit("after_deform", {"cmd": cmd, "mesh": args.get("mesh"),
                                              "vertices": frozen(result["vertices"])})
        precision = args.get("precision")
    except RiglessError as exc:
        return error_reply(getattr(exc, "request_id", request_id), exc.to_dict())
    except Exception as exc:  # a bug in one command must not stop the engine
        log.exception("internal error")
        return error_reply(request_id, {"code": "internal_error", "message": f"{type(exc).__name__}: {exc}"})
    try:
        return encode_reply(request_id, result, precision)
    except UNENCODABLE as exc:
        log.error("the result of %s cannot be encoded: %s", cmd, exc)
        return error_reply(request_id, {"code": "reply_not_encodable",
                                        "message": f"the result of '{cmd}' cannot be sent ({exc})"})


def error_reply(request_id, error):
    """The error reply frame for ``error``; details that cannot be encoded are left out."""
    try:
        return encode_error(request_id, error)
    except UNENCODABLE:
        return encode_error(request_id, {"code": error["code"], "message": str(error["message"])})
