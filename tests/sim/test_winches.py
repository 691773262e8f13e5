"""Modelled winches: stall tension (paper eq. 3), back-EMF speed limit, end of wire, modes.

These are the closed forms of a constant-radius drum and a gear as efficient both
ways: the shipped description's layered-drum law (``drum_radius_growth``) and
back-drive efficiency are switched off here, and tested in tests/sim/test_reality.py
and tests/cubix_mission/test_drum_law.py."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cubix_mission.interfaces import WinchCommand, WinchMode
from sim import SimRobot, SimWorld
from sim.winches import WinchBank
from tests.sim.conftest import FRAME_CORNERS

CURRENT, BRAKE, PAYOUT, OFF = (int(m) for m in WinchMode)


@pytest.fixture(scope="module")
def robot(robot):
    """The shipped robot on a constant-radius drum, no back-drive (module docstring)."""
    winch = replace(robot.winch, drum_radius_growth=0.0, efficiency_backdrive=0.0)
    return robot.with_overrides(winch=winch)


def _command(currents, modes, payout_tension=2.0) -> WinchCommand:
    return WinchCommand(np.asarray(currents, dtype=float), np.asarray(modes), payout_tension)


def _suspended(robot, env, **kw) -> SimWorld:
    """The body in the 1 m frame on 8 wires, lower ones tied 1 mm short, all braked."""
    world = SimWorld(robot, env, start_position=(0.0, 0.0, 0.5), **kw)
    for i in range(8):
        world.attach_wire(i, FRAME_CORNERS[i], slack=0.0 if i < 4 else -0.001)
    return world


def _steady_speed(winch) -> float:
    """Closed form of the unloaded winding speed at full current (module sim.winches):
    (V - K_e G u / r) / R = a (F_c + b u), a = amps_per_newton, K_e = K_t."""
    a = winch.amps_per_newton
    ke_g_r = winch.torque_constant * winch.gear_ratio / winch.drum_radius
    R = winch.winding_resistance
    return (winch.supply_voltage - R * a * winch.friction_coulomb) / (
        ke_g_r + R * a * winch.friction_viscous
    )


@pytest.mark.parametrize(("current", "efficiency_scale"), [(1.0, 1.0), (2.0, 1.0), (1.0, 0.8)])
def test_stall_tension_is_paper_eq3(robot, empty_env, current, efficiency_scale):
    """Winch 0 stalled against the suspended body: T = mu_p mu_G G K_t i / r within 1 %
    (also with the true efficiency scaled by a fault)."""
    world = _suspended(robot, empty_env)
    world.model_scale.winch_efficiency[0] = efficiency_scale
    backend = SimRobot(world)
    modes = [CURRENT] + [BRAKE] * 7
    backend.command(_command([current] + [0.0] * 7, modes))
    world.sleep_until(2.0)
    w = robot.winch
    expected = (
        efficiency_scale * w.efficiency_pulley * w.efficiency_gear * w.gear_ratio
        * w.torque_constant * current / w.drum_radius
    )  # fmt: skip
    assert world.truth()["tensions"][0] == pytest.approx(expected, rel=0.01)
    assert abs(world.truth()["paid_out_rates"][0]) < 1e-4  # stalled
    assert backend.read().winch_currents[0] == pytest.approx(current, abs=0.03)


def test_current_limit_caps_the_stall_tension(robot, empty_env):
    """10 A commanded, 3 A delivered: T = 3 A / amps_per_newton (198 N)."""
    world = _suspended(robot, empty_env)
    SimRobot(world).command(_command([10.0] + [0.0] * 7, [CURRENT] + [BRAKE] * 7))
    world.sleep_until(2.0)
    assert world.winches.currents[0] == pytest.approx(robot.winch.current_limit)
    assert world.truth()["tensions"][0] == pytest.approx(robot.winch.max_current_tension, rel=0.01)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_unloaded_winding_speed_settles_at_paper_242_mm_s(robot, empty_env, sign):
    """Free wire, full current: back-EMF limits the speed to the closed form (0.1 %),
    which is the paper's 0.242 m/s (2 %); encoders see the same."""
    world = SimWorld(robot, empty_env, initial_payout=2.5)
    backend = SimRobot(world)
    backend.command(_command([sign * 3.0] * 8, [CURRENT] * 8))
    world.sleep_until(0.5)
    u = _steady_speed(robot.winch)
    assert u == pytest.approx(0.242, rel=0.02)
    rates = np.array(world.truth()["paid_out_rates"])
    np.testing.assert_allclose(rates, -sign * u, rtol=1e-3)  # winding in = L0 decreasing
    np.testing.assert_allclose(backend.read().wire_speeds, -sign * u, rtol=5e-3)
    assert np.all(world.winches.voltage_limited)
    assert np.all(np.abs(world.winches.currents) < 0.1)  # only friction is left to drive


def test_end_of_wire_stops_payout_at_5_3_m(robot, empty_env):
    """Paying out at full speed from 5.2 m: the drum stops hard at 5.3 m, the event is
    recorded once, at the time the closed-form speed predicts (within 10 ms)."""
    world = SimWorld(robot, empty_env, initial_payout=5.2)
    SimRobot(world).command(_command([-3.0] * 8, [CURRENT] * 8))
    world.sleep_until(1.0)
    np.testing.assert_array_equal(world.L0, robot.winch.wire_capacity)
    assert np.all(np.array(world.truth()["paid_out_rates"]) == 0.0)
    ends = [e for e in world.events if e["kind"] == "end_of_wire"]
    assert sorted(e["winch"] for e in ends) == list(range(8))
    t_expected = 0.1 / _steady_speed(robot.winch)
    for e in ends:
        assert e["t"] == pytest.approx(t_expected, abs=0.01)
        assert e["length"] == 5.3


def test_brake_holds_the_drum_exactly(robot, empty_env):
    world = _suspended(robot, empty_env)
    L0 = world.L0.copy()
    world.sleep_until(1.0)
    np.testing.assert_array_equal(world.L0, L0)
    assert np.all(world.winches.currents == 0.0)


def test_payout_feeds_wire_at_the_back_tension(robot, empty_env):
    """A drone drags wire 4's end away at 0.1 m/s: the drum feeds wire and the tension
    is the payout tension plus the drum's friction at that speed (within 3 %)."""
    world = SimWorld(robot, empty_env)  # resting on the ground
    backend = SimRobot(world)
    exit_point = world.wires.exit_points_in_world(world.rotation, world.position)[4]
    anchor = exit_point + np.array([1.0, 0.0, 0.0])
    world.attach_wire(4, anchor, slack=0.0)
    modes = [BRAKE] * 8
    modes[4] = PAYOUT
    backend.command(_command(np.zeros(8), modes, payout_tension=3.0))
    speed = 0.1
    for k in range(1, 2001):
        world.sleep_until(k * 0.001)
        world.move_anchor(4, anchor + [speed * world.now(), 0.0, 0.0], (speed, 0.0, 0.0))
    w = robot.winch
    band = world.winches.friction_band
    friction = w.friction_coulomb * speed / np.hypot(speed, band) + w.friction_viscous * speed
    assert world.truth()["tensions"][4] == pytest.approx(3.0 + friction, rel=0.03)
    assert world.truth()["paid_out_rates"][4] == pytest.approx(speed, rel=0.02)
    assert np.linalg.norm(world.position[:2]) < 2e-3  # ground friction held the body


def test_off_mode_is_unpowered(robot, empty_env):
    world = SimWorld(robot, empty_env, initial_payout=1.0)
    SimRobot(world).command(_command([3.0] * 8, [OFF] * 8))
    world.sleep_until(0.2)
    assert np.all(world.winches.currents == 0.0)
    np.testing.assert_array_equal(world.L0, 1.0)


def test_true_winch_mismatch_changes_the_physics_not_the_payout_current(robot, empty_env):
    """A weaker true gear (mu_G 0.6 instead of 0.75) gives 80 % of the nominal stall
    tension; the PAYOUT current still comes from the nominal eq. 3."""
    true = replace(robot.winch, efficiency_gear=0.6)
    world = _suspended(robot, empty_env, true_winch=true)
    SimRobot(world).command(_command([1.0] + [0.0] * 7, [CURRENT] + [BRAKE] * 7))
    world.sleep_until(2.0)
    assert world.truth()["tensions"][0] == pytest.approx(
        0.8 / robot.winch.amps_per_newton, rel=0.01
    )
    bank = WinchBank(true, robot.winch, 1)
    bank.set_command([0.0], [PAYOUT], 5.0)
    bank.compute(np.zeros(1))
    assert bank.currents[0] == pytest.approx(5.0 * robot.winch.amps_per_newton)


def test_friction_band_must_be_positive(robot):
    with pytest.raises(ValueError, match="friction_band must be positive"):
        WinchBank(robot.winch, robot.winch, 8, friction_band=0.0)
