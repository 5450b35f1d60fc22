"""Checked values: the one place where user input becomes arrays and numbers, or coded errors.

Every function takes ``what`` (the name the message uses) and the error class and code to
raise, so each caller keeps its own code (``selection_bad_point``, ``pose_bad_transform``, ...)
while the checking itself is written once. None of them accepts booleans as numbers, NaN
or infinity.

Examples
--------
>>> vector([1, 2, 3], "center")
array([1., 2., 3.])
>>> scalar(2, "radius", positive=True)
2.0
>>> options({"steps": 4}, lambda deformer, steps=1: None, exclude={"deformer"}, what="walk")
{'steps': 4}
"""

import inspect
import math
import reprlib

import numpy as np

from engine.errors import ArgumentError, DeformError

#: Largest coordinate magnitude of a mesh or a deformed mesh: far beyond any scene, far within
#: what a deformation's products and a reply's float32 hold.
MAX_COORDINATE = 1e12
#: Most frames per second a clip is made or resampled at (the protocol's limit too): a typo of
#: 1e9 would otherwise ask for gigabytes of frames.
MAX_FPS = 1000.0


def array(value, what, shape=None, error=ArgumentError, code=None):
    """``value`` as a finite float64 array, shape-checked (``shape`` uses ``None`` for any length)."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise error(f"{what} must be numbers, got {show(value)}", code=code) from exc
    shaped(a, what, shape, error, code)
    if not np.isfinite(a).all():
        raise error(f"{what} has NaN or infinite values", code=code)
    return a


def shaped(a, what, shape, error=ArgumentError, code=None):
    """Raise unless array ``a`` has ``shape`` (a tuple, ``None`` for any length); returns ``a``."""
    if shape is not None and (a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape))):
        want = "(" + ",".join("n" if s is None else str(s) for s in shape) + ")"
        raise error(f"{what} must have shape {want}, got {a.shape}", code=code)
    return a


def vector(value, what, error=ArgumentError, code=None, size=3):
    """``value`` as a finite ``(size,) float64`` vector."""
    if isinstance(value, (str, bytes, dict)):
        raise error(f"{what} must be {size} numbers, got {show(value)}", code=code)
    return array(value, what, (size,), error, code)


def unit_vector(value, what, error=ArgumentError, code=None):
    """``value`` as a finite, non-zero 3-vector scaled to length 1."""
    v = vector(value, what, error, code)
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise error(f"{what} must be a non-zero 3-vector", code=code)
    return v / norm


def scalar(value, what, error=ArgumentError, code=None, positive=False, minimum=None,
           maximum=None, integer=False):
    """``value`` as a finite float (``int`` with ``integer``) within the given bounds."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        try:
            if isinstance(value, (bool, str, bytes)) or value is None:
                raise TypeError
            value = float(value)
        except (TypeError, ValueError):
            raise error(f"{what} must be a number, got {show(value)}", code=code) from None
    if not math.isfinite(value):
        raise error(f"{what} must be finite, got {value}", code=code)
    if integer and value != int(value):
        raise error(f"{what} must be an integer, got {value}", code=code)
    if positive and value <= 0:
        raise error(f"{what} must be positive, got {value}", code=code)
    if minimum is not None and value < minimum:
        raise error(f"{what} must be at least {minimum}, got {value}", code=code)
    if maximum is not None and value > maximum:
        raise error(f"{what} must be at most {maximum}, got {value}", code=code)
    return int(value) if integer else float(value)


def number_map(values, what, error=ArgumentError, code=None, known=None, minimum=None):
    """``values`` as ``{name: finite float}``; names must be in ``known`` when it is given."""
    if not isinstance(values, dict):
        raise error(f"{what} must be a map of names to numbers, got {show(values)}", code=code)
    out = {}
    for name, value in values.items():
        if not isinstance(name, str) or (known is not None and name not in known):
            raise error(f"{what}: unknown name {name!r}" + (f"; names are {sorted(known)}" if known else ""),
                        code=code)
        out[name] = scalar(value, f"{what}['{name}']", error, code, minimum=minimum)
    return out


def finite_positions(P, what, error=DeformError, code="deform_non_finite"):
    """``P`` (deformed positions, any shape) if every coordinate is finite and within
    :data:`MAX_COORDINATE`; else a coded error (a transform so large that the solve overflows,
    or that a reply's float32 would)."""
    if not (np.abs(P) <= MAX_COORDINATE).all():  # NaN fails too
        raise error(f"{what} has coordinates that are NaN, infinite or beyond ±{MAX_COORDINATE:.0e}: "
                    "a transform moves too far", code=code)
    return P


def nesting(value, what, limit, error=ArgumentError, code=None):
    """``value`` if its lists and maps nest at most ``limit`` levels deep (``value`` itself is 1)."""
    stack = [(value, 1)] if isinstance(value, (dict, list)) else []
    while stack:
        item, depth = stack.pop()
        if depth > limit:
            raise error(f"{what} nests lists and maps more than {limit} levels deep", code=code)
        children = item.values() if isinstance(item, dict) else item
        stack.extend((child, depth + 1) for child in children if isinstance(child, (dict, list)))
    return value


def options(given, fn, exclude=(), what=None, error=ArgumentError, code=None):
    """The keyword arguments in ``given`` that ``fn`` accepts, refusing any it does not.

    Parameters
    ----------
    given : dict
    fn : callable
        Its keyword parameters, less ``exclude``, are what may be given.
    exclude : iterable of str
        Parameters the caller supplies itself (a deformer, callbacks).
    what : str, optional
        How messages name ``fn``; default its ``__name__``.
    """
    accepted = set(inspect.signature(fn).parameters) - set(exclude)
    unknown = sorted(map(str, set(given) - accepted))
    if unknown:
        raise error(f"{what or fn.__name__} does not take {unknown}; it takes {sorted(accepted)}", code=code)
    return dict(given)


def bind(fn, what, args=(), kwargs=None, error=ArgumentError, code=None):
    """Raise a coded error unless ``fn(*args, **kwargs)`` would bind to ``fn``'s signature.

    ``kwargs`` is a map (a request's, so its keys may be anything): a key that is not a string
    is refused like an unknown argument.
    """
    kwargs = kwargs or {}
    odd = [key for key in kwargs if not isinstance(key, str)]
    if odd:
        raise error(f"{what}: argument names must be strings, got {show(odd)}", code=code)
    try:
        inspect.signature(fn).bind(*args, **kwargs)
    except TypeError as exc:
        raise error(f"{what}: {exc}", code=code) from None


def show(value):
    """A short ``repr`` of ``value`` for messages: at most 40 characters, in time independent of its size."""
    text = _SHORT.repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxstring, _SHORT.maxother = 2, 40, 40
