"""Shipped ground plugin: a "keep feet above ground" drag-search term and a sole selection tool."""

import numpy as np

from engine.errors import ArgumentError

NAME = "ground"
VERSION = "1.0"


def feet_above_ground(height=0.0, up=(0.0, 1.0, 0.0), weight=1.0, constraints=None, scale=1.0):
    """A term penalising constrained points below the ground plane ``p . up = height``.

    Parameters
    ----------
    height : float
        Ground height along ``up``, mesh units (in the search's handle space).
    up : (3,) array_like
    weight : float
        Multiplies ``sum_c max(0, height - p_c . up)^2 / scale^2``.
    constraints : list of int, optional
        Which constraints are feet; default all.
    scale : float
        Length that makes the penetration depth dimensionless (e.g. the bbox diagonal).

    Returns
    -------
    callable(points (m,c,3), weights (m,P)) -> (m,)
    """
    up = np.asarray(up, dtype=np.float64)
    if up.shape != (3,) or not np.isfinite(up).all() or np.linalg.norm(up) < 1e-12:
        raise ArgumentError("feet_above_ground: up must be a non-zero 3-vector", code="bad_energy")
    if not (np.isfinite(weight) and weight >= 0 and np.isfinite(height) and scale > 0):
        raise ArgumentError("feet_above_ground: weight >= 0, finite height and scale > 0 needed",
                            code="bad_energy")
    up = up / np.linalg.norm(up)
    feet = slice(None) if constraints is None else np.asarray(constraints, dtype=np.int64)

    def term(points, weights):
        depth = np.maximum(height - points[:, feet] @ up, 0.0)
        return weight * (depth ** 2).sum(axis=1) / scale ** 2

    return term


def below(mesh, margin=None, up=(0.0, 1.0, 0.0)):
    """Vertex ids ``(k,)`` within ``margin`` (default 2% of the height) of the mesh's lowest point
    along ``up``, at rest: the soles, as a start for foot handles."""
    up = np.asarray(up, dtype=np.float64)
    if up.shape != (3,) or np.linalg.norm(up) < 1e-12:
        raise ArgumentError("below: up must be a non-zero 3-vector")
    h = mesh.vertices @ (up / np.linalg.norm(up))
    margin = 0.02 * float(np.ptp(h)) if margin is None else float(margin)
    if not (np.isfinite(margin) and margin >= 0):
        raise ArgumentError("below: margin must be a non-negative number")
    return np.flatnonzero(h <= h.min() + margin)


def register(api):
    api.energy_term("feet_above_ground")(feet_above_ground)
    api.selection("below")(below)
