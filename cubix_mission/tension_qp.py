"""The compiled tension QP of paper eq. 2: a warm-started primal active-set method
for box constraints (numba), and the classification of its result.

:mod:`cubix_mission.tension` wraps it (``TensionSolver(method="active_set")``,
the default) with OSQP and quadprog as references and fallback.

**Compiled functions** (numba, arrays and scalars only, callable from other
``@njit`` code; ``m`` wires):

- ``solve_box_qp(W, wrench, weight, f_min, f_max, tensions, active, work,
  max_iter) -> int``: W (6, m), wrench (6,), weight (6,) the Lambda diagonal,
  f_min / f_max (m,) [N], tensions (m,) in/out (warm start in, solution out)
  [N], active (m,) in/out working set (-1.0 on f_min, +1.0 on f_max, 0.0 free),
  work (:func:`qp_work_size`) scratch; returns the iteration count (>= 1), or
  :data:`QP_MAX_ITER_REACHED` / :data:`QP_NUMERICAL_ERROR` (< 0).
- ``classify_tensions(W, wrench, f_min, f_max, tensions, achieved, residual,
  low, high) -> int``: clips tensions into the bounds, writes ``W f``, the
  residual and the saturation flags, returns :data:`STATUS_OPTIMAL` or
  :data:`STATUS_UNREACHABLE`.
- ``tension_qp_kernel(W, wrench, qp_params, tensions, active, achieved,
  residual, flags, work) -> (status, iterations)``: both of the above;
  ``qp_params`` = ``[weight (6), max_iter, f_min (m), f_max (m)]``, flags (2, m)
  bool (rows: on f_min, on f_max); status :data:`STATUS_FAILED` means the
  caller must solve otherwise, :data:`STATUS_BAD_INPUT` means non-finite input.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cubix_mission.linalg_kernels import cholesky_in_place, cholesky_solve_in_place

__all__ = ["solve_box_qp", "classify_tensions", "tension_qp_kernel", "qp_work_size"]

#: A residual below these is "realised" [N, N m].
RESIDUAL_FORCE_TOL = 0.05
RESIDUAL_MOMENT_TOL = 0.005
#: Iteration cap of the compiled active-set method (it needs 1-3 warm-started).
DEFAULT_QP_MAX_ITER = 100

# Status codes of the compiled functions (index into TENSION_STATUSES).
STATUS_OPTIMAL = 0
STATUS_UNREACHABLE = 1
STATUS_INACCURATE = 2
STATUS_FAILED = 3  #: the compiled QP did not converge: solve otherwise (OSQP)
STATUS_BAD_INPUT = 4  #: non-finite W or wrench
# Negative returns of solve_box_qp.
QP_MAX_ITER_REACHED = -1
QP_NUMERICAL_ERROR = -2

#: Offsets in ``qp_params``: the Lambda diagonal, the iteration cap, then f_min, f_max.
QP_WEIGHT = 0
QP_MAX_ITER = 6
QP_BOUNDS = 7


def qp_work_size(num_wires: int) -> int:
    """Length of the float64 scratch array of :func:`solve_box_qp` for ``num_wires``."""
    return 2 * num_wires * num_wires + 2 * num_wires


# -- compiled core ---------------------------------------------------------------------------
@njit(cache=True)
def solve_box_qp(W, wrench, weight, f_min, f_max, tensions, active, work, max_iter):  # noqa: PLR0912
    """Primal active-set method for ``min f^T H f - 2 c^T f``, ``f_min <= f <= f_max``
    with ``H = I + W^T diag(weight) W`` and ``c = W^T diag(weight) wrench``.

    Each iteration solves the equality subproblem of the working set (free
    tensions, the others on their bound) by Cholesky; if its solution leaves the
    box, the step stops at the first bound, which joins the working set;
    otherwise the bound with the most negative multiplier leaves it, or the
    point is optimal (all multipliers >= 0).

    Args:
        W: (6, m) wire matrix.
        wrench: (6,) desired wrench [N, N m].
        weight: (6,) diagonal of Lambda.
        f_min: (m,) lower bounds [N].
        f_max: (m,) upper bounds [N].
        tensions: (m,) warm start in, solution out [N].
        active: (m,) working set in/out: -1.0 on f_min, +1.0 on f_max, 0.0 free.
        work: (2 m^2 + 2 m,) scratch.
        max_iter: iteration cap.

    Returns:
        Iterations (>= 1) on success; :data:`QP_MAX_ITER_REACHED` or
        :data:`QP_NUMERICAL_ERROR` on failure (``tensions`` then feasible, not optimal).
    """
    m = W.shape[1]
    mm = m * m
    H = work[:mm].reshape((m, m))
    L = work[mm : 2 * mm].reshape((m, m))
    c = work[2 * mm : 2 * mm + m]
    y = work[2 * mm + m : 2 * mm + 2 * m]
    hmax = 0.0
    cmax = 0.0
    for i in range(m):
        s = 0.0
        for k in range(6):
            s += W[k, i] * weight[k] * wrench[k]
        c[i] = s
        cmax = max(cmax, abs(s))
        for j in range(i, m):
            s = 0.0
            for k in range(6):
                s += W[k, i] * weight[k] * W[k, j]
            H[i, j] = s
            H[j, i] = s
            hmax = max(hmax, abs(s))
        H[i, i] += 1.0
    fmax = 0.0
    # Feasible start consistent with the working set.
    for i in range(m):
        fmax = max(fmax, abs(f_max[i]))
        if active[i] < 0.0:
            tensions[i] = f_min[i]
        elif active[i] > 0.0:
            tensions[i] = f_max[i]
        else:
            tensions[i] = min(max(tensions[i], f_min[i]), f_max[i])
    # Multiplier tolerance: ~100 ulp of the gradient's magnitude.
    tol = 1e-14 * (1.0 + cmax + (1.0 + hmax) * fmax)
    free = np.empty(m, np.int64)
    for it in range(1, max_iter + 1):
        nf = 0
        for i in range(m):
            if active[i] == 0.0:
                free[nf] = i
                nf += 1
        if nf > 0:
            # Subproblem H_FF y = c_F - H_FA f_A; Cholesky of H_FF into L.
            for a in range(nf):
                i = free[a]
                s = c[i]
                for j in range(m):
                    if active[j] != 0.0:
                        s -= H[i, j] * tensions[j]
                y[a] = s
                for b in range(a + 1):
                    L[a, b] = H[i, free[b]]
            if not cholesky_in_place(L, nf):
                return QP_NUMERICAL_ERROR
            cholesky_solve_in_place(L, nf, y)
            # Longest step toward y inside the box.
            alpha = 1.0
            block = -1
            side = 0.0
            for a in range(nf):
                i = free[a]
                d = y[a] - tensions[i]
                if d < 0.0:
                    t = (f_min[i] - tensions[i]) / d
                    if t < alpha:
                        alpha, block, side = max(t, 0.0), i, -1.0
                elif d > 0.0:
                    t = (f_max[i] - tensions[i]) / d
                    if t < alpha:
                        alpha, block, side = max(t, 0.0), i, 1.0
            if block >= 0:
                for a in range(nf):
                    i = free[a]
                    tensions[i] += alpha * (y[a] - tensions[i])
                    tensions[i] = min(max(tensions[i], f_min[i]), f_max[i])
                active[block] = side
                tensions[block] = f_min[block] if side < 0.0 else f_max[block]
                continue
            for a in range(nf):
                tensions[free[a]] = y[a]
        # Multipliers of the working set: +grad on f_min, -grad on f_max must be >= 0.
        worst = -tol
        drop = -1
        for i in range(m):
            if active[i] != 0.0:
                g = -c[i]
                for j in range(m):
                    g += H[i, j] * tensions[j]
                lam = g if active[i] < 0.0 else -g
                if lam < worst:
                    worst, drop = lam, i
        if drop < 0:
            return it
        active[drop] = 0.0
    return QP_MAX_ITER_REACHED


@njit(cache=True)
def classify_tensions(W, wrench, f_min, f_max, tensions, achieved, residual, low, high):
    """Clip ``tensions`` into the bounds, write ``achieved = W f`` and ``residual =
    wrench - W f`` [N, N m], the saturation flags ``low`` / ``high`` (m,) bool
    (within ``1e-6 max(1, f_max)`` of a bound), and return :data:`STATUS_OPTIMAL`
    if the residual is within :data:`RESIDUAL_FORCE_TOL` / :data:`RESIDUAL_MOMENT_TOL`,
    else :data:`STATUS_UNREACHABLE`."""
    m = W.shape[1]
    for i in range(m):
        f = min(max(tensions[i], f_min[i]), f_max[i])
        tensions[i] = f
        band = 1e-6 * max(1.0, f_max[i])
        low[i] = f <= f_min[i] + band
        high[i] = f >= f_max[i] - band
    rf = 0.0
    rm = 0.0
    for k in range(6):
        s = 0.0
        for i in range(m):
            s += W[k, i] * tensions[i]
        achieved[k] = s
        r = wrench[k] - s
        residual[k] = r
        if k < 3:
            rf += r * r
        else:
            rm += r * r
    if rf > RESIDUAL_FORCE_TOL**2 or rm > RESIDUAL_MOMENT_TOL**2:
        return STATUS_UNREACHABLE
    return STATUS_OPTIMAL


@njit(cache=True)
def tension_qp_kernel(W, wrench, qp_params, tensions, active, achieved, residual, flags, work):
    """Paper eq. 2 by :func:`solve_box_qp`, then :func:`classify_tensions`.

    Args:
        W: (6, m) wire matrix.
        wrench: (6,) [N, N m].
        qp_params: ``[weight (6), max_iter, f_min (m), f_max (m)]``.
        tensions: (m,) warm start in, tensions out [N].
        active: (m,) working set in/out (see :func:`solve_box_qp`).
        achieved: (6,) out, ``W f``.
        residual: (6,) out, ``wrench - W f``.
        flags: (2, m) bool out: on f_min, on f_max.
        work: (:func:`qp_work_size`,) scratch.

    Returns:
        ``(status, iterations)``: :data:`STATUS_OPTIMAL`, :data:`STATUS_UNREACHABLE`,
        :data:`STATUS_FAILED` (no convergence: the working set is cleared, solve
        otherwise) or :data:`STATUS_BAD_INPUT` (non-finite W or wrench).
    """
    m = W.shape[1]
    for k in range(6):
        if not math.isfinite(wrench[k]):
            return STATUS_BAD_INPUT, 0
        for i in range(m):
            if not math.isfinite(W[k, i]):
                return STATUS_BAD_INPUT, 0
    f_min = qp_params[QP_BOUNDS : QP_BOUNDS + m]
    f_max = qp_params[QP_BOUNDS + m : QP_BOUNDS + 2 * m]
    iters = solve_box_qp(
        W,
        wrench,
        qp_params[QP_WEIGHT : QP_WEIGHT + 6],
        f_min,
        f_max,
        tensions,
        active,
        work,
        int(qp_params[QP_MAX_ITER]),
    )
    if iters < 0:
        for i in range(m):
            active[i] = 0.0
        return STATUS_FAILED, 0
    status = classify_tensions(
        W, wrench, f_min, f_max, tensions, achieved, residual, flags[0], flags[1]
    )
    return status, iters
