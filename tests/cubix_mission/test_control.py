"""Pose controller: gravity compensation, PID sign, anti-windup, currents; the fused
compiled kernel against an independent composition of the reference implementations."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import quadprog
from numba import njit

from cubix_mission import control_kernels as ck
from cubix_mission.control import DirectTensionController, PidGains, PoseController
from cubix_mission.control_kernels import log_so3_kernel, pose_control_kernel
from cubix_mission.dynamics import GRAVITY, BodyModel
from cubix_mission.interfaces import RobotState, WinchCommand, WinchMode
from cubix_mission.kinematics import wire_lengths, wire_matrix
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import (
    exp_so3,
    log_so3,
    matrix_from_quat_xyzw,
    matrix_from_rpy,
    quat_xyzw_from_matrix,
    transform_from,
)
from cubix_mission.tension import TensionStatus
from cubix_mission.winch import WinchCompensator, current_from_tension, tension_from_current

#: the shipped robot with its gear as efficient both ways: these compositions are eq. 3's
#: (the back-drive gain, by reference or target direction, is tested in test_drum_law.py)
_SHIPPED = load_robot()
ROBOT = _SHIPPED.with_overrides(winch=replace(_SHIPPED.winch, efficiency_backdrive=0.0))
#: every wire paid out: the bare drum, where eq. 3 has the description's 8 mm radius (the
#: layered drum's law, which scales it with the wound wire, is tested in test_drum_law.py)
BARE_DRUM = np.full(8, ROBOT.winch.wire_capacity)
LAYOUT = frame_8wire_layout()


def state_at(position, rpy=(0, 0, 0), v=(0, 0, 0), w=(0, 0, 0), speeds=None):
    R = matrix_from_rpy(rpy)
    return RobotState(
        t=0.0,
        position_in_world=np.asarray(position, float),
        quat_xyzw=quat_xyzw_from_matrix(R),
        linear_velocity_in_world=np.asarray(v, float),
        angular_velocity_in_world=np.asarray(w, float),
        wire_lengths=BARE_DRUM.copy(),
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


# -- the fused kernel against an independent composition -------------------------------------


def reference_tensions(W, w, weight, lo, hi):
    """Eq. 2 by quadprog (an independent QP solver)."""
    m = W.shape[1]
    G = np.eye(m) + (W.T * weight) @ W
    C = np.hstack([np.eye(m), -np.eye(m)])
    b = np.concatenate([np.full(m, lo), np.full(m, -hi)])
    return quadprog.solve_qp(G, (W.T * weight) @ w, C, b)[0].clip(lo, hi)


def random_tick(rng, scale=1.0):
    R = matrix_from_rpy(rng.uniform(-0.15, 0.15, 3))
    p = rng.uniform([-0.1, -0.15, 0.35], [0.1, 0.15, 0.7])
    state = RobotState(
        t=0.0,
        position_in_world=p,
        quat_xyzw=quat_xyzw_from_matrix(R) * rng.uniform(0.5, 2.0),  # normalised inside
        linear_velocity_in_world=rng.normal(0, 0.1, 3),
        angular_velocity_in_world=rng.normal(0, 0.3, 3),
        wire_lengths=BARE_DRUM.copy(),
        wire_speeds=rng.normal(0, 0.1, 8),
        winch_currents=np.zeros(8),
    )
    ref = SimpleNamespace(
        position=p + rng.normal(0, 0.005 * scale, 3),
        rotation=exp_so3(rng.normal(0, 0.02 * scale, 3)) @ R,
        linear_velocity=rng.normal(0, 0.1, 3),
        angular_velocity=rng.normal(0, 0.3, 3),
        linear_acceleration=rng.normal(0, 0.5, 3),
        angular_acceleration=rng.normal(0, 1.0, 3),
    )
    return state, ref


def expected_tick(ctrl, body, state, ref, integral):
    """The pose tick composed from the references: spatial.log_so3, pinocchio gravity and
    spatial inertia (BodyModel), kinematics.wire_matrix, finite differences of
    kinematics.wire_lengths for the wire rates, quadprog for eq. 2, eq. 3 from the winch
    parameters."""
    g, wp, layout = ctrl.gains, ROBOT.winch, ctrl.layout
    R = matrix_from_quat_xyzw(state.quat_xyzw)
    p = state.position_in_world
    e = np.concatenate([ref.position - p, log_so3(ref.rotation @ R.T)])
    ev = np.concatenate(
        [
            ref.linear_velocity - state.linear_velocity_in_world,
            ref.angular_velocity - state.angular_velocity_in_world,
        ]
    )
    acc = np.concatenate([ref.linear_acceleration, ref.angular_acceleration])
    kp = np.array([g.kp] * 3 + [g.kp_rot] * 3)
    ki = np.array([g.ki] * 3 + [g.ki_rot] * 3)
    kd = np.array([g.kd] * 3 + [g.kd_rot] * 3)
    fb = kp * e + ki * integral + kd * ev + body.spatial_inertia_in_world(R) @ acc
    gravity = body.gravity_wrench(R, p)
    w_ref = fb + gravity
    b = layout.exit_points(ROBOT.exit_points_in_body)
    a = layout.anchors_in_world
    W = wire_matrix(transform_from(R, p), b, a)

    def lengths(t):
        Rt = exp_so3(ref.angular_velocity * t + 0.5 * ref.angular_acceleration * t * t) @ R
        pt = p + ref.linear_velocity * t + 0.5 * ref.linear_acceleration * t * t
        return wire_lengths(transform_from(Rt, pt), b, a)

    h = 1e-4
    lm, l0, lp = lengths(-h), lengths(0.0), lengths(h)
    ldot, ldd = (lp - lm) / (2 * h), (lp - 2 * l0 + lm) / (h * h)
    f = reference_tensions(W, w_ref, ctrl.solver.weight, ctrl.f_min, ctrl.f_max)
    v = state.wire_speeds[list(layout.winches)]
    f_final = (
        f
        - wp.inertia_at_wire * ldd
        - wp.friction_coulomb * np.tanh(v / 0.005)
        - wp.friction_viscous * v
        + g.wire_damping * (v - ldot)
    )
    amps = wp.drum_radius / (
        wp.efficiency_pulley * wp.efficiency_gear * wp.gear_ratio * wp.torque_constant
    )
    raw = amps * f_final
    clamped = np.abs(raw) > wp.current_limit
    currents = raw.clip(-wp.current_limit, wp.current_limit)
    residual = w_ref - W @ f
    optimal = np.linalg.norm(residual[:3]) <= 0.05 and np.linalg.norm(residual[3:]) <= 0.005
    integrating = optimal and not (f >= ctrl.f_max - 1e-6 * ctrl.f_max).any() and not clamped.any()
    lim = np.array([g.integral_limit] * 3 + [g.integral_limit_rot] * 3)
    new_integral = np.clip(integral + e * ctrl.dt, -lim, lim) if integrating else integral
    return SimpleNamespace(
        e=e, fb=fb, gravity=gravity, w_ref=w_ref, W=W, ldot=ldot, ldd=ldd, f=f,
        f_final=f_final, currents=currents, clamped=clamped, optimal=optimal,
        integrating=integrating, integral=new_integral, residual=residual,
    )  # fmt: skip


def check_tick(ctrl, body, state, ref, scale_ok=True):
    before = ctrl.integral.copy()
    exp = expected_tick(ctrl, body, state, ref, before)
    cmd = ctrl.step(state, ref)
    out = ctrl.output
    W_out = ctrl.kernel_arrays[5]
    np.testing.assert_allclose(out.error, exp.e, atol=1e-12)
    np.testing.assert_allclose(out.gravity, exp.gravity, atol=1e-9)
    np.testing.assert_allclose(out.feedback, exp.fb, atol=1e-9)
    np.testing.assert_allclose(out.reference, exp.w_ref, atol=1e-9)
    np.testing.assert_allclose(ctrl.wire_matrix, exp.W, atol=1e-12)
    np.testing.assert_allclose(W_out[ck.W_RATE_REF], exp.ldot, atol=1e-7)
    np.testing.assert_allclose(W_out[ck.W_ACCELERATION_REF], exp.ldd, atol=2e-5)
    np.testing.assert_allclose(out.tension_reference, exp.f, atol=1e-6, rtol=0)
    np.testing.assert_allclose(out.tension.residual, exp.residual, atol=1e-5)
    np.testing.assert_allclose(out.tension_final, exp.f_final, atol=1e-3)
    np.testing.assert_allclose(out.currents, exp.currents, atol=1e-5)
    np.testing.assert_array_equal(out.clamped, exp.clamped)
    assert (out.tension.status is TensionStatus.OPTIMAL) == exp.optimal
    assert out.integrating == exp.integrating
    np.testing.assert_allclose(ctrl.integral, exp.integral, atol=1e-12)
    np.testing.assert_allclose(cmd.currents[list(ctrl.layout.winches)], exp.currents, atol=1e-5)
    return exp


@pytest.mark.parametrize("solver", ["active_set", "osqp", "quadprog"])
def test_kernel_matches_independent_composition(solver):
    rng = np.random.default_rng(77)
    ctrl = PoseController(ROBOT, LAYOUT, tension_solver=solver)
    body = BodyModel(ROBOT)
    integrated = saturated = 0
    for k in range(120):
        if k == 60:  # a hooked payload changes mass, CoM and inertia
            ctrl.set_payload(1.0, np.array([0.02, -0.01, -0.23]), np.eye(3) * 2e-3)
            body.set_payload(1.0, np.array([0.02, -0.01, -0.23]), np.eye(3) * 2e-3)
        state, ref = random_tick(rng, scale=30.0 if k % 5 == 4 else 1.0)
        exp = check_tick(ctrl, body, state, ref)
        integrated += exp.integrating
        saturated += not exp.optimal or exp.clamped.any()
    assert integrated > 30 and saturated > 5  # both branches of the anti-windup seen


def test_four_wire_layout_and_the_fallback_to_osqp():
    rng = np.random.default_rng(78)
    sub = type(LAYOUT)((0, 2, 5, 7), LAYOUT.anchors_in_world[[0, 2, 5, 7]])
    for layout in (sub, LAYOUT):
        ctrl = PoseController(ROBOT, layout)
        ctrl.kernel_arrays[0][ck.P_QP_MAX_ITER] = 1  # most ticks cannot finish: OSQP takes over
        body = BodyModel(ROBOT)
        solvers = []
        for _ in range(40):
            state, ref = random_tick(rng)
            check_tick(ctrl, body, state, ref)
            solvers.append(ctrl.output.tension.solver)
        assert ctrl.solver.fallbacks == solvers.count("osqp") > 0


@njit(cache=True)
def _run_ticks(params, wires, inputs, memory, out, wire_out, flags, work, currents):
    """A compiled caller of the fused kernel (the batched loop's situation)."""
    for k in range(inputs.shape[0]):
        code = pose_control_kernel(params, wires, inputs[k], memory, out, wire_out, flags, work)
        if code < 0:
            return k
        currents[k] = wire_out[ck.W_CURRENT]
    return inputs.shape[0]


def test_fused_kernel_is_callable_from_compiled_code():
    rng = np.random.default_rng(79)
    ticks = [random_tick(rng) for _ in range(30)]
    ctrl, twin = PoseController(ROBOT, LAYOUT), PoseController(ROBOT, LAYOUT)
    n = ROBOT.num_winches
    inputs = np.zeros((30, ck.NUM_INPUTS + 2 * n))  # wire speeds, then paid-out lengths
    for k, (s, r) in enumerate(ticks):
        inputs[k, :13] = np.concatenate(
            [s.position_in_world, s.quat_xyzw, s.linear_velocity_in_world]
            + [s.angular_velocity_in_world]
        )
        inputs[k, 13:37] = np.concatenate(
            [r.position, r.rotation.ravel(), r.linear_velocity, r.angular_velocity]
            + [r.linear_acceleration, r.angular_acceleration]
        )
        inputs[k, 37 : 37 + n] = s.wire_speeds
        inputs[k, 37 + n :] = s.wire_lengths
    currents = np.zeros((30, 8))
    params, wires, _, memory, out, wire_out, flags, work = ctrl.kernel_arrays
    assert _run_ticks(params, wires, inputs, memory, out, wire_out, flags, work, currents) == 30
    for k, (s, r) in enumerate(ticks):
        np.testing.assert_array_equal(twin.step(s, r).currents, currents[k])
    np.testing.assert_array_equal(twin.integral, ctrl.integral)


def test_log_so3_kernel_matches_spatial():
    rng = np.random.default_rng(80)
    out = np.empty(3)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate(
        [rng.uniform(0, np.pi, 150), [0.0, 1e-9, 1e-7, 2e-6, np.pi, np.pi - 1e-5]]
        + [np.pi - 2e-4 * rng.uniform(size=44)]
    )
    for axis, angle in zip(axes, angles, strict=True):
        R = exp_so3(axis * angle)
        log_so3_kernel(R, out)
        np.testing.assert_allclose(out, log_so3(R), atol=1e-12)


def test_direct_tension_kernel_matches_formula_and_damping_is_live():
    rng = np.random.default_rng(81)
    sub = type(LAYOUT)((1, 3, 5, 7), LAYOUT.anchors_in_world[[1, 3, 5, 7]])
    ctrl = DirectTensionController(ROBOT, sub, damping=20.0)
    wp = ROBOT.winch
    for k in range(20):
        if k == 10:
            ctrl.compensator.damping = 55.0  # what RunContext.set_tension_damping does
        targets = rng.uniform(-50, 400, 4)
        speeds = rng.normal(0, 0.2, 8)
        state = state_at([0, 0, 0.5], speeds=speeds)
        cmd = ctrl.step(state, targets)
        v = speeds[[1, 3, 5, 7]]
        f = targets.clip(ROBOT.f_min, ROBOT.f_max)
        damping = 20.0 if k < 10 else 55.0
        f_final = f - wp.friction_coulomb * np.tanh(v / 0.005) - wp.friction_viscous * v
        f_final += damping * v
        raw = current_from_tension(wp, f_final)
        np.testing.assert_allclose(ctrl.output.tension_reference, f, atol=1e-12)
        np.testing.assert_allclose(ctrl.output.tension_final, f_final, atol=1e-9)
        np.testing.assert_allclose(cmd.currents[[1, 3, 5, 7]], raw.clip(-3.0, 3.0), atol=1e-12)
        np.testing.assert_array_equal(ctrl.output.clamped, np.abs(raw) > wp.current_limit)
    with pytest.raises(ValueError, match="4 finite numbers"):
        ctrl.step(state, [1.0, np.nan, 2.0, 3.0])
    with pytest.raises(ValueError, match="damping must be finite"):
        ctrl.compensator.damping = -1.0


def test_bad_state_raises_clearly():
    ctrl = PoseController(ROBOT, LAYOUT)
    p0 = np.array([0.0, 0.0, 0.5])
    with pytest.raises(ValueError, match="must be finite with a non-zero quaternion"):
        ctrl.step(state_at([np.nan, 0, 0.5]), ref_at(p0))
    bad = state_at(p0)
    bad.quat_xyzw = np.zeros(4)
    with pytest.raises(ValueError, match="non-zero quaternion"):
        ctrl.step(bad, ref_at(p0))
    with pytest.raises(ValueError, match="wrong shape"):
        ctrl.step(state_at(p0, speeds=np.zeros(7)), ref_at(p0))
    with pytest.raises(ValueError, match="zero length"):
        ctrl.step(state_at(LAYOUT.anchors_in_world[0] - ROBOT.exit_points_in_body[0]), ref_at(p0))
    ctrl.step(state_at(p0), ref_at(p0))  # a rejected tick leaves the controller usable
    assert ctrl.output.tension.status is TensionStatus.OPTIMAL


def test_command_ownership_fresh_currents_and_a_live_control_output():
    """The command's currents and modes are the caller's to keep; its ``control`` is the
    controller's output, which the next step overwrites (ControlOutput's contract)."""
    ctrl = PoseController(ROBOT, LAYOUT, feedforward=False)
    p0 = np.array([0.0, 0.0, 0.5])
    first = ctrl.step(state_at(p0 + [0.02, 0.0, 0.0]), ref_at(p0))
    kept_currents, kept_feedback = first.currents.copy(), first.control.feedback.copy()
    second = ctrl.step(state_at(p0 - [0.02, 0.0, 0.0]), ref_at(p0))
    np.testing.assert_array_equal(first.currents, kept_currents)  # not overwritten
    assert not np.array_equal(second.currents, kept_currents)
    assert first.control is second.control is ctrl.output
    assert np.sign(first.control.feedback[0]) == -np.sign(kept_feedback[0])  # live view
    assert second.control.tension is not None and second.control.tension.status is (
        TensionStatus.OPTIMAL
    )
    assert WinchCommand.hold(8).control is None
