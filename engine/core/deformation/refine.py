"""Local/global refinement of a Laplacian edit: rotation-fitted detail plus ARAP spokes.

The refined positions ``P`` and per-vertex rotations ``R_i`` minimise

    E(P, R) = sum_i lam_i |(L P)_i - R_i delta_i|^2                        (detail)
            + sum_i sum_{j in N(i)} c_ij |p_j - p_i - R_i (v_j - v_i)|^2   (ARAP spokes)
            + sum_i omega_i^2 |p_i - c_i|^2                                (soft handles)

over the vertices that are not fully rigid; rigid handle vertices sit exactly on their
targets ``c_i``. ``L`` is the deformer's Laplacian, ``delta = L V`` the rest differential
coordinates (eq. 1), ``c_ij`` cotangent weights clamped positive and
``lam_i = (t_i / h_i)^2`` with ``h_i`` the mean rest spoke length: the detail term is the
bending stiffness of a shell ``t_i`` thick, independent of the resolution. Glue edges between
touching shells (:mod:`engine.core.geometry.shells`) are spokes too, with ``GLUE`` times the mean weight.
``t = 0`` is surface ARAP (a membrane: tubes flatten and kink); ``t`` equal to the local
diameter makes limbs bend like solid rods, at a higher ARAP energy in joints.

One iteration is a *local* step (each ``R_i`` maximises ``tr(R_i^T S_i)`` for its ring
covariance ``S_i``; Mueller's extraction, warm-started, never accepted if worse) and a
*global* step (one back-substitution with the factor of ``L^T Lam L + K + Omega`` on the
free vertices, computed once at build time). Both are exact block minimisations, so
``E(P) = min_R E(P, R)`` never increases. Anderson acceleration (Peng et al. 2018) extrapolates
the global iterates and is kept only when it lowers ``E``, so the energy stays monotone.
"""

import numpy as np
import scipy.sparse as sp
from numba import njit

from engine.core.deformation.cores import both, worth_splitting
from engine.core.deformation.linsolve import Analysis
from engine.core.deformation.quality import cotangent_weights
from engine.core.poses.rotations import extract_rotation, quat_to_matrix
from engine.core.geometry.shells import GLUE
from engine.errors import DeformError

#: Mueller steps per local step once warm; a cold start gets ``_COLD_STEPS`` once.
_STEPS, _COLD_STEPS = 2, 20


class Refiner:
    """Precomputed local/global refinement for one mesh and one constraint layout.

    Parameters
    ----------
    mesh : engine.core.geometry.mesh.Mesh
    L : (n,n) sparse matrix
        Row-normalised Laplacian (``L_ii = -1``) of the deformer.
    rigid : (n,) bool array
        Vertices held exactly at their targets.
    thickness : float or (n,) float array
        Shell thickness ``t_i`` of the detail term, mesh units.
    glue : (g,2) int array, optional
        Glue edges (each once) that ``L`` has beside the mesh's edges.
    history : int
        Anderson acceleration window; 0 turns acceleration off.
    solver : str, optional
        Factorisation backend (:mod:`engine.core.deformation.linsolve`).
    max_factor_bytes : float, optional
        Refuse (``refine_too_large``) a factor estimated larger than this many bytes.
    """

    def __init__(self, mesh, L, rigid, thickness, glue=None, history=5, solver=None, max_factor_bytes=None):
        V, n = mesh.vertices, mesh.n_vertices
        i, j, w = cotangent_weights(V, mesh.faces)
        w = np.maximum(w, 1e-3 * np.abs(w).mean())
        if glue is not None and len(glue):
            i, j = np.concatenate([i, glue[:, 0]]), np.concatenate([j, glue[:, 1]])
            w = np.concatenate([w, np.full(len(glue), GLUE * w.mean())])
        C = sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                          shape=(n, n))
        C.sort_indices()
        src = np.repeat(np.arange(n), np.diff(C.indptr))
        self._spokes = (C.indptr, C.indices, C.data, np.asarray(L[src, C.indices]).ravel())
        self._rest = np.ascontiguousarray(V[C.indices] - V[src])
        length = np.bincount(src, weights=np.linalg.norm(self._rest, axis=1), minlength=n)
        h = length / np.maximum(np.diff(C.indptr), 1)
        t = np.broadcast_to(np.asarray(thickness, dtype=np.float64), (n,))
        self._lam = np.where(h > 0, (t / np.where(h > 0, h, 1.0)) ** 2, 0.0)
        self._delta = np.ascontiguousarray(L @ V)
        K = sp.diags(np.asarray(C.sum(axis=1)).ravel()) - C
        Q = (L.T @ sp.diags(self._lam) @ L + 2.0 * K).tocsr()
        self.free = np.flatnonzero(~np.asarray(rigid, dtype=bool))
        self.fixed = np.flatnonzero(rigid)
        # a rigid vertex whose spokes all end on rigid vertices adds only to rigid rows of the
        # global step's right-hand side, and its terms of E are fixed by the targets: the local
        # step skips it (a skinned character's handle cores, a quarter of its vertices)
        free_neighbour = sp.csr_matrix((np.ones_like(C.data), C.indices, C.indptr), shape=(n, n)) @ (~np.asarray(rigid, dtype=bool))
        active = np.flatnonzero(~np.asarray(rigid, dtype=bool) | (free_neighbour > 0))
        # the local step's two halves (:mod:`engine.core.deformation.cores`), cut at half its
        # spokes; a small mesh's in one
        spokes = np.cumsum(np.diff(C.indptr)[active])
        cut = int(np.searchsorted(spokes, spokes[-1] / 2)) if worth_splitting(n) and len(active) else len(active)
        self._halves = (active[:cut], active[cut:])
        self.history = history
        self.soft = np.zeros(n)
        self._soft = np.zeros(0, dtype=np.int64)   # the vertices with a soft constraint
        self._Qfc = Q[self.free][:, self.fixed].tocsr()
        self._Qff = Q[self.free][:, self.free].tocsc()
        self._analysis = Analysis(self._Qff, solver, limit=max_factor_bytes)
        if max_factor_bytes is not None and self._analysis.bytes > max_factor_bytes:
            raise DeformError(f"the refinement's factor would take more than {max_factor_bytes / 1e9:.2f} GB "
                              "(max_factor_bytes): deform with refine=0", code="refine_too_large")
        self._factor = self._analysis.factorize(self._Qff)

    def solve_free(self, B):
        """``Q_ff^-1 B`` for ``B`` ``(f,)`` or ``(f,k)`` over the free vertices (current factor)."""
        return self._factor.solve(B)

    def set_soft(self, omega2):
        """Soft constraints ``omega_i^2`` ``(n,)`` (0 on rigid vertices); refactors once."""
        self.soft = np.asarray(omega2, dtype=np.float64)
        self._soft = np.flatnonzero(self.soft)
        self._factor = self._analysis.factorize((self._Qff + sp.diags(self.soft[self.free])).tocsc())

    def local(self, P, quats, rhs, steps=_STEPS):
        """Local step at ``P`` ``(n,3)``: updates ``quats`` ``(n,4)``, writes the global step's
        ``rhs`` ``(n,3)`` (its rows of free vertices; the rigid rows are not used) and returns
        ``E(P, R)`` without the soft-constraint term and without the terms of rigid vertices
        whose spokes all end on rigid vertices, which the targets fix (their rotations are not
        updated)."""
        args = (P, *self._spokes, self._rest, self._delta, self._lam, quats)
        if not len(self._halves[1]):
            return _local(*args, rhs, steps, self._halves[0])
        other = np.empty_like(rhs)   # the second half's sums: its spokes end on the first's rows too
        first, second = both(lambda: _local(*args, rhs, steps, self._halves[0]),
                             lambda: _local(*args, other, steps, self._halves[1]))
        rhs += other
        return first + second

    def energy(self, P, quats, targets):
        """``E`` at ``P`` ``(n,3)`` with its best rotations from the guesses ``quats`` ``(n,4)``
        (neither changed): to compare two refined results, whose last global step ``run`` does
        not evaluate."""
        return self._energy(P, quats.copy(), np.empty_like(P), targets)

    def run(self, P, quats, targets, iterations, cold=False, tol=1e-8):
        """Refine ``P`` ``(n,3)`` in place by at most ``iterations`` global steps.

        Parameters
        ----------
        P : (n,3) float array
            Start positions; the rows of rigid vertices are overwritten with their targets.
        quats : (n,4) float array
            Rotation guesses, updated in place (the warm start of the next call).
        targets : (n,3) float array
            Handle targets; rows of rigid and soft vertices are used.
        iterations : int
        cold : bool
            The guesses are poor: spend more rotation-extraction steps on the first local step.
        tol : float
            Stop once an accepted step lowers ``E`` by less than ``tol`` times its value.

        Returns
        -------
        dict
            ``energy`` list of ``E`` at the start and after each checked step
            (non-increasing; the last global step is a plain one, which cannot raise ``E``,
            and is not evaluated), ``iterations`` global steps taken, ``rejected`` Anderson
            steps undone.
        """
        free = self.free
        P[self.fixed] = targets[self.fixed]
        base = -(self._Qfc @ targets[self.fixed])
        if len(self._soft):
            base += self.soft[free, None] * targets[free]
        rhs = np.empty_like(P)
        energy = self._energy(P, quats, rhs, targets, _COLD_STEPS if cold else _STEPS)
        energies, rejected = [energy], 0
        xs, gs = [], []
        for step in range(iterations):
            g = self._factor.solve(rhs[free] + base)
            if step == iterations - 1:        # a plain global step never raises E: no check
                P[free] = g
                break
            xs.append(P[free])   # a gather: already a copy
            gs.append(g)
            del xs[:-self.history - 1], gs[:-self.history - 1]
            accelerated = len(xs) > 1
            if accelerated:
                saved = quats.copy()
                P[free] = _anderson(xs, gs)
                energy = self._energy(P, quats, rhs, targets)
                if energy > energies[-1]:   # extrapolation went uphill: take the plain step
                    rejected += 1
                    quats[:] = saved
                    xs, gs, accelerated = [], [], False
            if not accelerated:
                P[free] = g
                energy = self._energy(P, quats, rhs, targets)
            energies.append(energy)
            if energies[-2] - energy <= tol * energies[-2]:
                break
        return {"energy": energies, "iterations": step + 1 if iterations else 0, "rejected": rejected}

    def _energy(self, P, quats, rhs, targets, steps=_STEPS):
        e = self.local(P, quats, rhs, steps)
        soft = self._soft       # most vertices have none: a retarget's frames, every one
        return e + float(self.soft[soft] @ ((P[soft] - targets[soft]) ** 2).sum(axis=1))


def _anderson(xs, gs):
    """Type-II Anderson extrapolation of the fixed-point iterates ``g_k = G(x_k)``."""
    f = [g - x for x, g in zip(xs, gs)]
    dF = np.stack([(f[k + 1] - f[k]).ravel() for k in range(len(f) - 1)], axis=1)
    dG = np.stack([(gs[k + 1] - gs[k]).ravel() for k in range(len(gs) - 1)], axis=1)
    theta = np.linalg.lstsq(dF, f[-1].ravel(), rcond=None)[0]
    return gs[-1] - (dG @ theta).reshape(gs[-1].shape)


@njit(cache=True, nogil=True)
def _local(P, indptr, indices, weights, lap, rest, delta, lam, quats, rhs, steps, active):
    """The rotations of the ``active`` vertices and the global right-hand side, in one pass.

    Writes ``rhs`` = ``L^T (Lam R delta) + b(R)``, with ARAP's
    ``b_i = sum_j c_ij (R_i + R_j) (v_i - v_j)``, summed over the active vertices' terms, and
    returns their part of ``E(P, R)``.
    """
    rhs[:] = 0.0
    S = np.empty((3, 3))
    energy = 0.0
    for i in active:
        a, b = indptr[i], indptr[i + 1]
        if a == b:
            continue
        # the covariance in scalars: LLVM keeps them in registers (an array it must store)
        s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
        lx = ly = lz = 0.0
        squares = 0.0
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        for k in range(a, b):
            j = indices[k]
            dx, dy, dz = P[j, 0] - px, P[j, 1] - py, P[j, 2] - pz
            ex, ey, ez = rest[k, 0], rest[k, 1], rest[k, 2]
            c = weights[k]
            lx += lap[k] * dx
            ly += lap[k] * dy
            lz += lap[k] * dz
            cx, cy, cz = c * dx, c * dy, c * dz
            s00 += cx * ex
            s01 += cx * ey
            s02 += cx * ez
            s10 += cy * ex
            s11 += cy * ey
            s12 += cy * ez
            s20 += cz * ex
            s21 += cz * ey
            s22 += cz * ez
            squares += cx * dx + cy * dy + cz * dz + c * (ex * ex + ey * ey + ez * ez)
        li = lam[i]
        gx, gy, gz = delta[i, 0], delta[i, 1], delta[i, 2]
        ux, uy, uz = li * lx, li * ly, li * lz
        S[0, 0], S[0, 1], S[0, 2] = s00 + ux * gx, s01 + ux * gy, s02 + ux * gz
        S[1, 0], S[1, 1], S[1, 2] = s10 + uy * gx, s11 + uy * gy, s12 + uy * gz
        S[2, 0], S[2, 1], S[2, 2] = s20 + uz * gx, s21 + uz * gy, s22 + uz * gz
        squares += ux * lx + uy * ly + uz * lz + li * (gx * gx + gy * gy + gz * gz)
        energy += squares - 2.0 * extract_rotation(S, quats[i], steps)
        r = quat_to_matrix(quats[i, 0], quats[i, 1], quats[i, 2], quats[i, 3])
        ux, uy, uz = _turned(r, li, gx, gy, gz)
        ox, oy, oz = -ux, -uy, -uz       # row i's sum, written once
        for k in range(a, b):
            j = indices[k]
            c, m = weights[k], lap[k]
            tx, ty, tz = _turned(r, c, rest[k, 0], rest[k, 1], rest[k, 2])
            ox -= tx
            oy -= ty
            oz -= tz
            rhs[j, 0] += tx + m * ux
            rhs[j, 1] += ty + m * uy
            rhs[j, 2] += tz + m * uz
        rhs[i, 0] += ox
        rhs[i, 1] += oy
        rhs[i, 2] += oz
    return energy


@njit(cache=True, inline="always")
def _turned(r, scale, x, y, z):
    """``scale * R (x, y, z)`` for ``R`` given as nine row-major entries ``r``."""
    return (scale * (r[0] * x + r[1] * y + r[2] * z), scale * (r[3] * x + r[4] * y + r[5] * z),
            scale * (r[6] * x + r[7] * y + r[8] * z))
