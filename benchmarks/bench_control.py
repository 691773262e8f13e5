"""Controller step and tension solve along a moving path (m = 8 and m = 4), for the
compiled active-set QP (the fused kernel, default) and the OSQP / quadprog options.

The tension solve is timed through ``TensionSolver.solve`` on the wrenches and wire
matrices the controller produced along the path, one solver per method, so the warm
start sees the same tick-to-tick changes as in the loop. Each row's note gives the
ratio to OSQP measured in the same run (the machine may be shared).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from benchmarks.timing import row, time_calls
from cubix_mission.control import PoseController
from cubix_mission.interfaces import RobotState
from cubix_mission.kinematics import WireLayout
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy, quat_xyzw_from_matrix
from cubix_mission.tension import TensionSolver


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
    return step, solve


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
        for solver, (step, solve) in res.items():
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
            goal_solve = "<= 5 us median" if m == 8 and not suffix else ""
            ratio = np.median(solve) / base_solve
            rows.append(
                row(
                    f"tension_solve_{solver}_m{m}",
                    solve,
                    goal_solve,
                    f"{_NOTES[solver]}; {ratio:.2f} x OSQP",
                )
            )
    return rows
