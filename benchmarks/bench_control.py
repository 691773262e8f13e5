"""Controller step and tension solve along a moving path (m = 8 and m = 4), for the
compiled active-set QP (the fused kernel, default) and the OSQP / quadprog options.

The tension solve is timed through ``TensionSolver.solve`` on the wrenches and wire
matrices the controller produced along the path, one solver per method, so the warm
start sees the same tick-to-tick changes as in the loop. Each row's note gives the
ratio to OSQP measured in the same run (the machine may be shared).

``TensionSolver.solve`` is the Python API: it checks shapes, allocates the solution's
arrays and dispatches into numba (most of the call: 7-10 us of 9-12 us measured). The
1 kHz loop does none of that: the fused controller kernel calls the QP kernel from
compiled code. So the
compiled QP is also timed as the loop runs it (``tension_solve_active_set_m8_kernel``):
the same warm-started sequence of QPs solved by a compiled loop over batches of
:data:`BATCH` consecutive ticks, each batch timed from Python and divided by its size
(a clock call per solve would cost more than the solve); the row's samples are those
per-solve means.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numba
import numpy as np

from benchmarks.timing import row, time_calls
from cubix_mission.control import PoseController
from cubix_mission.interfaces import RobotState
from cubix_mission.kinematics import WireLayout
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy, quat_xyzw_from_matrix
from cubix_mission.tension import TensionSolver
from cubix_mission.tension_qp import tension_qp_kernel

#: consecutive QPs per timed batch of the in-kernel timing
BATCH = 20


def _path(n: int):
    """A vertical 0.45 m lift with a slow yaw wobble, sampled at 1 kHz."""
    t = np.arange(n) * 1e-3
    s = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / max(t[-1], 1e-9), 0, 1))
    z = 0.31 + 0.45 * s
    yaw = 0.03 * np.sin(2 * np.pi * 0.5 * t)
    return z, yaw


def _bench(layout: WireLayout, n: int, solver: str) -> tuple[np.ndarray, np.ndarray]:
    robot = load_robot()
    ctrl = PoseController(robot, layout, tension_solver=solver)
    z, yaw = _path(n)
    zero = np.zeros(3)
    states, refs = [], []
    rng = np.random.default_rng(0)
    for k in range(n):
        R = matrix_from_rpy([0, 0, yaw[k]])
        p = np.array([0.0, -0.1, z[k]])
        states.append(
            RobotState(
                t=k * 1e-3,
                position_in_world=p + rng.normal(0, 1e-3, 3),
                quat_xyzw=quat_xyzw_from_matrix(R),
                linear_velocity_in_world=rng.normal(0, 1e-2, 3),
                angular_velocity_in_world=rng.normal(0, 1e-2, 3),
                wire_lengths=np.ones(8),
                wire_speeds=rng.normal(0, 0.05, 8),
                winch_currents=np.zeros(8),
            )
        )
        refs.append(
            SimpleNamespace(
                position=p,
                rotation=R,
                linear_velocity=zero,
                angular_velocity=zero,
                linear_acceleration=zero,
                angular_acceleration=zero,
            )
        )
    step = time_calls(lambda i: ctrl.step(states[i % n], refs[i % n]), n)
    wrenches = []
    for k in range(n):
        ctrl.step(states[k], refs[k])
        wrenches.append((ctrl.wire_matrix.copy(), ctrl.output.reference.copy()))
    tension = TensionSolver(layout.num_wires, robot.f_min, robot.f_max, method=solver)
    solve = time_calls(lambda i: tension.solve(*wrenches[i % n]), n)
    if solver == "active_set":
        return step, solve, _in_kernel(robot, layout, wrenches)
    return step, solve, None


@numba.njit(cache=False)
def _solve_batch(Ws, ws, start, count, params, tensions, active, achieved, residual, flags, work):
    worst = 0
    for k in range(start, start + count):
        status, _ = tension_qp_kernel(
            Ws[k], ws[k], params, tensions, active, achieved, residual, flags, work
        )
        worst = max(worst, status)
    return worst


def _in_kernel(robot, layout: WireLayout, wrenches: list) -> np.ndarray:
    """Per-solve means [us] of batches of :data:`BATCH` consecutive QPs, solved by a
    compiled loop with the solver's own warm-start arrays (module docstring)."""
    m = layout.num_wires
    tension = TensionSolver(m, robot.f_min, robot.f_max, method="active_set")
    Ws = np.ascontiguousarray([W for W, _ in wrenches])
    ws = np.ascontiguousarray([w for _, w in wrenches])
    arrays = (
        tension.qp_params, tension.warm_tensions, tension.warm_active, np.empty(6),
        np.empty(6), np.empty((2, m), dtype=np.bool_), tension.work,
    )  # fmt: skip
    _solve_batch(Ws, ws, 0, BATCH, *arrays)  # compile and warm up
    out = []
    clock = time.perf_counter_ns
    for start in range(0, len(Ws) - BATCH + 1, BATCH):
        t0 = clock()
        worst = _solve_batch(Ws, ws, start, BATCH, *arrays)
        out.append((clock() - t0) * 1e-3 / BATCH)
        if worst >= 3:  # STATUS_FAILED or worse: not a solve this row may time
            raise RuntimeError(f"the compiled QP failed on ticks {start}..{start + BATCH}")
    return np.array(out)


_NOTES = {
    "active_set": "compiled primal active set, warm-started",
    "osqp": "OSQP, polished, warm-started",
    "quadprog": "quadprog, dual active set",
}


def run(quick: bool = False) -> list[dict]:
    n = 500 if quick else 4000
    layout = frame_8wire_layout()
    four = WireLayout((0, 1, 2, 3), layout.anchors_in_world[:4])
    rows = []
    for lay, label in ((layout, "frame layout, lift path"), (four, "4 wires")):
        m = lay.num_wires
        res = {s: _bench(lay, n, s) for s in ("active_set", "osqp", "quadprog")}
        base_step = np.median(res["osqp"][0])
        base_solve = np.median(res["osqp"][1])
        for solver, (step, solve, kernel) in res.items():
            suffix = "" if solver == "active_set" else f"_{solver}"
            goal_step = "<= 30 us median, <= 80 us p99" if m == 8 and not suffix else ""
            ratio = np.median(step) / base_step
            rows.append(
                row(
                    f"controller_step_m{m}{suffix}",
                    step,
                    goal_step,
                    f"{label}, {solver}; {ratio:.2f} x OSQP step",
                )
            )
            ratio = np.median(solve) / base_solve
            api = "; the Python API call (checks, allocation, dispatch)" if not suffix else ""
            rows.append(
                row(
                    f"tension_solve_{solver}_m{m}",
                    solve,
                    "",
                    f"{_NOTES[solver]}; {ratio:.2f} x OSQP{api}",
                )
            )
            if kernel is not None:
                rows.append(
                    row(
                        f"tension_solve_{solver}_m{m}_kernel",
                        kernel,
                        "<= 5 us median" if m == 8 else "",
                        f"{_NOTES[solver]}, as the 1 kHz loop calls it (compiled caller; "
                        f"per-solve means of {BATCH}-tick batches); "
                        f"{np.median(kernel) / base_solve:.2f} x OSQP",
                    )
                )
    return rows
