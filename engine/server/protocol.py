"""The request/reply envelope of ``docs/protocol.md`` and typed access to request arguments.

The array codec itself lives in :mod:`engine.wire.codec` so clients and engine share one
implementation; this module turns decoding failures into :class:`engine.errors.ArgumentError`
codes and gives command handlers checked arguments: :meth:`Args.read` reads a request through
its command's declaration (:mod:`engine.wire.commands`), after which a handler takes
``args["fps"]`` converted and in range; the typed accessors (``args.array("vertices", (None, 3))``)
check what nests inside the declared maps and lists.
"""

import numpy as np

from engine.wire.codec import STRUCTURE, CodecError, decode_array, pack, packed_size, unpack_request
from engine.core import checks
from engine.errors import ArgumentError

_MISSING = object()
#: Deepest nesting of lists and maps a request's ``args`` may have (``args`` itself is level 1).
MAX_DEPTH = 32


def decode_request(frame):
    """``(id, cmd, args)`` from one request frame.

    Raises
    ------
    ArgumentError
        ``bad_message`` when the frame is not a msgpack map with a string ``cmd`` and a map
        (or absent) ``args``, or its id packs to more than ``Structure.id_bytes``;
        ``message_too_complex`` past the structure limits of
        :func:`engine.wire.codec.unpack_request`; ``bad_argument`` when ``args`` nest deeper
        than :data:`MAX_DEPTH`. The exception's ``request_id`` holds the id if one was readable.
    """
    try:
        message = unpack_request(frame)
    except CodecError as exc:
        raise ArgumentError(str(exc), code=exc.code) from exc
    if not isinstance(message, dict):
        raise ArgumentError(f"a request must be a msgpack map, got {type(message).__name__}",
                            code="bad_message")
    request_id = checks.nesting(message.get("id"), "the request id", MAX_DEPTH, code="bad_message")
    if packed_size(request_id) > STRUCTURE.id_bytes:
        raise ArgumentError(f"the request id must pack to at most {STRUCTURE.id_bytes} bytes", code="bad_message")
    cmd, args = message.get("cmd"), message.get("args", {})
    if args is None:
        args = {}
    if not isinstance(cmd, str) or not isinstance(args, dict):
        error = ArgumentError("a request needs a string 'cmd' and a map 'args'", code="bad_message")
        error.request_id = request_id
        raise error
    try:
        checks.nesting(args, "args", MAX_DEPTH)
    except ArgumentError as error:
        error.request_id = request_id
        raise
    return request_id, cmd, args


def encode_reply(request_id, result, precision="f4"):
    """The ``ok`` reply frame; float arrays in ``result`` go as ``<f4`` unless ``precision="f8"``."""
    return pack({"id": request_id, "ok": True, "result": result},
                float_dtype="<f8" if precision == "f8" else "<f4")


def encode_error(request_id, error):
    """The error reply frame for ``error``, a ``{"code", "message", "details"?}`` map."""
    return pack({"id": request_id, "ok": False, "error": error})


class Args:
    """Checked, typed access to a request's ``args`` map; every failure is a coded error.

    Examples
    --------
    >>> Args({"mesh": "arm", "radius": 2}).number("radius", positive=True)
    2.0
    >>> from engine.wire.commands import COMMANDS
    >>> args = Args.read(COMMANDS["mesh.get"], {"mesh": "arm"})
    >>> args["mesh"], args["deformed"]
    ('arm', True)
    """

    def __init__(self, values, declared=None):
        self.values = values
        self.declared = declared

    @classmethod
    def read(cls, command, values):
        """``values`` read through ``command`` (an :class:`engine.wire.declare.Command`): every
        declared argument checked and converted (arrays decoded, numbers in range, choices
        met), defaults filled in; undeclared keys are kept as they came."""
        raw = cls(values)
        read = dict(values)
        for arg in command.args:
            if values.get(arg.name) is None:
                if arg.required:
                    raise ArgumentError(f"missing argument '{arg.name}'", code="missing_argument")
                if arg.default is not None:
                    read[arg.name] = arg.default
                continue
            try:
                read[arg.name] = _READERS[arg.type](raw, arg)
            except ArgumentError as error:
                if error.code == "bad_argument":  # a wrong type or value: the argument's own code
                    error.code = arg.code
                raise
        return cls(read, command)

    def __getitem__(self, key):
        """The declared argument ``key`` as read (``None`` if left out with no default)."""
        if self.declared is None or all(a.name != key for a in self.declared.args):
            raise KeyError(f"'{key}' is not a declared argument of this command")
        return self.values.get(key)

    def __contains__(self, key):
        return self.values.get(key) is not None

    def raw(self, key, default=_MISSING):
        value = self.values.get(key)
        if value is None:
            if default is _MISSING:
                raise ArgumentError(f"missing argument '{key}'", code="missing_argument")
            return default
        return value

    def _given(self, key, default):
        """``(value, True)`` if the argument is present, ``(default, False)`` if not."""
        if self.values.get(key) is None:
            return self.raw(key, default), False
        return self.values[key], True

    def _typed(self, key, default, types, what, ok=lambda value: True):
        value, given = self._given(key, default)
        if given and (not isinstance(value, types) or not ok(value)):
            raise ArgumentError(f"'{key}' must be {what}, got {checks.show(value)}")
        return value

    def str(self, key, default=_MISSING):
        return self._typed(key, default, str, "a non-empty string", ok=bool)

    def bool(self, key, default=_MISSING):
        return self._typed(key, default, bool, "true or false")

    def map(self, key, default=_MISSING):
        return self._typed(key, default, dict, "a map")

    def list(self, key, default=_MISSING):
        return self._typed(key, default, list, "a list")

    def number(self, key, default=_MISSING, positive=False, integer=False, minimum=None, maximum=None):
        """A finite number (``int`` with ``integer``) within the bounds; see :func:`engine.core.checks.scalar`."""
        value, given = self._given(key, default)
        if not given:
            return value
        return checks.scalar(value, f"'{key}'", positive=positive, minimum=minimum, maximum=maximum,
                             integer=integer)

    def names(self, key, default=_MISSING):
        """A list of non-empty strings."""
        value = self.list(key, default)
        if value is default:
            return value
        if not all(isinstance(v, str) and v for v in value):
            raise ArgumentError(f"'{key}' must be a list of names (strings)")
        return value

    def array(self, key, shape=None, default=_MISSING, integer=False):
        """A finite float64 (or int64 with ``integer``) array, shape-checked.

        ``shape`` is a tuple with ``None`` for any length, e.g. ``(None, 3)``.
        """
        value, given = self._given(key, default)
        if not given:
            return value
        return as_array(value, key, shape, integer)

    def array_map(self, key, default=_MISSING):
        """A map of name -> ndarray (values decoded but not otherwise checked)."""
        value, given = self._given(key, default)
        if not given:
            return value
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise ArgumentError(f"'{key}' must be a map from names to arrays, got {checks.show(value)}")
        try:
            return {k: decode_array(v) for k, v in value.items()}
        except CodecError as exc:
            raise ArgumentError(f"'{key}': {exc}", code=exc.code) from exc

    def sub(self, key, default=_MISSING):
        """The nested map ``key`` as :class:`Args`."""
        value = self.map(key, default)
        return Args(value) if isinstance(value, dict) else value


def _checked_choice(raw, arg):
    value = raw.str(arg.name)
    if arg.choices and value not in arg.choices:
        raise ArgumentError(f"'{arg.name}' must be one of {', '.join(arg.choices)}, got {checks.show(value)}",
                            code=arg.code)
    return value


def _checked_number(raw, arg):
    return raw.number(arg.name, positive=arg.positive, integer=arg.type == "int", minimum=arg.minimum,
                      maximum=arg.maximum)


def _checked_array(raw, arg):
    """A declared array; its own ``code`` for a bad shape or for lists that are no array (an
    array map the codec refuses keeps the codec's code)."""
    value = raw.values[arg.name]
    try:
        ids = arg.type == "ids"
        return as_array(value, arg.name, arg.shape or ((None,) if ids else None), integer=ids)
    except ArgumentError as error:
        if not isinstance(value, dict) and arg.code != "bad_argument":
            error.code = arg.code
        raise


#: How :meth:`Args.read` checks each declared type (``engine.wire.declare.TYPES``).
_READERS = {
    "str": _checked_choice, "bool": lambda raw, arg: raw.bool(arg.name), "int": _checked_number,
    "number": _checked_number, "names": lambda raw, arg: raw.names(arg.name), "map": lambda raw, arg: raw.map(arg.name),
    "list": lambda raw, arg: raw.list(arg.name), "array": _checked_array, "ids": _checked_array,
    "arrays": lambda raw, arg: raw.array_map(arg.name), "any": lambda raw, arg: raw.values[arg.name],
}


def as_array(value, what, shape=None, integer=False):
    """``value`` (array map or lists) as a checked, writable ndarray; see :meth:`Args.array`."""
    try:
        a = decode_array(value)
    except CodecError as exc:
        raise ArgumentError(f"'{what}': {exc}", code=exc.code) from exc
    checks.shaped(a, f"'{what}'", shape)
    if integer:
        if a.dtype.kind == "f":
            if not (np.isfinite(a).all() and (a == np.round(a)).all()):
                raise ArgumentError(f"'{what}' must hold integers")
        return np.array(a, dtype=np.int64)
    a = np.array(a, dtype=np.float64)
    if not np.isfinite(a).all():
        raise ArgumentError(f"'{what}' has NaN or infinite values", code="bad_argument_non_finite")
    return a
