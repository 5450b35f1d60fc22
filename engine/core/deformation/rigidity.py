"""Scale-free semi-rigid weights: paint rigidity ``w`` maps to the constraint weight that
gives it.

A soft constraint ``omega^2 |p_i - c_i|^2`` competes with the stiffness of the rest of the
system, and that stiffness changes with the resolution (umbrella rows have ``O(h^2)``
residuals), so a raw paint weight of 1/3 is fully rigid on a fine mesh. Instead take the
compliance ``g = A_0^-1 1_s`` of the semi-rigid set ``s`` (``A_0``: the system matrix with
the semi-rigid vertices free, one solve). For a displacement ``d`` of the set that is smooth
over it, the constrained deviation is ``d / (1 + omega^2 g)``, so

    omega^2 = w / ((1 - w) g)

makes the deviation ``(1 - w)`` times the free one: effective rigidity ``w`` at any
resolution.
"""

import numpy as np


def calibrated(solve, size, semi, weights):
    """Constraint weights ``omega^2`` ``(k,)`` for semi-rigid vertices.

    Parameters
    ----------
    solve : callable
        ``solve(b)`` applies ``A_0^-1`` (SPD, the semi-rigid vertices unconstrained) to a
        ``(size,)`` vector.
    size : int
        Order of ``A_0``.
    semi : (k,) int array
        The semi-rigid vertices' rows in ``A_0``.
    weights : (k,) float array in (0, 1)
        Their painted rigidity.
    """
    pull = np.zeros(size)
    pull[semi] = 1.0
    g = solve(pull)[semi]
    return weights / ((1.0 - weights) * np.maximum(g, 1e-300))
