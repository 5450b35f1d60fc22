"""Handle transforms from empties, and world-space walk axes, in the mesh object's space (numpy only, no bpy).

An empty bound to a handle records its rest matrix in the mesh object's space; the handle's
transform is where the empty is now relative to that rest, also in the mesh object's space, so
moving the mesh object together with its empties changes nothing. The engine works in the mesh's
own (object) space too, so world-space settings such as the walk's up axis are mapped into it.
A walk's held poses are typed as ``pose=weight`` pairs (:func:`parse_hold`).
"""

import math

import numpy as np


def rest_local(mesh_world, empty_world):
    """``(4,4)``: the empty's matrix in the mesh object's space (store it at bind time)."""
    return np.linalg.inv(np.asarray(mesh_world, float)) @ np.asarray(empty_world, float)


def handle_transform(mesh_world, empty_world, rest):
    """``(4,4)`` map of rest positions (object space) to posed ones for a handle.

    Parameters
    ----------
    mesh_world, empty_world : (4,4) array_like
        Current world matrices of the mesh object and of the handle's empty.
    rest : (4,4) array_like
        The empty's rest matrix in the mesh object's space (:func:`rest_local`).
    """
    return rest_local(mesh_world, empty_world) @ np.linalg.inv(np.asarray(rest, float))


def pose_step(M, center):
    """``pose.step`` arguments ``(rotate | None, translate | None)`` for a rigid ``M (4,4)``.

    ``M x = R (x - c) + c + t``: a rotation about ``center (3,)`` (axis, degrees) then ``t``.
    Scale or shear in ``M`` is dropped (poses are rigid).
    """
    M = np.asarray(M, float)
    U, _, Vt = np.linalg.svd(M[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        R = U @ np.diag([1.0, 1.0, -1.0]) @ Vt
    c = np.asarray(center, float)
    t = M[:3, :3] @ c + M[:3, 3] - c
    angle = math.degrees(math.acos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    rotate = None
    if angle > 1e-6:
        axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        if np.linalg.norm(axis) < 1e-9:  # 180 degrees: the axis is R's eigenvector for 1
            w, v = np.linalg.eigh(R + R.T)
            axis = v[:, np.argmax(w)]
        rotate = {"axis": (axis / np.linalg.norm(axis)).tolist(), "angle": angle, "center": c.tolist()}
    translate = t.tolist() if np.linalg.norm(t) > 1e-9 else None
    return rotate, translate


def object_walk_axes(mesh_world, up, direction, step_length):
    """World-space walk settings in the mesh object's space: ``{"up", "direction", "step_length"}``.

    Parameters
    ----------
    mesh_world : (4,4) array_like
        The mesh object's world matrix.
    up, direction : (3,) array_like
        World-space up axis and walking direction (any length, not parallel).
    step_length : float
        World units; object units differ when the object is scaled.
    """
    L = np.asarray(mesh_world, float)[:3, :3]
    out = {}
    for name, world in (("up", up), ("direction", direction)):
        world = np.asarray(world, float)
        if not np.linalg.norm(world) > 0:
            raise ValueError(f"the walk's {name} axis must not be zero")
        local = np.linalg.solve(L, world / np.linalg.norm(world))
        out[name] = (local / np.linalg.norm(local)).tolist()
    out["step_length"] = object_length(mesh_world, direction, step_length)   # world length -> object length
    return out


def object_length(mesh_world, axis, length):
    """``length`` (world units) along world ``axis (3,)`` in the mesh object's units (it may be scaled)."""
    L = np.asarray(mesh_world, float)[:3, :3]
    axis = np.asarray(axis, float)
    return float(length) * float(np.linalg.norm(np.linalg.solve(L, axis / np.linalg.norm(axis))))


def to_world(W, P):
    """``(k,3)`` points ``P`` of an object of world matrix ``W (4,4)`` in world space."""
    return np.asarray(P, float).reshape(-1, 3) @ W[:3, :3].T + W[:3, 3]


def to_object(mesh_world, points):
    """``(k,3)`` world points in the mesh object's space."""
    return to_world(np.linalg.inv(np.asarray(mesh_world, float)), points)


def parse_hold(text):
    """``{pose: weight}`` from ``"lean=0.5, lift"`` (a pose without ``=`` is held at 1).

    Raises
    ------
    ValueError
        A weight that is not a number.
    """
    hold = {}
    for entry in (e.strip() for e in text.split(",")):
        if not entry:
            continue
        name, _, value = entry.partition("=")
        try:
            hold[name.strip()] = float(value) if value.strip() else 1.0
        except ValueError:
            raise ValueError(f"hold '{entry}': the weight must be a number, as in 'lean=0.5'") from None
    return hold
