"""The simulator as a backend: entry point, protocol, read() and command()."""

from __future__ import annotations

from importlib.metadata import entry_points

import numpy as np
import pytest

from cubix_mission.interfaces import RobotBackend, RobotState, WinchCommand, WinchMode
from sim import SimRobot, SimWorld, create_backend
from sim.wires import SimError


def test_entry_point_builds_the_backend_and_its_world(robot, empty_env):
    (ep,) = [e for e in entry_points(group="cubix_mission.backends") if e.name == "sim"]
    factory = ep.load()
    assert factory is create_backend
    backend, world = factory(robot, empty_env, seed=3, dt=0.002, start_position=(0, 0, 0.5))
    assert isinstance(backend, RobotBackend) and isinstance(world, SimWorld)
    assert backend.num_winches == 8 and world.dt == 0.002 and world.seed == 3


def test_read_reports_sensors_in_robot_state(robot, empty_env):
    backend, world = create_backend(robot, empty_env)  # resting on the ground
    world.sleep_until(0.5)
    state = backend.read()
    assert isinstance(state, RobotState)
    assert state.t == 0.5 and state.odometry_ok
    for name in ("wire_lengths", "wire_speeds", "winch_currents"):
        assert getattr(state, name).shape == (8,)
    np.testing.assert_allclose(state.wire_lengths, 0.05, atol=1e-6)  # initial payout
    # odometry, not truth: within a few noise sigmas of the true pose, but not equal
    error = state.position_in_world - world.position
    assert 0.0 < np.linalg.norm(error) < 0.01


def test_command_acts_from_the_next_step_and_holds(robot, empty_env):
    backend, world = create_backend(robot, empty_env, initial_payout=1.0)
    cmd = WinchCommand(np.full(8, 1.0), np.full(8, int(WinchMode.CURRENT)))
    backend.command(cmd)
    assert np.all(world.L0 == 1.0)  # nothing moved yet
    world.step()
    assert np.all(world.L0 < 1.0)  # winding in from the first step
    cmd.currents[:] = -1.0  # the caller's arrays are copied: mutating them changes nothing
    world.sleep_until(0.1)
    assert np.all(np.array(world.truth()["paid_out_rates"]) < -0.2)


@pytest.mark.parametrize(
    ("currents", "modes", "payout", "message"),
    [
        (np.zeros(7), np.zeros(8), 2.0, r"needs 8 currents and 8 modes, got shapes \(7,\)"),
        (np.r_[np.nan, np.zeros(7)], np.zeros(8), 2.0, "currents must be finite"),
        (np.zeros(8), np.full(8, 9), 2.0, r"unknown winch mode\(s\) \[9, 9"),
        (np.zeros(8), np.zeros(8), -1.0, "payout_tension must be a finite tension >= 0"),
    ],
)
def test_bad_commands_are_rejected(robot, empty_env, currents, modes, payout, message):
    backend, _ = create_backend(robot, empty_env)
    with pytest.raises(SimError, match=message):
        backend.command(WinchCommand(currents, modes, payout))


def test_simrobot_wraps_an_existing_world(robot, empty_env):
    world = SimWorld(robot, empty_env)
    assert SimRobot(world).world is world
