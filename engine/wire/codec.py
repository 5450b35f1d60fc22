"""The wire codec shared by engine and clients: msgpack maps with arrays as ``{dtype, shape, data}``.

Only numpy and msgpack are imported here, so clients stay light; ``engine.server.protocol`` uses this
module too, so there is exactly one codec (see ``docs/protocol.md``).
"""

import math
from dataclasses import dataclass

import msgpack
import numpy as np

from engine.errors import CodecError

#: Array dtypes on the wire, little-endian.
DTYPES = ("<f4", "<f8", "<i4", "<i8", "<u4")
#: Largest array accepted on input, in elements (guards against huge declared shapes).
MAX_ELEMENTS = 1 << 28


@dataclass(frozen=True)
class Structure:
    """How much structure one request frame may hold, so any frame decodes in bounded time.

    Decoding costs about a microsecond per map key and per list or map built, against a
    nanosecond per byte of binary data (measured: 1M string keys 1.1 s, 5M empty lists 3 s,
    256 MiB of array data 0.3 s), so the bounds are on counts, not bytes; arrays belong in
    array maps (one binary item), which these bounds never limit.

    Attributes
    ----------
    map_keys : int
        Keys of one map.
    array_items : int
        Items of one list.
    containers : int
        Lists and maps in the whole frame.
    items : int
        List items and map values in the whole frame.
    id_bytes : int
        Packed size of the request ``id``.
    """

    map_keys: int = 1 << 16
    array_items: int = 1 << 19
    containers: int = 1 << 16
    items: int = 1 << 19
    id_bytes: int = 1024


#: The limits every request frame is decoded under (``docs/protocol.md``, Limits).
STRUCTURE = Structure()


def pack(obj, float_dtype="<f4"):
    """One msgpack frame for ``obj``; numpy arrays become array maps.

    Parameters
    ----------
    obj : any msgpack-able value, possibly holding numpy arrays and scalars
    float_dtype : {"<f4", "<f8"}
        Wire dtype of float arrays; integer arrays go as ``<i4`` (``<i8`` if they do not fit).
    """
    def default(value):
        if isinstance(value, np.ndarray):
            return encode_array(value, float_dtype)
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, tuple):
            return list(value)
        raise TypeError(f"cannot send a {type(value).__name__} over the protocol")

    return msgpack.packb(obj, default=default, use_bin_type=True)


def unpack(frame):
    """Decode one msgpack frame; arrays stay as maps (see :func:`decode_array`)."""
    try:
        return msgpack.unpackb(frame, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise CodecError(f"the frame is not valid msgpack ({type(exc).__name__})",
                         code="bad_message") from exc


def unpack_request(frame, limits=STRUCTURE):
    """Decode one request frame within the structure ``limits`` (a :class:`Structure`).

    Raises
    ------
    CodecError
        ``bad_message`` for a frame that is not msgpack, ``message_too_complex`` for one past
        a limit, found before the rest of the frame is built.
    """
    counts = [0, 0]

    def counted(container):
        counts[0] += 1
        counts[1] += len(container)
        if counts[0] > limits.containers or counts[1] > limits.items:
            raise _TooComplex(f"the message holds more than {limits.containers} lists and maps or "
                              f"{limits.items} items in all: send arrays as array maps")
        return container

    try:
        return msgpack.unpackb(frame, raw=False, strict_map_key=False, list_hook=counted, object_hook=counted,
                               max_map_len=limits.map_keys, max_array_len=limits.array_items,
                               max_str_len=len(frame), max_bin_len=len(frame), max_ext_len=len(frame))
    except _TooComplex as exc:
        raise CodecError(str(exc), code="message_too_complex") from None
    except ValueError as exc:
        if "exceeds max_" in str(exc):
            raise CodecError(f"a map has more than {limits.map_keys} keys or a list more than "
                             f"{limits.array_items} items: send arrays as array maps",
                             code="message_too_complex") from None
        raise CodecError(f"the frame is not valid msgpack ({type(exc).__name__})", code="bad_message") from exc
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise CodecError(f"the frame is not valid msgpack ({type(exc).__name__})", code="bad_message") from exc


def packed_size(value):
    """Bytes ``value`` takes packed (``inf`` if it cannot be packed)."""
    try:
        return len(pack(value))
    except (TypeError, ValueError, OverflowError):
        return math.inf


class _TooComplex(Exception):
    """Raised from inside the decoder's hooks to stop it at the first container past a limit."""


def encode_array(array, float_dtype="<f4"):
    """The ``{"dtype", "shape", "data"}`` map of ``array``."""
    a = np.asarray(array)
    if a.dtype.kind == "f":
        a = a.astype(float_dtype, copy=False)
    elif a.dtype.kind in "iub":
        fits = a.size == 0 or (a.min() >= -(1 << 31) and a.max() < (1 << 31))
        a = a.astype("<i4" if fits else "<i8", copy=False)
    else:
        raise TypeError(f"cannot send an array of dtype {a.dtype}")
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": np.ascontiguousarray(a).tobytes()}


def is_array_map(value):
    return isinstance(value, dict) and "dtype" in value and "data" in value


def decode_array(value):
    """An ndarray from an array map or nested lists of numbers.

    Raises
    ------
    CodecError
        ``bad_array`` for unknown dtypes, bad shapes, data of the wrong length, ragged or
        non-numeric lists, or more than :data:`MAX_ELEMENTS` elements.
    """
    if is_array_map(value):
        return _from_map(value)
    if isinstance(value, (list, tuple, int, float, np.ndarray)) and not isinstance(value, bool):
        return _from_lists(value)
    raise CodecError(f"expected an array (map or nested list), got {type(value).__name__}")


def _from_map(value):
    dtype, shape, data = value.get("dtype"), value.get("shape"), value.get("data")
    if dtype not in DTYPES:
        raise CodecError(f"array dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
    if shape is None:
        shape = [len(data) // np.dtype(dtype).itemsize] if isinstance(data, bytes) else None
    if (not isinstance(shape, list) or len(shape) > 8
            or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)):
        raise CodecError(f"array shape must be a list of non-negative integers, got {shape!r}")
    if not isinstance(data, bytes):
        raise CodecError("array data must be binary")
    count = math.prod(shape)
    if math.prod(d for d in shape if d) > MAX_ELEMENTS:  # an empty array's other sides count too
        raise CodecError(f"array of shape {shape} is larger than the limit of {MAX_ELEMENTS} elements")
    itemsize = np.dtype(dtype).itemsize
    if len(data) != count * itemsize:
        raise CodecError(f"array of shape {shape} and dtype {dtype} needs {count * itemsize} bytes, "
                         f"got {len(data)} (truncated?)")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _from_lists(value):
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise CodecError(f"array lists are ragged or not numbers: {exc}") from exc
    if a.dtype.kind not in "iuf" and not (a.dtype.kind == "O" and a.size == 0) and a.size:
        raise CodecError(f"array lists must hold only numbers, got {a.dtype}")
    if a.size > MAX_ELEMENTS:
        raise CodecError(f"array larger than the limit of {MAX_ELEMENTS} elements")
    return a if a.size else a.astype(np.float64)


def decode_arrays(value):
    """``value`` with every array map inside it (at any depth) replaced by an ndarray."""
    if is_array_map(value):
        return _from_map(value)
    if isinstance(value, dict):
        return {k: decode_arrays(v) for k, v in value.items()}
    if isinstance(value, list):
        return [decode_arrays(v) for v in value]
    return value
