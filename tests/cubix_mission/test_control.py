"""Pose controller: gravity compensation, PID sign, anti-windup, currents."""

from types import SimpleNamespace

import numpy as np
import pytest

from cubix_mission.control import DirectTensionController, PidGains, PoseController
from cubix_mission.dynamics import GRAVITY, BodyModel
from cubix_mission.interfaces import RobotState, WinchMode
from cubix_mission.kinematics import wire_matrix
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy, quat_xyzw_from_matrix, transform_from
from cubix_mission.winch import WinchCompensator, current_from_tension, tension_from_current

ROBOT = load_robot()
LAYOUT = frame_8wire_layout()


def state_at(position, rpy=(0, 0, 0), v=(0, 0, 0), w=(0, 0, 0), speeds=None):
    R = matrix_from_rpy(rpy)
    return RobotState(
        t=0.0,
        position_in_world=np.asarray(position, float),
        quat_xyzw=quat_xyzw_from_matrix(R),
        linear_velocity_in_world=np.asarray(v, float),
        angular_velocity_in_world=np.asarray(w, float),
        wire_lengths=np.zeros(8),
        wire_speeds=np.zeros(8) if speeds is None else speeds,
        winch_currents=np.zeros(8),
    )


def ref_at(position, rpy=(0, 0, 0)):
    z = np.zeros(3)
    return SimpleNamespace(
        position=np.asarray(position, float),
        rotation=matrix_from_rpy(rpy),
        linear_velocity=z,
        angular_velocity=z,
        linear_acceleration=z,
        angular_acceleration=z,
    )


@pytest.mark.parametrize("seed", range(10))
def test_gravity_wrench_in_world_matches_independent_expression(seed):
    rng = np.random.default_rng(seed)
    R = matrix_from_rpy(rng.uniform(-np.pi, np.pi, 3))
    body = BodyModel(ROBOT)
    w = body.gravity_wrench(R, rng.normal(size=3))
    weight = ROBOT.mass * GRAVITY * np.array([0, 0, 1.0])
    com_world = R @ ROBOT.com_in_body
    np.testing.assert_allclose(w[:3], weight, atol=1e-9)
    np.testing.assert_allclose(w[3:], np.cross(com_world, weight), atol=1e-9)


def test_com_offset_torque_appears_when_tilted_and_payload_adds_weight():
    body = BodyModel(ROBOT)
    level = body.gravity_wrench(np.eye(3), np.zeros(3))
    assert np.allclose(level[3:], 0, atol=1e-12)  # CoM straight below the centre
    tilted = body.gravity_wrench(matrix_from_rpy([0.3, 0, 0]), np.zeros(3))
    # Rolled by +0.3 rad the CoM (below the centre) swings to +y; holding it needs a moment
    # about +x of m g |c| sin(0.3).
    assert tilted[3] == pytest.approx(ROBOT.mass * GRAVITY * 0.01 * np.sin(0.3), rel=1e-9)
    body.set_payload(1.0, np.array([0.05, 0, -0.23]), np.eye(3) * 1e-3)
    w = body.gravity_wrench(np.eye(3), np.zeros(3))
    assert w[2] == pytest.approx((ROBOT.mass + 1.0) * GRAVITY)
    assert w[4] == pytest.approx(-1.0 * GRAVITY * 0.05)  # c x F: (0.05,0,.) x (0,0,mg) -> -y


@pytest.mark.parametrize("seed", range(8))
def test_solved_tensions_balance_gravity_at_random_orientations(seed):
    rng = np.random.default_rng(50 + seed)
    rpy = rng.uniform(-0.15, 0.15, 3)
    p = rng.uniform([-0.05, -0.15, 0.35], [0.05, 0.15, 0.7])
    ctrl = PoseController(ROBOT, LAYOUT, feedforward=False)
    ctrl.step(state_at(p, rpy), ref_at(p, rpy))  # zero error: w_ref = w_g
    sol = ctrl.output.tension
    W = wire_matrix(
        transform_from(matrix_from_rpy(rpy), p), ROBOT.exit_points_in_body, LAYOUT.anchors_in_world
    )
    weight = ROBOT.mass * GRAVITY * np.array([0, 0, 1.0])
    expected = np.concatenate([weight, np.cross(matrix_from_rpy(rpy) @ ROBOT.com_in_body, weight)])
    np.testing.assert_allclose(W @ sol.tensions, expected, atol=0.01)


def test_pid_restores_position_and_orientation():
    ctrl = PoseController(ROBOT, LAYOUT, feedforward=False)
    p0 = np.array([0.0, 0.0, 0.5])
    ctrl.step(state_at(p0 + [0.01, -0.02, 0.005]), ref_at(p0))
    fb = ctrl.output.feedback
    assert fb[0] < 0 and fb[1] > 0 and fb[2] < 0
    ctrl.reset()
    ctrl.step(state_at(p0, rpy=(0, 0, 0.05)), ref_at(p0))
    assert ctrl.output.feedback[5] < 0  # yawed +z: restoring moment about -z
    ctrl.reset()
    ctrl.step(state_at(p0, w=(0.2, 0, 0)), ref_at(p0))
    assert ctrl.output.feedback[3] < 0  # damping opposes the rotation
    np.testing.assert_allclose(ctrl.output.feedback[3], -ctrl.gains.kd_rot * 0.2)


def test_integral_accumulates_then_holds_while_saturated():
    gains = PidGains(ki=1000.0, integral_limit=1.0)
    ctrl = PoseController(ROBOT, LAYOUT, gains=gains, rate_hz=1000.0, feedforward=False)
    p0 = np.array([0.0, 0.0, 0.5])
    for _ in range(100):
        ctrl.step(state_at(p0 + [0.001, 0, 0]), ref_at(p0))
    assert ctrl.integral[0] == pytest.approx(-0.001 * 0.1, rel=1e-6)
    # A 0.5 m error needs far more than 180 N per wire: saturation, integration stops.
    before = ctrl.integral.copy()
    for _ in range(50):
        ctrl.step(state_at(p0 + [0.0, 0, -0.45]), ref_at(p0 + [0.0, 0, 0.2]))
        assert not ctrl.output.integrating
    np.testing.assert_array_equal(ctrl.integral, before)


def test_paper_current_for_180_newton_and_clamping():
    w = ROBOT.winch
    expected = (
        w.drum_radius
        / (w.efficiency_pulley * w.efficiency_gear * w.gear_ratio * w.torque_constant)
        * 180.0
    )
    assert expected == pytest.approx(0.008 / (0.95 * 0.75 * 53 * 0.014) * 180)
    assert current_from_tension(w, 180.0) == pytest.approx(expected)
    assert tension_from_current(w, expected) == pytest.approx(180.0)
    comp = WinchCompensator(w, 3, friction=False)
    i = comp.currents_from(np.array([180.0, 250.0, -300.0]))
    np.testing.assert_allclose(i, [expected, w.current_limit, -w.current_limit])
    assert comp.clamped.tolist() == [False, True, True]


def test_compensation_signs():
    w = ROBOT.winch
    comp = WinchCompensator(w, 3)
    f = comp.compensate(np.full(3, 50.0), np.array([-0.1, 0.0, 0.1]), np.array([0.0, 0.0, 0.0]))
    # winding in (length shrinking): the motor must also overcome friction
    assert f[0] == pytest.approx(50 + w.friction_coulomb * np.tanh(20) + w.friction_viscous * 0.1)
    assert f[1] == pytest.approx(50.0)
    assert f[2] < 50.0
    f = comp.compensate(np.full(3, 50.0), np.zeros(3), np.array([-1.0, 0.0, 1.0]))
    # accelerating the drum to wind in needs more pull: + m_eq * 1 m/s^2
    assert f[0] == pytest.approx(50 + w.inertia_at_wire)
    assert f[2] == pytest.approx(50 - w.inertia_at_wire)


def test_command_covers_all_winches_and_direct_tension():
    layout = frame_8wire_layout()
    sub = type(layout)((1, 3, 5, 7), layout.anchors_in_world[[1, 3, 5, 7]])
    ctrl = DirectTensionController(ROBOT, sub)
    cmd = ctrl.step(state_at([0, 0, 0.5]), [10.0, 20.0, 500.0, 0.0])
    assert cmd.modes.tolist() == [int(WinchMode.BRAKE), int(WinchMode.CURRENT)] * 4
    # clipped to [f_min, f_max] before conversion, at rest no friction term
    np.testing.assert_allclose(
        cmd.currents[[1, 3, 5, 7]], current_from_tension(ROBOT.winch, [10, 20, 180, 5])
    )
    with pytest.raises(ValueError, match="4 finite numbers"):
        ctrl.step(state_at([0, 0, 0.5]), [1.0, 2.0])
    with pytest.raises(ValueError, match="rate_hz"):
        PoseController(ROBOT, layout, rate_hz=0)
    with pytest.raises(ValueError, match="kp"):
        PoseController(ROBOT, layout, gains=PidGains(kp=-1))
