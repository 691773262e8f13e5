"""Sensors: odometry timing, noise, drift and frame conversion; encoders; seeded streams."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cubix_mission.environment import Environment
from cubix_mission.interfaces import WinchCommand, WinchMode
from cubix_mission.spatial import log_so3, matrix_from_quat_xyzw
from sim import SimRobot, SimWorld
from sim.body import GRAVITY
from sim.sensors import STREAM_CURRENT, Encoders, Odometry, OdometryConfig, sensor_rng
from tests.sim.conftest import FRAME_CORNERS


def test_odometry_arrives_at_200_hz_after_5_ms(robot, empty_env):
    """Free fall, noiseless odometry: every read shows the truth of its sample time
    t_s = now - age, with t_s on the 5 ms grid and 5 ms <= age < 10 ms."""
    config = OdometryConfig().noiseless()
    world = SimWorld(
        robot, empty_env, start_position=(0.0, 0.0, 3.0), odometry=config,
        aero_linear_damping=0.0, aero_angular_damping=0.0,
    )  # fmt: skip
    backend = SimRobot(world, filter_odometry=False)
    for k in range(10, 400, 7):
        world.sleep_until(k * 0.001)
        state = backend.read()
        t_sample = state.t - state.odometry_age
        assert 0.005 - 1e-9 <= state.odometry_age < 0.010 - 1e-9
        assert t_sample / 0.005 == pytest.approx(round(t_sample / 0.005), abs=1e-6)
        z = 3.0 - 0.5 * GRAVITY * t_sample**2
        assert state.position_in_world[2] == pytest.approx(z, abs=1e-9)
        assert state.linear_velocity_in_world[2] == pytest.approx(-GRAVITY * t_sample, abs=1e-9)
        assert state.odometry_ok


def test_read_converts_the_camera_pose_back_to_the_body_centre(robot, empty_env):
    """Swinging on 4 wires (rotating, so the camera's 0.14 m lever matters), noiseless,
    no latency: read() equals the truth pose and twist at the sample instant."""
    config = OdometryConfig(latency=0.0).noiseless()
    world = SimWorld(robot, empty_env, start_position=(0.1, 0.05, 0.45),
                     start_rpy=(0.1, -0.05, 0.3), odometry=config)  # fmt: skip
    for i in range(4):
        world.attach_wire(i, FRAME_CORNERS[i], slack=0.0)
    backend = SimRobot(world, filter_odometry=False)
    world.sleep_until(0.3)
    truth, state = world.truth(), backend.read()
    assert state.odometry_age == 0.0
    assert np.linalg.norm(truth["angular_velocity_in_world"]) > 0.1
    np.testing.assert_allclose(state.position_in_world, truth["position_in_world"], atol=1e-12)
    R_err = matrix_from_quat_xyzw(state.quat_xyzw).T @ matrix_from_quat_xyzw(truth["quat_xyzw"])
    assert np.linalg.norm(log_so3(R_err)) < 1e-12
    np.testing.assert_allclose(
        state.linear_velocity_in_world, truth["linear_velocity_in_world"], atol=1e-12
    )
    np.testing.assert_allclose(
        state.angular_velocity_in_world, truth["angular_velocity_in_world"], atol=1e-12
    )


def test_odometry_white_noise_has_the_configured_spread(robot):
    """Body at rest, noise only (no drift): 1 mm and 0.1 deg per axis, within 10 %."""
    config = OdometryConfig(position_drift=0.0, yaw_drift=0.0)
    world = SimWorld(robot, Environment(), odometry=config, seed=7)
    backend = SimRobot(world, filter_odometry=False)
    world.sleep_until(0.5)
    rest = world.transform_body_to_world.copy()
    positions, angles = [], []
    for k in range(1, 2001):
        world.sleep_until(0.5 + k * 0.005)
        s = backend.read()
        positions.append(s.position_in_world - rest[:3, 3])
        angles.append(log_so3(rest[:3, :3].T @ matrix_from_quat_xyzw(s.quat_xyzw)))
    np.testing.assert_allclose(np.std(angles, axis=0), math.radians(0.1), rtol=0.1)
    # the rotation noise moves the body centre by 0.14 m x angle on x and y
    cam_lever = 0.14 * math.radians(0.1)
    expected = np.sqrt([1e-6 + cam_lever**2, 1e-6 + cam_lever**2, 1e-6])
    np.testing.assert_allclose(np.std(positions, axis=0), expected, rtol=0.1)
    assert np.all(np.abs(np.mean(positions, axis=0)) < 1e-4)


def test_odometry_drift_is_a_random_walk_of_the_configured_intensity():
    """Drift increments over 1 s have std position_drift * sqrt(1 s) (10 %)."""
    config = OdometryConfig(position_drift=2e-4, yaw_drift=1e-4)
    odometry = Odometry(config, np.eye(4), np.eye(4), np.random.default_rng(3))
    R, zeros = np.eye(3), np.zeros(3)
    drift_p, drift_yaw = [], []
    for k in range(40000):  # 200 s at 200 Hz
        odometry.sample(k * 0.005, R, zeros, zeros, zeros)
        if k % 200 == 0:
            drift_p.append(odometry.drift_position.copy())
            drift_yaw.append(odometry.drift_yaw)
    np.testing.assert_allclose(np.std(np.diff(drift_p, axis=0), axis=0), 2e-4, rtol=0.1)
    assert np.std(np.diff(drift_yaw)) == pytest.approx(1e-4, rel=0.1)


def test_lost_tracking_makes_odometry_stale(robot, empty_env):
    world = SimWorld(robot, empty_env)
    backend = SimRobot(world, filter_odometry=False)
    world.sleep_until(0.1)
    world.odometry.enabled = False  # fault hook
    world.sleep_until(0.25)
    state = backend.read()
    assert not state.odometry_ok  # older than the 0.1 s timeout
    assert state.odometry_age == pytest.approx(0.25 - 0.1, abs=1e-9)  # last sample at 0.1 s


def test_encoders_quantise_to_one_count(robot):
    """4096 counts per motor turn: 2 pi r / (G 4096) = 0.23 um; readings floor to a count."""
    enc = Encoders(robot.winch, 4096)
    assert enc.resolution == pytest.approx(2 * math.pi * 0.008 / (53 * 4096))
    L0 = np.linspace(0.3, 5.0, 8)
    lengths, rates = enc.measure(L0, L0 - 1e-4, 0.001)
    assert np.all((L0 - lengths >= 0.0) & (L0 - lengths < enc.resolution))
    np.testing.assert_allclose(rates, 0.1, atol=enc.resolution / 0.001)
    with pytest.raises(ValueError, match="counts_per_rev must be positive"):
        Encoders(robot.winch, 0)


def _run(robot, seed: int) -> tuple[str, list]:
    world = SimWorld(robot, Environment(), seed=seed, start_position=(0.05, 0.0, 0.5))
    for i in range(8):
        world.attach_wire(i, FRAME_CORNERS[i], slack=0.0 if i < 4 else -0.001)
    backend = SimRobot(world, filter_odometry=False)
    modes = np.full(8, int(WinchMode.BRAKE))
    modes[0] = int(WinchMode.CURRENT)
    backend.command(WinchCommand(np.r_[0.5, np.zeros(7)], modes))
    reads = []
    for k in range(1, 201):
        world.sleep_until(k * 0.01)
        s = backend.read()
        reads.append([*s.position_in_world, *s.quat_xyzw, *s.winch_currents])
    return json.dumps(world.truth()), reads


def test_same_seed_is_bit_identical_other_seed_changes_sensors_not_physics(robot):
    truth_a, reads_a = _run(robot, 11)
    truth_b, reads_b = _run(robot, 11)
    truth_c, reads_c = _run(robot, 12)
    assert truth_a == truth_b and reads_a == reads_b
    assert truth_a == truth_c  # open loop: noise does not feed back into the physics
    assert reads_a != reads_c


def test_sensor_streams_are_independent(robot, empty_env):
    """Changing the odometry (another rate) leaves the current-noise stream unchanged."""
    a = SimWorld(robot, empty_env, seed=5)
    b = SimWorld(robot, empty_env, seed=5, odometry=OdometryConfig(rate_hz=100.0))
    for world in (a, b):
        world.sleep_until(0.05)
    currents = np.zeros(8)
    np.testing.assert_array_equal(
        a.current_sensor.measure(currents), b.current_sensor.measure(currents)
    )
    expected = 0.005 * sensor_rng(5, STREAM_CURRENT).standard_normal(8)
    np.testing.assert_array_equal(
        SimWorld(robot, empty_env, seed=5).current_sensor.measure(currents), expected
    )
