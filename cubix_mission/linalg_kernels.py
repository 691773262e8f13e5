"""Small dense linear algebra for the compiled kernels (numba, arrays only).

The tension QP (:mod:`cubix_mission.tension_qp`) and the simulator's physics
step (:mod:`sim.physics_kernel`) solve small symmetric positive definite systems
(8x8, 14x14) every tick; LAPACK's call overhead is larger than the arithmetic at
that size, so both use these loops.

Signatures::

    cholesky_in_place(L, n) -> bool
    cholesky_solve_in_place(L, n, y) -> None
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["cholesky_in_place", "cholesky_solve_in_place"]


@njit(cache=True)
def cholesky_in_place(L, n):
    """Factor the SPD matrix in the lower triangle of ``L[:n, :n]`` as ``L L^T``, in
    place (row by row; the upper triangle is not read). Returns False, with ``L``
    partly overwritten, if a pivot is not positive (not SPD, or NaN)."""
    for a in range(n):
        for b in range(a + 1):
            s = L[a, b]
            for k in range(b):
                s -= L[a, k] * L[b, k]
            if a == b:
                if not s > 0.0:  # also catches NaN
                    return False
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    return True


@njit(cache=True)
def cholesky_solve_in_place(L, n, y):
    """Overwrite ``y[:n]`` with ``(L L^T)^-1 y`` for the factor of :func:`cholesky_in_place`."""
    for a in range(n):
        s = y[a]
        for k in range(a):
            s -= L[a, k] * y[k]
        y[a] = s / L[a, a]
    for a in range(n - 1, -1, -1):
        s = y[a]
        for k in range(a + 1, n):
            s -= L[k, a] * y[k]
        y[a] = s / L[a, a]
