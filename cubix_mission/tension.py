"""Tension distribution: paper eq. 2 solved with OSQP.

The paper's tension calculator solves

.. math::

    \\min_f \\; \\|f\\|^2 + (w - W f)^\\top \\Lambda (w - W f)
    \\quad \\text{s.t.} \\quad f_{min} \\le f \\le f_{max}

We solve the same problem with the residual as an explicit variable,
``x = [f; r]`` and ``W f + r = w``::

    min  f^T f + r^T Lambda r
    s.t. W f + r = w,   f_min <= f <= f_max

which is algebraically identical (substitute ``r = w - W f``) but keeps OSQP's
``P`` constant and diagonal: per tick only the ``W`` block of ``A`` and the
equality bounds change, so the problem is set up once with fixed sparsity and
warm-started every tick.

**Units and the choice of Lambda.** Force rows are in N and moment rows in N m.
Moments are normalised by a characteristic length ``L_c`` (default 0.13 m, the
cube's half edge): ``Lambda = lambda * diag(1, 1, 1, 1/L_c^2, 1/L_c^2, 1/L_c^2)``,
so a moment residual counts like the force at the lever arm ``L_c``. With the
push-through identity the unconstrained residual is
``r = (I + W Lambda... )^{-1} w``, of size about ``|w| / (lambda sigma_min^2)``
where ``sigma_min`` is the smallest singular value of the normalised ``W``.
For CubiX layouts ``sigma_min^2`` is O(0.1-1) and ``|w|`` is O(100 N), so the
default ``lambda = 1e6`` leaves residuals of O(1e-3) N (and O(1e-4) N m), far
below 0.05 N / 0.005 N m and far below what the PID can resolve (DESIGN
pitfall: a small Lambda leaves a residual that drifts). The cost of a large
lambda is only that the ``||f||^2`` term then acts as a tie-breaker among exact
solutions, which is its purpose.

OSQP settings (DESIGN pitfall): ``eps_abs = eps_rel = 1e-7`` and ``polishing``
on; polishing solves the KKT system of the identified active set, so the
result matches an exact QP solver to ~1e-6 N.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from cubix_mission.errors import SolverError

__all__ = ["TensionStatus", "TensionSolution", "TensionSolver", "default_weight"]

Array = NDArray[np.float64]

DEFAULT_LAMBDA = 1.0e6
DEFAULT_CHAR_LENGTH = 0.13
#: A residual below these is "realised" [N, N m].
RESIDUAL_FORCE_TOL = 0.05
RESIDUAL_MOMENT_TOL = 0.005


class TensionStatus(enum.Enum):
    """Outcome of one tension solve."""

    OPTIMAL = "optimal"  #: solved; the wrench is realised within tolerance
    UNREACHABLE = "unreachable"  #: solved; best tensions leave a residual wrench
    INACCURATE = "inaccurate"  #: OSQP stopped early (iterations / time); best effort


@dataclass
class TensionSolution:
    """Result of :meth:`TensionSolver.solve`.

    Attributes:
        tensions: (m,) wire tensions f [N], always within the bounds.
        achieved: (6,) wrench ``W f`` [N, N m] in world.
        residual: (6,) ``w - W f`` [N, N m].
        saturated_low: (m,) bool, tension on ``f_min``.
        saturated_high: (m,) bool, tension on ``f_max``.
        status: :class:`TensionStatus`.
        solve_time: wall time of the OSQP solve [s].
        iterations: ADMM iterations.
    """

    tensions: Array
    achieved: Array
    residual: Array
    saturated_low: NDArray[np.bool_]
    saturated_high: NDArray[np.bool_]
    status: TensionStatus
    solve_time: float
    iterations: int

    @property
    def residual_force(self) -> float:
        """Norm of the force part of the residual [N]."""
        return float(np.linalg.norm(self.residual[:3]))

    @property
    def residual_moment(self) -> float:
        """Norm of the moment part of the residual [N m]."""
        return float(np.linalg.norm(self.residual[3:]))


def default_weight(lam: float = DEFAULT_LAMBDA, char_length: float = DEFAULT_CHAR_LENGTH) -> Array:
    """Diagonal of the default Lambda: ``lam * (1, 1, 1, 1/L_c^2, 1/L_c^2, 1/L_c^2)``."""
    m = lam / char_length**2
    return np.array([lam, lam, lam, m, m, m])


class TensionSolver:
    """Paper eq. 2 for ``num_wires`` wires, set up once, updated every tick.

    Args:
        num_wires: m, 1 to 16.
        f_min: lower tension bound [N], scalar or (m,).
        f_max: upper tension bound [N], scalar or (m,).
        weight: Lambda as a (6,) diagonal or a (6, 6) diagonal matrix; default
            :func:`default_weight`.
        eps: OSQP absolute and relative tolerance.
        max_iter: OSQP iteration cap.
        method: ``"osqp"`` (default, the reference) or ``"quadprog"``: the
            Goldfarb-Idnani dual active-set method on eq. 2 in its original
            dense form ``min f^T (I + W^T Lambda W) f - 2 w^T Lambda W f``.
            Both are exact (tests agree to 1e-9 N); quadprog is about 3x faster
            for m = 8 because OSQP must refactor its KKT matrix whenever W
            changes. If quadprog reports a numerical failure the tick falls
            back to OSQP (counted in :attr:`fallbacks`).

    Raises:
        ValueError: bad sizes, non-finite or inconsistent bounds, bad weight.
    """

    def __init__(
        self,
        num_wires: int,
        f_min: ArrayLike,
        f_max: ArrayLike,
        weight: ArrayLike | None = None,
        *,
        eps: float = 1e-7,
        max_iter: int = 4000,
        method: str = "osqp",
    ) -> None:
        if method not in ("osqp", "quadprog"):
            raise ValueError(f"method must be 'osqp' or 'quadprog', got {method!r}")
        if not isinstance(num_wires, int | np.integer) or not 1 <= num_wires <= 16:
            raise ValueError(f"num_wires must be an integer from 1 to 16, got {num_wires!r}")
        m = int(num_wires)
        self.num_wires = m
        self.f_min, self.f_max = self._bounds(f_min, f_max)
        self.weight = self._weight(weight)
        self._eps = eps
        self._max_iter = max_iter

        # x = [f (m); r (6)]; P = 2 diag(1..1, Lambda) (upper triangle, diagonal).
        self._P = sp.diags(np.concatenate([2.0 * np.ones(m), 2.0 * self.weight])).tocsc()
        # A = [[W, I6], [Im, 0]]: built with an all-ones W so its pattern is dense.
        top = sp.hstack([sp.csc_matrix(np.ones((6, m))), sp.identity(6, format="csc")])
        bottom = sp.hstack([sp.identity(m, format="csc"), sp.csc_matrix((m, 6))])
        A = sp.vstack([top, bottom]).tocsc()
        A.sort_indices()
        self._A = A
        # Positions of the W entries in A.data (column-major over the first m columns).
        idx = []
        for j in range(m):
            start, end = A.indptr[j], A.indptr[j + 1]
            rows = A.indices[start:end]
            for i in range(6):
                idx.append(start + int(np.nonzero(rows == i)[0][0]))
        self._w_idx = np.asarray(idx, dtype=np.int64)
        self._Ax = A.data.copy()
        self._l = np.concatenate([np.zeros(6), self.f_min])
        self._u = np.concatenate([np.zeros(6), self.f_max])
        self._q = np.zeros(m + 6)
        self._solver = osqp.OSQP()
        self._solver.setup(
            self._P,
            self._q,
            A,
            self._l,
            self._u,
            eps_abs=eps,
            eps_rel=eps,
            polishing=True,
            warm_starting=True,
            max_iter=max_iter,
            verbose=False,
            scaling=10,
            adaptive_rho=True,
        )
        self.method = method
        self.fallbacks = 0
        self._G = np.empty((m, m))
        self._C = np.hstack([np.eye(m), -np.eye(m)])
        self._b = np.concatenate([self.f_min, -self.f_max])
        self._saturation_bands()
        # Fast path: the compiled solver object (public API adds per-call
        # bookkeeping for derivatives that we do not use).
        self._core = getattr(self._solver, "_solver", None)

    # -- validation --------------------------------------------------------
    def _bounds(self, f_min: ArrayLike, f_max: ArrayLike) -> tuple[Array, Array]:
        m = self.num_wires
        lo = np.broadcast_to(np.asarray(f_min, dtype=float), (m,)).copy()
        hi = np.broadcast_to(np.asarray(f_max, dtype=float), (m,)).copy()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"tension bounds must be finite, got f_min={lo}, f_max={hi}")
        if np.any(lo < 0.0):
            raise ValueError(f"f_min must be >= 0 N (wires cannot push), got {lo}")
        if np.any(lo >= hi):
            i = int(np.argmax(lo >= hi))
            raise ValueError(
                f"f_min must be below f_max for every wire; wire {i}: "
                f"f_min={lo[i]} N, f_max={hi[i]} N"
            )
        return lo, hi

    @staticmethod
    def _weight(weight: ArrayLike | None) -> Array:
        if weight is None:
            return default_weight()
        w = np.asarray(weight, dtype=float)
        if w.shape == (6, 6):
            if np.any(np.abs(w - np.diag(np.diag(w))) > 0):
                raise ValueError("weight (Lambda) must be diagonal")
            w = np.diag(w).copy()
        if w.shape != (6,) or not np.all(np.isfinite(w)) or np.any(w <= 0.0):
            raise ValueError(
                f"weight (Lambda) must be 6 positive finite numbers (a diagonal), got {weight!r}"
            )
        return w

    def set_bounds(self, f_min: ArrayLike, f_max: ArrayLike) -> None:
        """Change the tension bounds (validated; OSQP keeps old data on bad input)."""
        self.f_min, self.f_max = self._bounds(f_min, f_max)
        self._l[6:] = self.f_min
        self._u[6:] = self.f_max
        self._b = np.concatenate([self.f_min, -self.f_max])
        self._saturation_bands()

    def _saturation_bands(self) -> None:
        tol = 1e-6 * np.maximum(1.0, self.f_max)
        self._low_at = self.f_min + tol
        self._high_at = self.f_max - tol

    # -- solve ---------------------------------------------------------------
    def solve(self, W: ArrayLike, wrench: ArrayLike) -> TensionSolution:
        """Tensions realising ``wrench`` as well as the bounds allow.

        Args:
            W: (6, m) wire matrix (:func:`cubix_mission.kinematics.wire_matrix`).
            wrench: (6,) desired wrench on the body [N, N m], world frame.

        Returns:
            :class:`TensionSolution`; an unreachable wrench is reported in its
            ``status`` and ``residual``, never raised.

        Raises:
            ValueError: wrong shapes or non-finite input.
            SolverError: OSQP failed numerically (infeasible / non-convex), which
                cannot happen for valid input.
        """
        m = self.num_wires
        W = np.asarray(W, dtype=float)
        w = np.asarray(wrench, dtype=float)
        if W.shape != (6, m):
            raise ValueError(f"W must have shape (6, {m}), got {W.shape}")
        if w.shape != (6,):
            raise ValueError(f"wrench must have shape (6,), got {w.shape}")
        if not (np.isfinite(W).all() and np.isfinite(w).all()):
            raise ValueError("W and wrench must be finite (got NaN or inf)")

        if self.method == "quadprog":
            sol = self._solve_quadprog(W, w)
            if sol is not None:
                return sol
        self._Ax[self._w_idx] = W.ravel(order="F")
        self._l[:6] = w
        self._u[:6] = w
        t0 = time.perf_counter()
        if self._core is not None:
            self._core.update_data_mat(P_x=None, P_i=None, A_x=self._Ax, A_i=None)
            self._core.update_data_vec(q=None, l=self._l, u=self._u)
            self._core.solve()
            info = self._core.info
            x = self._core.solution.x
            status_val, iters = info.status_val, info.iter
        else:  # pragma: no cover - public-API fallback
            self._solver.update(Ax=self._Ax, l=self._l, u=self._u)
            res = self._solver.solve(raise_error=False)
            x, status_val, iters = res.x, res.info.status_val, res.info.iter
        solve_time = time.perf_counter() - t0
        return self._solution(W, w, x, int(status_val), int(iters), solve_time)

    def _solve_quadprog(self, W: Array, w: Array) -> TensionSolution | None:
        import quadprog

        t0 = time.perf_counter()
        WL = W.T * self.weight
        G = self._G
        np.matmul(WL, W, out=G)
        G.flat[:: self.num_wires + 1] += 1.0
        try:
            x, _, _, (iters, _), _, _ = quadprog.solve_qp(G, WL @ w, self._C, self._b)
        except ValueError:
            self.fallbacks += 1
            return None
        solve_time = time.perf_counter() - t0
        return self._solution(W, w, x, int(osqp.SolverStatus.OSQP_SOLVED), int(iters), solve_time)

    def _solution(self, W, w, x, status_val, iters, solve_time) -> TensionSolution:
        S = osqp.SolverStatus
        if status_val in (
            S.OSQP_SOLVED,
            S.OSQP_SOLVED_INACCURATE,
            S.OSQP_MAX_ITER_REACHED,
            S.OSQP_TIME_LIMIT_REACHED,
        ):
            accurate = status_val == S.OSQP_SOLVED
        else:
            raise SolverError(
                f"OSQP failed with status {S(status_val).name} on a box-bounded QP; "
                f"W={W.tolist()}, wrench={w.tolist()}"
            )
        m = self.num_wires
        f = np.minimum(np.maximum(x[:m], self.f_min), self.f_max)
        achieved = W @ f
        residual = w - achieved
        low = f <= self._low_at
        high = f >= self._high_at
        rf, rm = residual[:3], residual[3:]
        if not accurate:
            status = TensionStatus.INACCURATE
        elif rf @ rf > RESIDUAL_FORCE_TOL**2 or rm @ rm > RESIDUAL_MOMENT_TOL**2:
            status = TensionStatus.UNREACHABLE
        else:
            status = TensionStatus.OPTIMAL
        return TensionSolution(f, achieved, residual, low, high, status, solve_time, iters)
