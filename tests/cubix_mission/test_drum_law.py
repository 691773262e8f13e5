"""The controller's model of the layered drum (cubix_mission.winch, robot.WinchParams):
the radius law against the wire's cross-section, eq. 3 and the reflected inertia at
that radius, the encoder inversion against the closed form of what the motor turns
read, and a stalled winch of the simulator pulling what the controller asked for."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cubix_mission.environment import Environment
from cubix_mission.interfaces import WinchCommand, WinchMode
from cubix_mission.robot import load_robot
from cubix_mission.winch import WinchCompensator, paid_out_from_encoder
from sim import SimRobot, SimWorld
from tests.sim.conftest import FRAME_CORNERS

ROBOT = load_robot()
W = ROBOT.winch
R0, C, CAP = W.drum_radius, W.drum_radius_growth, W.wire_capacity
#: a gear back-driven as efficiently as it drives (``mu_b = mu``, the shipped winch's)
BACKDRIVEN = replace(W, efficiency_backdrive=W.efficiency_pulley * W.efficiency_gear)


def test_the_shipped_law_is_the_wire_cross_section_on_the_35_mm_drum():
    """Turn on turn, ``w`` m of wire of diameter ``d`` fill ``w d^2`` of a drum ``b`` wide:
    ``pi (r^2 - r0^2) b = w d^2``, so ``c = d^2 / (pi b)``; 8 mm bare, 10.6 mm full."""
    d, b = ROBOT.wire.diameter, 0.035  # paper Sec. II-B: the 16 mm x 35 mm pulley
    assert d**2 / (math.pi * b) == pytest.approx(C, rel=1e-4)
    paid = np.array([0.0, 1.0, 2.65, 5.3])
    r = W.radius_at(paid)
    wound = CAP - paid
    np.testing.assert_allclose(math.pi * (r**2 - R0**2) * b, wound * d**2, rtol=1e-4)
    assert r[-1] == R0  # the whole wire off the drum: the bare pulley
    assert r[0] == pytest.approx(0.01059, abs=1e-5)
    assert W.radius_at(CAP + 1.0) == R0  # never below the bare pulley


@pytest.mark.parametrize("paid", [0.0, 0.7, 2.0, 4.0, CAP])
def test_eq3_current_and_reflected_inertia_scale_with_the_radius(paid):
    """``i = r(p) / (mu_p mu_G G K_t) f``: an amp pulls ``r0 / r`` of the bare drum's
    tension; the rotor's inertia reflected to the wire, ``J / r^2``, falls as ``(r0/r)^2``."""
    ratio = float(W.radius_at(paid)) / R0
    comp = WinchCompensator(W, 3, friction=False)
    f = np.array([10.0, 60.0, -400.0])
    i = comp.currents_from(f, np.full(3, paid))
    np.testing.assert_allclose(i[:2], W.amps_per_newton * ratio * f[:2], rtol=1e-12)
    assert i[2] == -W.current_limit and comp.clamped.tolist() == [False, False, True]
    a = np.array([1.0, 0.0, -1.0])  # reference wire accelerations [m/s^2]
    f_final = comp.compensate(np.full(3, 50.0), np.zeros(3), a, None, np.full(3, paid))
    np.testing.assert_allclose(f_final, 50.0 - W.inertia_at_wire / ratio**2 * a, rtol=1e-12)
    bare = replace(W, drum_radius_growth=0.0)  # a constant-radius description: eq. 3 as is
    np.testing.assert_allclose(
        WinchCompensator(bare, 3, friction=False).currents_from(f[:2].tolist() + [0.0], [paid] * 3),
        [bare.amps_per_newton * f[0], bare.amps_per_newton * f[1], 0.0],
        rtol=1e-12,
    )


def test_encoder_inversion_recovers_paid_out_lengths_and_rates():
    """The motor turns, read with the bare radius, are
    ``E(p) = (2 r0/c)(sqrt(r0^2 + c C) - sqrt(r0^2 + c (C - p)))`` and ``dE/dt = (r0/r) dp/dt``;
    the driver's inversion gives back ``p`` and ``dp/dt`` to rounding."""
    p = np.linspace(0.0, CAP, 12)
    dp = np.linspace(-0.3, 0.3, 12)
    r = np.sqrt(R0**2 + C * (CAP - p))
    lengths = (2 * R0 / C) * (math.sqrt(R0**2 + C * CAP) - r)
    rates = R0 / r * dp
    assert lengths[-1] == pytest.approx(4.56, abs=0.01)  # 5.3 m read as 4.56 m
    paid_out_from_encoder(lengths, rates, R0, C, CAP)
    np.testing.assert_allclose(lengths, p, atol=1e-12)
    np.testing.assert_allclose(rates, dp, atol=1e-12)
    same = np.array([1.0, 2.0]), np.array([0.1, -0.1])
    paid_out_from_encoder(*same, R0, 0.0, CAP)  # a constant radius: the reading as is
    assert same[0].tolist() == [1.0, 2.0] and same[1].tolist() == [0.1, -0.1]


def test_a_stalled_winch_on_the_layered_drum_pulls_the_commanded_tension():
    """Winch 0 stalled against the body hung in the 1 m frame (about 0.6 m paid out,
    4.7 m wound: r = 10.1 mm). The current of eq. 3 at the paid-out length the backend
    reads gives the tension asked for; the bare radius's current gives ``r0 / r`` of it.
    (A gear as efficient both ways: a back-drivable one's stall tension lies anywhere
    between the driving and the back-driven pull, tested below at speed.)"""
    robot = ROBOT.with_overrides(winch=replace(W, efficiency_backdrive=0.0))
    world = SimWorld(robot, Environment(), start_position=(0.0, 0.0, 0.5))
    for k in range(8):
        world.attach_wire(k, FRAME_CORNERS[k], slack=0.0 if k < 4 else -0.001)
    backend = SimRobot(world)
    paid = backend.read().wire_lengths
    np.testing.assert_allclose(paid, world.L0, atol=1e-6)  # encoders read back into wire
    ratio = float(W.radius_at(paid[0])) / R0
    assert 1.2 < ratio < 1.3
    comp = WinchCompensator(W, 8, friction=False)
    f = 40.0
    for currents in (comp.currents_from(np.full(8, f), paid).copy(), W.amps_per_newton * f):
        modes = np.array([int(WinchMode.CURRENT)] + [int(WinchMode.BRAKE)] * 7)
        amps = np.r_[np.atleast_1d(currents)[0], np.zeros(7)]
        backend.command(WinchCommand(amps, modes, 2.0))
        world.sleep_until(world.now() + 1.5)
        tension = world.truth()["tensions"][0]
        expected = f if np.ndim(currents) else f / ratio
        assert tension == pytest.approx(expected, rel=0.01)


def test_backdrive_gain_is_one_winding_in_and_mu_mu_b_paying_out():
    """The gear back-driven holds ``1/(mu mu_b)`` times the driving pull per amp: eq. 3's
    current is scaled by 1 winding in and at rest (a wire that must lift pulls what eq. 3
    says), ``mu mu_b`` paying out, ``1 - (1 - q) tanh(v / band)`` between."""
    mu = W.efficiency_pulley * W.efficiency_gear
    q, band = mu * mu, 5e-4  # a gear back-driven as efficiently as driven
    comp = WinchCompensator(BACKDRIVEN, 6)
    v = np.array([-0.05, 0.0, 0.05, 1e-4, 5e-4, 1e-3])
    i = comp.currents_from(np.full(6, 20.0), np.full(6, CAP), v)
    expected = [1.0, 1.0, q] + (1.0 - (1.0 - q) * np.tanh(v[3:] / band)).tolist()
    np.testing.assert_allclose(i / (W.amps_per_newton * 20.0), expected, rtol=1e-9)
    off = WinchCompensator(BACKDRIVEN, 6, friction=False)  # eq. 3 alone: no gear model
    np.testing.assert_allclose(off.currents_from(np.full(6, 20.0), np.full(6, CAP), v), i[0])


@pytest.mark.parametrize("speed", [-0.05, 0.05])
def test_a_drum_moving_either_way_holds_the_tension_asked_for(speed):
    """The plant's drum (sim.winches, back-drive ``F = K i (a + b s)``, Coulomb and viscous
    friction) at a steady wire speed, driven by the controller's compensation and eq. 3
    at that speed, holds the asked 30 N whichever way the power flows; with the driving
    gain both ways it holds 30 N winding in but over 1.5x that paying out."""
    from sim.winches import CURRENT, WinchBank

    bank = WinchBank(BACKDRIVEN, BACKDRIVEN, 1)
    bank.modes[0] = CURRENT
    comp = WinchCompensator(BACKDRIVEN, 1)
    v, paid = np.array([speed]), np.array([2.0])
    f = comp.compensate(np.array([30.0]), v, None, v, paid).copy()

    def held(current: float) -> float:  # the tension of a steady drum at this speed
        bank.commanded_currents[0] = current
        return -float(bank.compute(v, paid)[0][0])

    assert held(comp.currents_from(f, paid, v)[0]) == pytest.approx(30.0, rel=0.01)
    driving_gain = W.amps_per_newton * float(W.radius_at(2.0)) / R0 * f[0]
    if speed < 0:
        assert held(driving_gain) == pytest.approx(30.0, rel=0.01)
    else:
        assert held(driving_gain) > 1.5 * 30.0


def _state(speeds=None):
    from cubix_mission.interfaces import RobotState

    return RobotState(
        t=0.0,
        position_in_world=np.array([0.0, 0.0, 0.5]),
        quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
        linear_velocity_in_world=np.zeros(3),
        angular_velocity_in_world=np.zeros(3),
        wire_lengths=np.full(8, CAP),  # the bare drum: eq. 3 as the paper writes it
        wire_speeds=np.zeros(8) if speeds is None else speeds,
        winch_currents=np.zeros(8),
    )


def test_direct_tension_lets_a_wire_out_once_its_target_falls():
    """Direct tension has no reference speed: a wire is taken to pay out from the tick
    its target falls (current scaled by ``mu mu_b``) until it rises again (1), and keeps
    that direction while its target holds."""
    from cubix_mission.control import DirectTensionController
    from cubix_mission.layouts import frame_8wire_layout

    robot = ROBOT.with_overrides(winch=BACKDRIVEN)
    layout = frame_8wire_layout()
    sub = type(layout)((0, 1), layout.anchors_in_world[[0, 1]])
    ctrl = DirectTensionController(robot, sub)
    q = (W.efficiency_pulley * W.efficiency_gear) ** 2
    gains = []
    for targets in ([20.0, 20.0], [19.0, 21.0], [19.0, 21.0], [19.5, 20.0], [19.5, 20.0]):
        cmd = ctrl.step(_state(), targets)
        gains.append((cmd.currents[[0, 1]] / (W.amps_per_newton * np.array(targets))).round(9))
    expected = [[1, 1], [q, 1], [q, 1], [1, q], [1, q]]
    np.testing.assert_allclose(gains, expected, rtol=1e-9)


def test_pose_control_takes_the_gear_gain_from_the_reference_wire_speeds():
    """In pose control each wire's way is its reference speed ``-W^T xi_ref``: the
    currents of a description with ``mu_b`` are those without, times the gain of the
    reference speed (the measured speeds do not enter it)."""
    from types import SimpleNamespace

    from cubix_mission import control_kernels as ck
    from cubix_mission.control import PoseController
    from cubix_mission.layouts import frame_8wire_layout

    layout = frame_8wire_layout()
    ref = SimpleNamespace(
        position=np.array([0.0, 0.0, 0.5]),
        rotation=np.eye(3),
        linear_velocity=np.array([0.0, 0.05, 0.03]),
        angular_velocity=np.zeros(3),
        linear_acceleration=np.zeros(3),
        angular_acceleration=np.zeros(3),
    )
    speeds = np.linspace(-0.02, 0.02, 8)  # measured: unlike the reference's
    plain_robot = ROBOT.with_overrides(winch=replace(W, efficiency_backdrive=0.0))
    plain = PoseController(plain_robot, layout).step(_state(speeds), ref).currents
    ctrl = PoseController(ROBOT.with_overrides(winch=BACKDRIVEN), layout)
    backdriven = ctrl.step(_state(speeds), ref).currents
    rates = ctrl.kernel_arrays[5][ck.W_RATE_REF]
    assert (rates > 0.01).sum() >= 2 and (rates < -0.01).sum() >= 2  # both ways
    q = (W.efficiency_pulley * W.efficiency_gear) ** 2
    gain = np.where(rates > 0.0, 1.0 - (1.0 - q) * np.tanh(np.maximum(rates, 0.0) / 5e-4), 1.0)
    winches = list(layout.winches)
    np.testing.assert_allclose(backdriven[winches], plain[winches] * gain, rtol=1e-9)
