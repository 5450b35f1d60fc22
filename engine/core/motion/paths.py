"""Curves with timing: polylines and Catmull-Rom splines, arc-length parameterised, eased."""

import numpy as np

from engine.core import checks
from engine.errors import ArgumentError

KINDS = ("polyline", "catmull-rom")
EASES = ("none", "in", "out", "in-out")


class Path:
    """A curve through control points, sampled by time fraction.

    Parameters
    ----------
    points : (k,3) array_like
        Control points, k >= 2, in mesh units.
    kind : {"polyline", "catmull-rom"}
        Straight segments, or a uniform Catmull-Rom spline through every point.
    ease : {"none", "in", "out", "in-out"}
        Timing: ``in-out`` starts and stops gently (smoothstep); ``none`` is constant speed.
    samples : int
        Density of the arc-length table per segment.

    Examples
    --------
    >>> Path([[0, 0, 0], [1, 0, 0]]).at([0.0, 0.5, 1.0])[:, 0].tolist()
    [0.0, 0.5, 1.0]
    """

    def __init__(self, points, kind="polyline", ease="none", samples=64):
        P = checks.array(points, "path points", (None, 3), ArgumentError, "path_bad_points")
        if len(P) < 2:
            raise ArgumentError("a path needs at least two finite 3D points", code="path_bad_points")
        if kind not in KINDS:
            raise ArgumentError(f"path kind must be one of {KINDS}", code="path_bad_kind")
        if ease not in EASES:
            raise ArgumentError(f"path ease must be one of {EASES}", code="path_bad_ease")
        self.points, self.kind, self.ease = P, kind, ease
        dense = _catmull_rom(P, samples) if kind == "catmull-rom" else P
        seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        self._dense = dense
        self._arc = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self._arc[-1])

    def at(self, u):
        """Positions ``(m,3)`` at time fractions ``u`` ``(m,)`` in [0, 1] (clipped), after easing."""
        s = _eased(np.clip(np.atleast_1d(np.asarray(u, dtype=np.float64)), 0.0, 1.0), self.ease)
        if self.length == 0.0:
            return np.repeat(self._dense[:1], len(s), axis=0)
        return np.stack([np.interp(s * self.length, self._arc, self._dense[:, k]) for k in range(3)], axis=1)

    def tangent(self, u, du=1e-4):
        """Unit tangents ``(m,3)`` at time fractions ``u`` (finite differences along the curve)."""
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        d = self.at(np.minimum(u + du, 1.0)) - self.at(np.maximum(u - du, 0.0))
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)

    def to_dict(self):
        return {"points": self.points.tolist(), "kind": self.kind, "ease": self.ease}

    @classmethod
    def of(cls, spec):
        """A :class:`Path` from a Path, ``(k,3)`` points, or ``{"points", "kind"?, "ease"?}`` (scene files).

        >>> Path.of({"points": [[0, 0, 0], [0, 0, 2]], "kind": "catmull-rom"}).length
        2.0
        """
        if isinstance(spec, cls):
            return spec
        if isinstance(spec, dict):
            unknown = sorted(map(str, set(spec) - {"points", "kind", "ease"}))
            if unknown or "points" not in spec:
                raise ArgumentError(f"a path map has 'points' and optionally 'kind' and 'ease', got "
                                    f"{sorted(map(str, spec))}",
                                    code="path_bad_points")
            return cls(spec["points"], spec.get("kind", "polyline"), spec.get("ease", "none"))
        return cls(spec)

    @classmethod
    def from_dict(cls, data):
        return cls(data["points"], data.get("kind", "polyline"), data.get("ease", "none"))


def _eased(u, ease):
    if ease == "in":
        return u * u
    if ease == "out":
        return 1.0 - (1.0 - u) ** 2
    if ease == "in-out":
        return u * u * (3.0 - 2.0 * u)
    return u


def _catmull_rom(P, samples):
    """Dense points ``(samples*(k-1)+1, 3)`` of the uniform Catmull-Rom spline through ``P``."""
    ext = np.vstack([2 * P[0] - P[1], P, 2 * P[-1] - P[-2]])
    s = np.linspace(0.0, 1.0, samples, endpoint=False)[:, None]
    pieces = []
    for i in range(len(P) - 1):
        p0, p1, p2, p3 = ext[i:i + 4]
        pieces.append(0.5 * (2 * p1 + (p2 - p0) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s ** 2
                             + (3 * p1 - p0 - 3 * p2 + p3) * s ** 3))
    return np.vstack(pieces + [P[-1:]])
