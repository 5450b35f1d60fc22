"""Compiled inner loops (numba) of pose blending and of the drag search's coordinate pass.

Poses arrive compiled to padded arrays (:class:`engine.core.poses.library.CompiledPoses`), indexed
``[pose, handle, step]``: ``n_steps (P,H)``, ``angles (P,H,S)`` radians, ``axes``,
``centers`` and ``translations (P,H,S,3)``. A rigid map is a ``(3,4)`` array ``[R | x]``
acting as ``p -> R p + x``. Everything is scalar loops over tiny arrays, where numpy's
per-call overhead would dominate: one search pass over 20 poses costs tens of microseconds.
"""

import numpy as np
from numba import njit

_CACHE = True  # compiled code is cached beside the module, so only the first run compiles


@njit(cache=_CACHE)
def _step_map(axis, angle, center, translation, t, out):
    """``out (3,4)``: rotate by ``t * angle`` about ``axis`` through ``center``, then ``t * translation``."""
    theta = t * angle
    c, s = np.cos(theta), np.sin(theta)
    C = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0], out[0, 1], out[0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
    out[1, 0], out[1, 1], out[1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
    out[2, 0], out[2, 1], out[2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
    for i in range(3):
        out[i, 3] = center[i] + t * translation[i]
        for j in range(3):
            out[i, 3] -= out[i, j] * center[j]


@njit(cache=_CACHE)
def _compose(A, B, out):
    """``out = A B`` for rigid maps ``(3,4)``: ``B`` acts first. ``out`` may not alias ``A`` or ``B``."""
    for i in range(3):
        for j in range(4):
            acc = A[i, 3] if j == 3 else 0.0
            for k in range(3):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc


@njit(cache=_CACHE)
def _apply(A, p, out):
    for i in range(3):
        out[i] = A[i, 0] * p[0] + A[i, 1] * p[1] + A[i, 2] * p[2] + A[i, 3]


@njit(cache=_CACHE)
def _identity(out):
    out[:] = 0.0
    out[0, 0] = out[1, 1] = out[2, 2] = 1.0


@njit(cache=_CACHE)
def _copy(A, out):
    """``out[...] = A`` for rigid maps ``(3,4)``, as a loop: numba's array assignment brings a
    shape-mismatch error path whose string formatting takes about 3 s of every set-up's
    warm-up to compile."""
    for i in range(3):
        for j in range(4):
            out[i, j] = A[i, j]


@njit(cache=_CACHE)
def _squared_distance(p, q):
    """``|p - q|^2`` of two points ``(3,)``, as scalars: no temporary array."""
    return (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2


@njit(cache=_CACHE)
def pose_map(n_steps, angles, axes, centers, translations, p, h, t, out):
    """``out (3,4)``: pose ``p``'s steps on handle ``h`` at weight ``t``, ``M_0 M_1 ... M_last``."""
    _identity(out)
    step = np.empty((3, 4))
    tmp = np.empty((3, 4))
    for s in range(n_steps[p, h]):
        _step_map(axes[p, h, s], angles[p, h, s], centers[p, h, s], translations[p, h, s], t, step)
        _compose(out, step, tmp)
        _copy(tmp, out)


@njit(cache=_CACHE)
def blend_maps(n_steps, angles, axes, centers, translations, order, t):
    """Eq. (4) for every handle: ``(H,3,4)`` maps of poses ``order (P,)`` at weights ``t (P,)``."""
    H = n_steps.shape[1]
    out = np.empty((H, 3, 4))
    pose = np.empty((3, 4))
    tmp = np.empty((3, 4))
    for h in range(H):
        _identity(out[h])
        for k in range(len(order)):
            if t[k] != 0.0 and n_steps[order[k], h] > 0:
                pose_map(n_steps, angles, axes, centers, translations, order[k], h, t[k], pose)
                _compose(out[h], pose, tmp)
                _copy(tmp, out[h])
    return out


@njit(cache=_CACHE)
def alone_costs(n_steps, angles, axes, centers, translations, hidx, points, targets):
    """``(P,)`` squared constraint error of each pose alone at weight 1 (greedy ordering)."""
    P = n_steps.shape[0]
    cost = np.zeros(P)
    M = np.empty((3, 4))
    q = np.empty(3)
    for p in range(P):
        for c in range(len(hidx)):
            pose_map(n_steps, angles, axes, centers, translations, p, hidx[c], 1.0, M)
            _apply(M, points[c], q)
            cost[p] += _squared_distance(q, targets[c])
    return cost


@njit(cache=_CACHE)
def _regulariser(lam, total, total_abs, total_sq, top, last_sq):
    """Terms (1)-(4) from sums of the weights: ``lam = (sum, one_minus_sum, example, last)``."""
    return (lam[0] * total_abs + lam[1] * (1.0 - total) ** 2
            + lam[2] * (total_sq - 2.0 * top + 1.0) + lam[3] * last_sq)


@njit(cache=_CACHE)
def energy(n_steps, angles, axes, centers, translations, order, t, hidx, points, targets,
           scale2, lam, t_last):
    """The full energy of weights ``t (P,)`` in pose order ``order (P,)`` (module docstring of posespace)."""
    maps = blend_maps(n_steps, angles, axes, centers, translations, order, t)
    q = np.empty(3)
    err = 0.0
    for c in range(len(hidx)):
        _apply(maps[hidx[c]], points[c], q)
        err += _squared_distance(q, targets[c])
    return err / scale2 + _regulariser(lam, t.sum(), np.abs(t).sum(), (t ** 2).sum(), t.max(),
                                       ((t - t_last) ** 2).sum())


@njit(cache=_CACHE)
def search_pass(n_steps, angles, axes, centers, translations, order, t, E, hidx, points, targets,
                scale2, lam, t_last, ladder, lo, hi):
    """One Hooke-Jeeves-style coordinate pass (section 4.1); updates ``t`` in place.

    ``lo``, ``hi`` ``(P,)`` bound each pose's weight; a pose with ``lo == hi`` is held. For
    each other pose in ``order``: raise its weight by the first step of ``ladder`` while that
    improves the energy, halving the step (next ladder entry) when it does not, down to the
    last entry; if raising never helped, lower it the same way. Poses after the current one
    are folded into a per-handle suffix map, poses before it into a prefix map, so one trial
    costs a pose map and a few point transforms per constraint.

    Returns ``(E, evaluations)``.
    """
    P, H, C = len(order), n_steps.shape[1], len(hidx)
    suffix = np.empty((P, H, 3, 4))
    acc = np.empty((H, 3, 4))
    prefix = np.empty((H, 3, 4))
    M = np.empty((3, 4))
    tmp = np.empty((3, 4))
    trial = np.empty((H, 3, 4))
    for h in range(H):
        _identity(acc[h])
        _identity(prefix[h])
    for k in range(P - 1, -1, -1):
        for h in range(H):
            _copy(acc[h], suffix[k, h])
            pose_map(n_steps, angles, axes, centers, translations, order[k], h, t[k], M)
            _compose(M, acc[h], tmp)
            _copy(tmp, acc[h])
    Q = np.empty((C, 3))
    q = np.empty(3)
    evaluations = 0
    eps = 1e-15 * max(1.0, abs(E))
    for k in range(P):
        for c in range(C):
            _apply(suffix[k, hidx[c]], points[c], Q[c])
        others = np.delete(t, k)
        others_last = np.delete(t - t_last, k)
        total, total_abs, total_sq = others.sum(), np.abs(others).sum(), (others ** 2).sum()
        top = others.max() if len(others) else -np.inf
        last_sq = (others_last ** 2).sum()
        if lo[k] < hi[k]:  # a held pose keeps its weight
            for direction in (1.0, -1.0):
                moved = False
                s = 0
                while s < len(ladder):
                    v = min(max(t[k] + direction * ladder[s], lo[k]), hi[k])
                    for h in range(H):
                        pose_map(n_steps, angles, axes, centers, translations, order[k], h, v, M)
                        _compose(prefix[h], M, trial[h])
                    err = 0.0
                    for c in range(C):
                        _apply(trial[hidx[c]], Q[c], q)
                        err += _squared_distance(q, targets[c])
                    e = err / scale2 + _regulariser(lam, total + v, total_abs + abs(v), total_sq + v * v,
                                                    max(top, v), last_sq + (v - t_last[k]) ** 2)
                    evaluations += 1
                    if e < E - eps:
                        t[k], E, moved = v, e, True
                    else:
                        s += 1
                if moved:
                    break
        for h in range(H):
            pose_map(n_steps, angles, axes, centers, translations, order[k], h, t[k], M)
            _compose(prefix[h], M, tmp)
            _copy(tmp, prefix[h])
    return E, evaluations
