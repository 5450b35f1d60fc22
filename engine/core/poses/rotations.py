"""Per-vertex rotations as unit quaternions ``(w, x, y, z)``: extraction and conversion, and the
nearest rotations to matrices (an SVD's polar factor) where no guess is at hand.

The extraction is Mueller et al. (2016), "A robust method to extract the rotational part of
deformations": starting from a guess ``q``, repeatedly turn ``R(q)`` about
``omega = sum_k r_k x a_k / |sum_k r_k . a_k|`` (``r_k``, ``a_k`` the columns of ``R`` and
``A``). It climbs ``tr(R^T A)`` without an SVD, and warm-started from the previous
iterate's rotation it needs one or two steps.
"""

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def quat_to_matrix(w, x, y, z):
    """Nine entries, row major, of the rotation of unit quaternion ``(w, x, y, z)``."""
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@njit(cache=True)
def extract_rotation(A, q, steps):
    """Improve quaternion ``q`` (4,), in place, towards ``argmax_R tr(R^T A)`` for ``A`` (3,3).

    ``steps`` Mueller iterations at most; a step that would lower ``tr(R^T A)`` is halved
    (three times at most, then dropped), so the result is never worse than the guess.
    Returns ``tr(R^T A)`` of the result.
    """
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = quat_to_matrix(w, x, y, z)
    best = _trace(r, A)
    for _ in range(steps):
        # omega = sum_k col_k(R) x col_k(A) / |sum_k col_k(R) . col_k(A)|
        ox = oy = oz = 0.0
        for k in range(3):
            rx, ry, rz = r[k], r[3 + k], r[6 + k]
            ax, ay, az = A[0, k], A[1, k], A[2, k]
            ox += ry * az - rz * ay
            oy += rz * ax - rx * az
            oz += rx * ay - ry * ax
        scale = 1.0 / (abs(best) + 1e-300)
        ox, oy, oz = ox * scale, oy * scale, oz * scale
        angle = np.sqrt(ox * ox + oy * oy + oz * oz)
        if angle < 1e-9:
            break
        accepted = False
        for _halving in range(4):      # a step that overshoots is halved, at most 3 times
            s = np.sin(0.5 * angle) / angle
            dw, dx, dy, dz = np.cos(0.5 * angle), ox * s, oy * s, oz * s
            nw = dw * w - dx * x - dy * y - dz * z      # q <- dq * q
            nx = dw * x + dx * w + dy * z - dz * y
            ny = dw * y - dx * z + dy * w + dz * x
            nz = dw * z + dx * y - dy * x + dz * w
            norm = 1.0 / np.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            nw, nx, ny, nz = nw * norm, nx * norm, ny * norm, nz * norm
            nr = quat_to_matrix(nw, nx, ny, nz)
            value = _trace(nr, A)
            if value >= best:
                accepted = True
                break
            ox, oy, oz, angle = 0.5 * ox, 0.5 * oy, 0.5 * oz, 0.5 * angle
        if not accepted:
            break
        w, x, y, z, r, best = nw, nx, ny, nz, nr, value
    q[0], q[1], q[2], q[3] = w, x, y, z
    return best


@njit(cache=True, inline="always")
def _trace(r, A):
    return (r[0] * A[0, 0] + r[1] * A[0, 1] + r[2] * A[0, 2] + r[3] * A[1, 0] + r[4] * A[1, 1]
            + r[5] * A[1, 2] + r[6] * A[2, 0] + r[7] * A[2, 1] + r[8] * A[2, 2])


def nearest_rotations(M):
    """The nearest rotations ``(...,3,3)`` to the matrices ``M (...,3,3)`` (their polar factor,
    no reflection): a linear part with scale or shear made a rotation, a Kabsch fit's
    cross-covariance turned into its rotation."""
    U, _, Vt = np.linalg.svd(M)
    U[..., :, 2] *= np.sign(np.linalg.det(U @ Vt))[..., None]
    return U @ Vt


def matrix_to_quat(R):
    """Unit quaternions ``(k,4)`` of rotation matrices ``(k,3,3)`` (Shepperd's method), ``w >= 0``."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    tr = np.trace(R, axis1=1, axis2=2)
    cand = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    pick = np.argmax(cand, axis=1)
    q = np.empty((len(R), 4))
    for k in range(4):
        m = pick == k
        r = R[m]
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + tr[m])
            q[m] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
        else:
            a, b, c = k - 1, k % 3, (k + 1) % 3
            s = 2.0 * np.sqrt(1.0 + r[:, a, a] - r[:, b, b] - r[:, c, c])
            out = np.empty((m.sum(), 4))
            out[:, 0] = (r[:, c, b] - r[:, b, c]) / s
            out[:, 1 + a] = 0.25 * s
            out[:, 1 + b] = (r[:, b, a] + r[:, a, b]) / s
            out[:, 1 + c] = (r[:, c, a] + r[:, a, c]) / s
            q[m] = out
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q


@njit(cache=True)
def extrapolate(previous, current, out):
    """``out = current (previous^-1 current)`` per row of ``(n,4)`` unit quaternions: the next
    rotation if each vertex keeps turning as it did between the last two frames."""
    for i in range(len(current)):
        pw, px, py, pz = previous[i, 0], previous[i, 1], previous[i, 2], previous[i, 3]
        cw, cx, cy, cz = current[i, 0], current[i, 1], current[i, 2], current[i, 3]
        if pw * cw + px * cx + py * cy + pz * cz < 0.0:
            pw, px, py, pz = -pw, -px, -py, -pz
        # d = conj(p) * c
        dw = pw * cw + px * cx + py * cy + pz * cz
        dx = pw * cx - px * cw - py * cz + pz * cy
        dy = pw * cy + px * cz - py * cw - pz * cx
        dz = pw * cz - px * cy + py * cx - pz * cw
        # out = c * d
        ow = cw * dw - cx * dx - cy * dy - cz * dz
        ox = cw * dx + cx * dw + cy * dz - cz * dy
        oy = cw * dy - cx * dz + cy * dw + cz * dx
        oz = cw * dz + cx * dy - cy * dx + cz * dw
        norm = 1.0 / np.sqrt(ow * ow + ox * ox + oy * oy + oz * oz)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = ow * norm, ox * norm, oy * norm, oz * norm
