"""Static equilibrium of the suspended body against an independent solution.

The reference solves ``sum_i f_i(q) [s_i; r_i x s_i] + w_gravity(q) = 0`` for the
pose ``q = (p, rotation vector)`` with scipy, using the wire spring law
``f_i = EA / L0_i * max(L_i - L0_i, 0)`` written out here (scipy's Rotation for
the attitude); it shares no code with the simulator.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from cubix_mission.kinematics import wire_matrix
from cubix_mission.spatial import matrix_from_quat_xyzw
from sim import SimWorld
from sim.body import GRAVITY
from tests.sim.conftest import FRAME_CORNERS


def _equilibrium(robot, anchors, exits, L0, guess):
    EA = robot.wire.axial_stiffness
    weight = np.array([0.0, 0.0, -robot.mass * GRAVITY])

    def tensions(q):
        R = Rotation.from_rotvec(q[3:]).as_matrix()
        d = anchors - (q[:3] + exits @ R.T)
        L = np.linalg.norm(d, axis=1)
        return EA / L0 * np.maximum(L - L0, 0.0), d / L[:, None], exits @ R.T, R

    def residual(q):
        f, s, rho, R = tensions(q)
        force = (f[:, None] * s).sum(0) + weight
        moment = (f[:, None] * np.cross(rho, s)).sum(0) + np.cross(R @ robot.com_in_body, weight)
        return np.concatenate([force, moment * 10.0])

    sol = least_squares(residual, guess, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.max(np.abs(sol.fun)) < 1e-9
    return sol.x, tensions(sol.x)[0]


#: Off-centre, turned start: the equilibrium is tilted and all tensions differ.
START = (0.12, -0.07, 0.45)


def _settle(world, until):
    world.sleep_until(until)
    truth = world.truth()
    return truth


@pytest.mark.parametrize(
    ("num_wires", "start_rpy", "until"),
    [(8, (0.0, 0.0, 0.0), 3.0), (4, (0.05, -0.03, 0.2), 6.0)],
)
def test_hanging_body_settles_to_independent_equilibrium(
    robot, empty_env, num_wires, start_rpy, until
):
    """8 wires (lower ones tied 1 mm short, all taut) or 4 upper wires, all braked,
    released off-centre: the settled pose is within 1e-4 m / 1e-4 rad and the tensions
    within 0.5 % of the reference."""
    # Air damping is raised for the 4-wire case only to settle its lightly damped swing
    # modes quickly; it does not change the equilibrium.
    damping = {"aero_linear_damping": 30.0, "aero_angular_damping": 3.0} if num_wires == 4 else {}
    world = SimWorld(robot, empty_env, start_position=START, start_rpy=start_rpy, **damping)
    for i in range(num_wires):
        world.attach_wire(i, FRAME_CORNERS[i], slack=0.0 if i < 4 else -0.001)
    truth = _settle(world, until)

    L0 = np.array(truth["unstretched_lengths"][:num_wires])
    exits = robot.exit_points_in_body[:num_wires]
    guess = np.r_[START, Rotation.from_euler("xyz", start_rpy).as_rotvec()]
    q, f_ref = _equilibrium(robot, FRAME_CORNERS[:num_wires], exits, L0, guess)
    R = matrix_from_quat_xyzw(truth["quat_xyzw"])
    np.testing.assert_allclose(truth["position_in_world"], q[:3], atol=1e-4)
    attitude_error = Rotation.from_matrix(R.T @ Rotation.from_rotvec(q[3:]).as_matrix())
    assert np.linalg.norm(attitude_error.as_rotvec()) < 1e-4
    tensions = np.array(truth["tensions"][:num_wires])
    np.testing.assert_allclose(tensions, f_ref, rtol=5e-3)
    assert np.all(tensions > 1.0)

    # W (the controller's wire matrix) times the true tensions balances the weight.
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, truth["position_in_world"]
    W = wire_matrix(T, exits, FRAME_CORNERS[:num_wires])
    weight = np.array([0.0, 0.0, -robot.mass * GRAVITY])
    gravity_wrench = np.concatenate([weight, np.cross(R @ robot.com_in_body, weight)])
    residual = W @ tensions + gravity_wrench
    assert np.max(np.abs(residual[:3])) < 0.01 * robot.mass * GRAVITY * 0.01
    assert np.max(np.abs(residual[3:])) < 1e-3


def test_single_wire_hangs_the_com_below_the_exit_point(robot, empty_env):
    """Hanging from one corner wire (air damping raised to settle the swing), the
    body turns until the wire's line passes
    through the CoM (10 mm below the centre): the CoM's distance from the line
    anchor-exit is below 1e-5 m, while the centre's is clearly not zero."""
    world = SimWorld(
        robot, empty_env, start_position=(0.0, 0.0, 1.0), aero_linear_damping=20.0,
        aero_angular_damping=0.2,
    )  # fmt: skip
    anchor = np.array([0.13, 0.13, 1.6])
    world.attach_wire(0, anchor, slack=0.0)
    world.sleep_until(8.0)
    truth = world.truth()
    R = matrix_from_quat_xyzw(truth["quat_xyzw"])
    p = np.array(truth["position_in_world"])
    exit_point = np.array(truth["exit_points_in_world"][0])
    line = (anchor - exit_point) / np.linalg.norm(anchor - exit_point)

    def off_line(point):
        d = point - exit_point
        return np.linalg.norm(d - (d @ line) * line)

    assert abs(line[2]) == pytest.approx(1.0, abs=1e-9)  # the wire hangs plumb
    assert off_line(p + R @ robot.com_in_body) < 1e-5
    assert off_line(p) > 1e-3  # the centre is not on the line: the offset matters
    assert truth["tensions"][0] == pytest.approx(robot.mass * GRAVITY, rel=1e-4)
