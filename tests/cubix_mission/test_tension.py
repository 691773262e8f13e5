"""Tension distribution (paper eq. 2): the compiled active-set method against quadprog
and OSQP (independent references) and an exact KKT solution."""

import numpy as np
import pytest
import quadprog
from numba import njit

from cubix_mission.kinematics import wire_matrix
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy, transform_from
from cubix_mission.tension import (
    STATUS_OPTIMAL,
    TensionSolver,
    TensionStatus,
    default_weight,
    qp_work_size,
    tension_qp_kernel,
)

ROBOT = load_robot()
LAYOUT = frame_8wire_layout()
F_MIN, F_MAX = 5.0, 180.0


def frame_W(rng):
    T = transform_from(
        matrix_from_rpy(rng.uniform(-0.15, 0.15, 3)),
        rng.uniform([-0.1, -0.2, 0.35], [0.1, 0.2, 0.7]),
    )
    return wire_matrix(T, ROBOT.exit_points_in_body, LAYOUT.anchors_in_world)


def exact_tensions(W, w, lam, lo=F_MIN, hi=F_MAX):
    """Reference: quadprog on eq. 2 in its original form, then the KKT system of
    its active set solved exactly (removes quadprog's own round-off)."""
    m = W.shape[1]
    L = np.diag(lam)
    G = 2 * (np.eye(m) + W.T @ L @ W)
    a = 2 * W.T @ L @ w
    C = np.hstack([np.eye(m), -np.eye(m)])
    b = np.concatenate([np.full(m, lo), np.full(m, -hi)])
    f = quadprog.solve_qp(G, a, C, b)[0]
    act_lo, act_hi = f <= lo + 1e-5, f >= hi - 1e-5
    free = ~(act_lo | act_hi)
    out = np.where(act_lo, lo, np.where(act_hi, hi, 0.0))
    H, g = G / 2, a / 2
    rhs = g - H[:, ~free] @ out[~free]
    out[free] = np.linalg.solve(H[np.ix_(free, free)], rhs[free])
    return out


@pytest.mark.parametrize("method", ["active_set", "osqp", "quadprog"])
@pytest.mark.parametrize("seed", range(40))
def test_matches_exact_solver(seed, method):
    rng = np.random.default_rng(seed)
    W = frame_W(rng)
    w = np.array([0, 0, 54.0, 0, 0, 0]) + rng.normal(0, 20, 6) * [1, 1, 1, 0.2, 0.2, 0.2]
    if seed % 4 == 0:
        w *= 6  # some unreachable wrenches, with saturated wires
    solver = TensionSolver(8, F_MIN, F_MAX, method=method)
    sol = solver.solve(W, w)
    ref = exact_tensions(W, w, default_weight())
    assert solver.fallbacks == 0
    np.testing.assert_allclose(sol.tensions, ref, atol=1e-3)
    assert np.all(sol.tensions >= F_MIN) and np.all(sol.tensions <= F_MAX)
    np.testing.assert_allclose(sol.achieved, W @ sol.tensions, atol=1e-12)
    np.testing.assert_allclose(sol.residual, w - W @ sol.tensions, atol=1e-12)


@pytest.mark.parametrize("method", ["active_set", "osqp", "quadprog"])
def test_reachable_wrench_has_negligible_residual(method):
    rng = np.random.default_rng(1)
    solver = TensionSolver(8, F_MIN, F_MAX, method=method)
    for _ in range(50):
        W = frame_W(rng)
        f0 = rng.uniform(20, 150, 8)
        sol = solver.solve(W, W @ f0)
        assert sol.status is TensionStatus.OPTIMAL
        assert np.linalg.norm(sol.residual[:3]) < 0.005  # N, 10x below the 0.05 N goal
        assert np.linalg.norm(sol.residual[3:]) < 0.0005  # N m


@pytest.mark.parametrize("method", ["active_set", "osqp", "quadprog"])
def test_unreachable_wrench_reports_instead_of_raising(method):
    rng = np.random.default_rng(2)
    W = frame_W(rng)
    solver = TensionSolver(8, F_MIN, F_MAX, method=method)
    sol = solver.solve(W, np.array([0, 0, 3000.0, 0, 0, 0]))  # 8 * 180 N cannot lift 3 kN
    assert sol.status is TensionStatus.UNREACHABLE
    assert sol.saturated_high.any()
    assert sol.residual[2] > 1000
    assert np.all(sol.tensions <= F_MAX + 1e-9)


def test_single_wire_is_solvable():
    W = np.array([[0, 0, 1.0, 0, 0, 0]]).T
    sol = TensionSolver(1, 0.0, 100.0).solve(W, np.array([0, 0, 40.0, 0, 0, 0]))
    assert sol.tensions[0] == pytest.approx(40.0, abs=1e-3)


def test_bad_inputs_raise_clearly():
    with pytest.raises(ValueError, match="f_min must be below f_max"):
        TensionSolver(8, 10.0, 5.0)
    with pytest.raises(ValueError, match="wires cannot push"):
        TensionSolver(8, -1.0, 5.0)
    with pytest.raises(ValueError, match="method must be 'active_set', 'osqp' or 'quadprog'"):
        TensionSolver(8, 1.0, 5.0, method="cvxpy")
    with pytest.raises(ValueError, match="active_set_max_iter must be a positive integer"):
        TensionSolver(8, 1.0, 5.0, active_set_max_iter=0)
    with pytest.raises(ValueError, match="1 to 16"):
        TensionSolver(0, 1.0, 5.0)
    with pytest.raises(ValueError, match="positive finite"):
        TensionSolver(8, 1.0, 5.0, weight=[1, 1, 1, 1, 1, -1])
    solver = TensionSolver(8, F_MIN, F_MAX)
    with pytest.raises(ValueError, match=r"shape \(6, 8\)"):
        solver.solve(np.zeros((6, 7)), np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        solver.solve(np.full((6, 8), np.nan), np.zeros(6))
    with pytest.raises(ValueError, match="W and wrench must be finite"):
        solver.solve(np.ones((6, 8)), np.array([0, 0, np.inf, 0, 0, 0]))
    with pytest.raises(ValueError, match="W and wrench must be finite"):
        TensionSolver(8, F_MIN, F_MAX, method="osqp").solve(np.full((6, 8), np.nan), np.zeros(6))
    with pytest.raises(ValueError, match="wrench must have shape"):
        solver.solve(np.zeros((6, 8)), np.zeros(5))
    with pytest.raises(ValueError, match="below f_max"):
        solver.set_bounds(200.0, 100.0)
    # a rejected update must not corrupt the next solve
    rng = np.random.default_rng(3)
    W = frame_W(rng)
    f0 = rng.uniform(20, 150, 8)
    assert solver.solve(W, W @ f0).status is TensionStatus.OPTIMAL


def test_both_methods_agree_along_a_path_and_after_bound_changes():
    rng = np.random.default_rng(9)
    a = TensionSolver(8, F_MIN, F_MAX, method="osqp")
    b = TensionSolver(8, F_MIN, F_MAX, method="quadprog")
    c = TensionSolver(8, F_MIN, F_MAX, method="active_set")
    for k in range(200):
        if k == 100:
            for solver in (a, b, c):
                solver.set_bounds(10.0, 120.0)
        W = frame_W(rng)
        w = np.array([0, 0, 54.0, 0, 0, 0]) + rng.normal(0, 30, 6) * [1, 1, 1, 0.2, 0.2, 0.2]
        sa, sb, sc = a.solve(W, w), b.solve(W, w), c.solve(W, w)
        np.testing.assert_allclose(sa.tensions, sb.tensions, atol=1e-3)
        np.testing.assert_allclose(sc.tensions, sb.tensions, atol=1e-6)
        assert sc.status is sb.status
        assert sc.tensions.min() >= c.f_min.min() - 1e-12
        # OSQP may stop at its iteration cap on an unreachable wrench (INACCURATE) where
        # the exact active-set method finishes; the tensions agree either way.
        assert sa.status is sb.status or sa.status is TensionStatus.INACCURATE
        assert sb.tensions.min() >= b.f_min.min() - 1e-9


# -- the compiled active-set method against quadprog and OSQP --------------------------------


def random_problems(rng, n, m):
    """``n`` wire matrices (n, 6, m) of ``m`` random wires (unit directions, lever arms up
    to 0.2 m) and wrenches: a third realisable (``W f0``, f0 inside the bounds), a third
    near the capacity, a third far beyond it."""
    s = rng.normal(size=(n, m, 3))
    s /= np.linalg.norm(s, axis=2, keepdims=True)
    rho = rng.uniform(-0.2, 0.2, size=(n, m, 3))
    W = np.concatenate([s, np.cross(rho, s)], axis=2).transpose(0, 2, 1).copy()
    f0 = rng.uniform(F_MIN, F_MAX, size=(n, m))
    w = np.einsum("nij,nj->ni", W, f0)
    kind = np.arange(n) % 3
    w[kind == 1] *= rng.uniform(1.0, 1.6, size=(int((kind == 1).sum()), 1))
    w[kind == 2] = rng.normal(0, 400, size=(int((kind == 2).sum()), 6))
    return W, w


@pytest.mark.parametrize("m", [4, 6, 8])
def test_active_set_matches_quadprog_and_osqp_on_random_problems(m):
    rng = np.random.default_rng(100 + m)
    n = 1800
    W, w = random_problems(rng, n, m)
    ours = TensionSolver(m, F_MIN, F_MAX)  # warm-started across unrelated problems
    exact = TensionSolver(m, F_MIN, F_MAX, method="quadprog")
    osqp_ = TensionSolver(m, F_MIN, F_MAX, method="osqp")
    statuses = set()
    for k in range(n):
        a, q = ours.solve(W[k], w[k]), exact.solve(W[k], w[k])
        assert a.solver == "active_set"
        np.testing.assert_allclose(a.tensions, q.tensions, atol=1e-6, rtol=0)
        assert a.status is q.status
        statuses.add(a.status)
        if k % 6 == 0:  # OSQP is ~20x slower: every sixth problem
            o = osqp_.solve(W[k], w[k])
            np.testing.assert_allclose(a.tensions, o.tensions, atol=1e-6, rtol=0)
            assert o.status is a.status or o.status is TensionStatus.INACCURATE
    assert ours.fallbacks == 0 and exact.fallbacks == 0
    assert statuses == {TensionStatus.OPTIMAL, TensionStatus.UNREACHABLE}


def test_active_set_tracks_sequences_whose_active_set_changes():
    """Along slowly varying problems the working set of the last tick is the warm start:
    wires reach and leave their bounds from one tick to the next."""
    rng = np.random.default_rng(7)
    ours = TensionSolver(8, F_MIN, F_MAX)
    exact = TensionSolver(8, F_MIN, F_MAX, method="quadprog")
    changes, previous = 0, None
    for _ in range(6):
        W0 = frame_W(rng)
        dW = rng.normal(0, 0.002, size=(6, 8))
        direction = rng.normal(size=6) * [1, 1, 1, 0.2, 0.2, 0.2]
        for k in range(400):
            # the wrench swings from inside the capacity to far beyond it and back
            amp = 400.0 * np.sin(np.pi * k / 200) ** 2
            W = W0 + dW * np.sin(k / 40)
            w = np.array([0, 0, 54.0, 0, 0, 0]) + amp * direction
            a, q = ours.solve(W, w), exact.solve(W, w)
            np.testing.assert_allclose(a.tensions, q.tensions, atol=1e-6, rtol=0)
            assert a.status is q.status
            active = np.concatenate([a.saturated_low, a.saturated_high])
            if previous is not None and (active != previous).any():
                changes += 1
            previous = active
    assert changes > 100
    assert ours.fallbacks == 0


def test_iteration_cap_falls_back_to_osqp_and_reports_it():
    rng = np.random.default_rng(11)
    W, w = random_problems(rng, 60, 8)
    capped = TensionSolver(8, F_MIN, F_MAX, active_set_max_iter=1)
    exact = TensionSolver(8, F_MIN, F_MAX, method="quadprog")
    solvers = []
    for k in range(60):
        a, q = capped.solve(W[k], w[k]), exact.solve(W[k], w[k])
        np.testing.assert_allclose(a.tensions, q.tensions, atol=1e-4, rtol=0)
        solvers.append(a.solver)
    assert capped.fallbacks == solvers.count("osqp") > 10
    assert "active_set" in solvers


@njit(cache=True)
def _solve_all(Ws, ws, qp_params, tensions, active, achieved, residual, flags, work, out):
    """A compiled caller of the kernel (the batched loop's situation)."""
    for k in range(Ws.shape[0]):
        status, _ = tension_qp_kernel(
            Ws[k], ws[k], qp_params, tensions, active, achieved, residual, flags, work
        )
        out[k] = tensions
        if status != STATUS_OPTIMAL:
            return k
    return Ws.shape[0]


def test_kernel_is_callable_from_compiled_code():
    """The contract of the batched loop: an @njit caller passes arrays only."""
    rng = np.random.default_rng(5)
    W, _ = random_problems(rng, 50, 8)
    w = np.einsum("nij,nj->ni", W, rng.uniform(20, 150, size=(50, 8)))
    ref = TensionSolver(8, F_MIN, F_MAX)
    out = np.zeros((50, 8))
    args = (ref.qp_params.copy(), np.zeros(8), np.zeros(8), np.zeros(6), np.zeros(6))
    done = _solve_all(W, w, *args, np.zeros((2, 8), np.bool_), np.zeros(qp_work_size(8)), out)
    assert done == 50
    for k in range(50):
        np.testing.assert_allclose(out[k], ref.solve(W[k], w[k]).tensions, atol=1e-9)


def test_any_warm_start_gives_the_optimum():
    """The kernel accepts any warm start (tensions outside the bounds, any working set)."""
    rng = np.random.default_rng(21)
    W, w = random_problems(rng, 300, 8)
    exact = TensionSolver(8, F_MIN, F_MAX, method="quadprog")
    qp_params = TensionSolver(8, F_MIN, F_MAX).qp_params
    f, achieved, residual = np.empty(8), np.empty(6), np.empty(6)
    flags, work = np.empty((2, 8), np.bool_), np.empty(qp_work_size(8))
    for k in range(300):
        f[:] = rng.uniform(-100, 300, 8)
        active = rng.integers(-1, 2, 8).astype(float)
        status, _ = tension_qp_kernel(
            W[k], w[k], qp_params, f, active, achieved, residual, flags, work
        )
        ref = exact.solve(W[k], w[k])
        np.testing.assert_allclose(f, ref.tensions, atol=1e-6, rtol=0)
        assert status == ("optimal", "unreachable").index(ref.status.value)
        np.testing.assert_array_equal(flags[1], ref.saturated_high)
