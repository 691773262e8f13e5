"""Tension distribution side by side: the compiled active-set method (the default),
the configured OSQP setup, an exact dense QP (quadprog), and the closed-form /
improved closed-form methods of the cable-robot literature (Pott et al. 2009;
Pott 2013) as baselines, plus the capacity margin.

The closed-form methods solve a different problem, ``min ||f - f_m||`` subject to
``W f = w`` with ``f_m = (f_min + f_max) / 2`` (the improved method fixes the most
violating tension at its bound and repeats with the remaining wires), so their
tensions are reported as a difference to eq. 2's, next to whether they stay in
bounds and realise the wrench.
"""

from __future__ import annotations

import numpy as np

from benchmarks.timing import row, time_calls
from cubix_mission.feasibility import capacity_margin
from cubix_mission.kinematics import wire_matrix
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy, transform_from
from cubix_mission.tension import TensionSolver

F_MIN, F_MAX = 5.0, 180.0


def closed_form(W: np.ndarray, w: np.ndarray, lo: float = F_MIN, hi: float = F_MAX):
    """Pott's closed form: ``f = f_m + W^+ (w - W f_m)``."""
    f_m = np.full(W.shape[1], 0.5 * (lo + hi))
    return f_m + np.linalg.pinv(W) @ (w - W @ f_m)


def improved_closed_form(W: np.ndarray, w: np.ndarray, lo: float = F_MIN, hi: float = F_MAX):
    """Improved closed form: clamp the worst violator to its bound, re-solve the rest,
    while at least 6 wires remain free (None if it runs out of redundancy)."""
    m = W.shape[1]
    free = np.ones(m, dtype=bool)
    f = np.zeros(m)
    while True:
        fixed_wrench = W[:, ~free] @ f[~free]
        Wf = W[:, free]
        f_m = np.full(Wf.shape[1], 0.5 * (lo + hi))
        f_free = f_m + np.linalg.pinv(Wf) @ (w - fixed_wrench - Wf @ f_m)
        violation = np.maximum(lo - f_free, f_free - hi)
        if violation.max() <= 1e-9:
            f[free] = f_free
            return f
        if free.sum() <= 6:
            return None
        k = int(np.argmax(violation))
        index = np.flatnonzero(free)[k]
        f[index] = lo if f_free[k] < lo else hi
        free[index] = False


def _cases(n: int):
    robot = load_robot()
    layout = frame_8wire_layout()
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        z = 0.31 + 0.45 * k / max(n - 1, 1)
        T = transform_from(matrix_from_rpy([0, 0, 0.03 * np.sin(k / 300)]), [0, -0.1, z])
        W = wire_matrix(T, robot.exit_points_in_body, layout.anchors_in_world)
        w = np.array([0, 0, 5.5 * 9.80665, 0, 0, 0]) + rng.normal(0, 5, 6) * [
            1,
            1,
            1,
            0.1,
            0.1,
            0.1,
        ]
        out.append((W, w))
    return out


def run(quick: bool = False) -> list[dict]:
    n = 300 if quick else 2000
    cases = _cases(n)
    exact = TensionSolver(8, F_MIN, F_MAX, method="quadprog")
    reference = [exact.solve(W, w).tensions for W, w in cases]
    rows = []
    for method, goal in (("active_set", "<= 5 us"), ("osqp", "")):
        solver = TensionSolver(8, F_MIN, F_MAX, method=method)
        t = time_calls(lambda i, s=solver: s.solve(*cases[i % n]), n)
        diff = max(
            np.abs(solver.solve(W, w).tensions - f).max()
            for (W, w), f in zip(cases, reference, strict=True)
        )
        rows.append(row(f"tension_{method}_m8", t, goal, f"max |f - f_quadprog| {diff:.1e} N"))
    t = time_calls(lambda i: exact.solve(*cases[i % n]), n)
    rows.append(row("tension_quadprog_m8", t, "", "exact reference"))
    for name, method in (
        ("closed_form", closed_form),
        ("improved_closed_form", improved_closed_form),
    ):
        t = time_calls(lambda i, m=method: m(*cases[i % n]), n)
        diffs, in_bounds, realised, failed = [], 0, 0, 0
        for (W, w), f_ref in zip(cases, reference, strict=True):
            f = method(W, w)
            if f is None:
                failed += 1
                continue
            diffs.append(np.abs(f - f_ref).max())
            in_bounds += bool(np.all(f >= F_MIN - 1e-6) and np.all(f <= F_MAX + 1e-6))
            realised += bool(np.abs(W @ f - w).max() < 1e-6)
        note = (
            f"differs from eq. 2 by median {np.median(diffs):.1f} N; in bounds "
            f"{100 * in_bounds / n:.0f} %, wrench realised {100 * realised / n:.0f} %, "
            f"no solution {100 * failed / n:.0f} %"
        )
        rows.append(row(f"tension_{name}_m8", t, "", note))
    robot = load_robot()
    hw = np.array([10, 10, 10, 1, 1, 1.0])
    t = time_calls(
        lambda i: capacity_margin(cases[i % n][0], robot.f_min, robot.f_max, cases[i % n][1], hw),
        min(n, 500),
    )
    rows.append(row("capacity_margin_m8", t, "", "hyperplane shifting, 56 facet pairs"))
    return rows
