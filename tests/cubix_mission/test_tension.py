"""Tension distribution (paper eq. 2) against an exact QP solution."""

import numpy as np
import pytest
import quadprog

from cubix_mission.kinematics import wire_matrix
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy, transform_from
from cubix_mission.tension import TensionSolver, TensionStatus, default_weight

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


@pytest.mark.parametrize("method", ["osqp", "quadprog"])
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


@pytest.mark.parametrize("method", ["osqp", "quadprog"])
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


@pytest.mark.parametrize("method", ["osqp", "quadprog"])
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
    with pytest.raises(ValueError, match="method must be"):
        TensionSolver(8, 1.0, 5.0, method="cvxpy")
    with pytest.raises(ValueError, match="1 to 16"):
        TensionSolver(0, 1.0, 5.0)
    with pytest.raises(ValueError, match="positive finite"):
        TensionSolver(8, 1.0, 5.0, weight=[1, 1, 1, 1, 1, -1])
    solver = TensionSolver(8, F_MIN, F_MAX)
    with pytest.raises(ValueError, match=r"shape \(6, 8\)"):
        solver.solve(np.zeros((6, 7)), np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        solver.solve(np.full((6, 8), np.nan), np.zeros(6))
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
    for k in range(200):
        if k == 100:
            a.set_bounds(10.0, 120.0)
            b.set_bounds(10.0, 120.0)
        W = frame_W(rng)
        w = np.array([0, 0, 54.0, 0, 0, 0]) + rng.normal(0, 30, 6) * [1, 1, 1, 0.2, 0.2, 0.2]
        sa, sb = a.solve(W, w), b.solve(W, w)
        np.testing.assert_allclose(sa.tensions, sb.tensions, atol=1e-3)
        # OSQP may stop at its iteration cap on an unreachable wrench (INACCURATE) where
        # the exact active-set method finishes; the tensions agree either way.
        assert sa.status is sb.status or sa.status is TensionStatus.INACCURATE
        assert sb.tensions.min() >= b.f_min.min() - 1e-9
