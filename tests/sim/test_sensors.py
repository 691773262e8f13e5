"""Sensors: odometry timing, noise, drift and frame conversion; encoders; seeded streams."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numba import njit

from cubix_mission.environment import Environment
from cubix_mission.interfaces import WinchCommand, WinchMode
from cubix_mission.spatial import log_so3, matrix_from_quat_xyzw
from sim import SimRobot, SimWorld
from sim.body import GRAVITY
from sim.sensors import (
    STREAM_CURRENT,
    STREAM_ODOMETRY,
    CurrentSensor,
    Encoders,
    NoiseBlock,
    Odometry,
    OdometryConfig,
    current_measure,
    odometry_deliver,
    odometry_sample,
    sensor_rng,
)
from sim.wires import SimError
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


# ---------------------------------------------------------------- compiled sensor path


def _odometry(config: OdometryConfig, seed: int = 9, block: int | None = None) -> Odometry:
    odometry = Odometry(config, CAMERA_MOUNT, np.eye(4), sensor_rng(seed, STREAM_ODOMETRY))
    if block is not None:
        odometry.noise = NoiseBlock(odometry.rng, block)
    return odometry


CAMERA_MOUNT = np.eye(4)
CAMERA_MOUNT[:3, 3] = (0.02, -0.01, 0.14)


def _readings(odometry: Odometry, n: int) -> np.ndarray:
    """``n`` samples of a spinning, moving body, each read as soon as it is available."""
    out = []
    for k in range(n):
        t = k * 0.005
        R = matrix_from_quat_xyzw([0.0, 0.0, math.sin(0.3 * t), math.cos(0.3 * t)])
        odometry.sample(t, R, np.array([0.1 * t, 0.0, 0.5]), np.array([0.1, 0, 0]),
                        np.array([0, 0, 0.6]), delayed=False)  # fmt: skip
        assert odometry.poll(t) == k + 1
        out.append(odometry.latest_array.copy())
    return np.array(out)


def test_odometry_readings_are_deterministic_whatever_the_noise_block_size():
    config = OdometryConfig()
    a = _readings(_odometry(config), 600)
    b = _readings(_odometry(config), 600)
    c = _readings(_odometry(config, block=16 * 7 + 5), 600)  # refills mid-sample-boundary
    d = _readings(_odometry(config, seed=10), 600)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    assert not np.any(a[:, 11:20] == d[:, 11:20])


def test_odometry_noise_follows_the_documented_stream_order():
    """At rest at the odom origin, no drift: the sample is the scaled normals 7:16 of each
    consecutive 16 of the stream (rotation noise 4:7 checked through its log)."""
    config = OdometryConfig(position_drift=0.0, yaw_drift=0.0)
    odometry = Odometry(config, np.eye(4), np.eye(4), sensor_rng(2, STREAM_ODOMETRY))
    normals = sensor_rng(2, STREAM_ODOMETRY).standard_normal(16 * 300).reshape(300, 16)
    zeros = np.zeros(3)
    for k in range(300):
        odometry.sample(k * 0.005, np.eye(3), zeros, zeros, zeros, delayed=False)
        odometry.poll(k * 0.005)
        s, n = odometry.latest_array, normals[k]
        np.testing.assert_array_equal(s[11:14], config.position_noise * n[7:10])
        np.testing.assert_array_equal(s[14:17], config.linear_velocity_noise * n[10:13])
        np.testing.assert_array_equal(s[17:20], config.angular_velocity_noise * n[13:16])
        rotation_noise = log_so3(s[2:11].reshape(3, 3))
        np.testing.assert_allclose(rotation_noise, config.rotation_noise * n[4:7], atol=1e-15)


def test_odometry_velocity_noise_and_current_noise_have_the_configured_spread():
    """Fixed seeds, 8000 samples: std within 3 % (the sampling error is ~0.8 %), mean ~0."""
    config = OdometryConfig(position_drift=0.0, yaw_drift=0.0)
    a = _readings(_odometry(config, seed=21), 8000)
    clean = _readings(_odometry(config.noiseless(), seed=21), 8000)
    error = a - clean
    np.testing.assert_allclose(np.std(error[:, 14:17], axis=0), 0.005, rtol=0.03)
    np.testing.assert_allclose(np.std(error[:, 17:20], axis=0), 0.01, rtol=0.03)
    assert np.all(np.abs(np.mean(error[:, 14:20], axis=0)) < 4 * 0.01 / math.sqrt(8000))
    sensor = CurrentSensor(0.02, sensor_rng(21, STREAM_CURRENT))
    currents = np.linspace(-1.0, 2.0, 8)
    noise = np.array([sensor.measure(currents) - currents for _ in range(1000)])
    np.testing.assert_allclose(np.std(noise, axis=0), 0.02, rtol=0.1)  # 1000 per winch
    assert np.std(noise) == pytest.approx(0.02, rel=0.03)
    assert abs(np.mean(noise)) < 4 * 0.02 / math.sqrt(8000)


def test_current_noise_is_the_stream_in_order_across_block_refills():
    sensor = CurrentSensor(0.01, sensor_rng(4, STREAM_CURRENT))
    sensor.block = NoiseBlock(sensor.rng, 13)  # refills inside a reading
    stream = 0.01 * sensor_rng(4, STREAM_CURRENT).standard_normal(8 * 50).reshape(50, 8)
    for k in range(50):
        np.testing.assert_array_equal(sensor.measure(np.zeros(8)), stream[k])


def test_encoders_match_the_closed_form_exactly(robot):
    """lengths = floor(L0 / r) r and rates = (floor(L0 / r) - floor(L0_prev / r)) r / dt."""
    enc = Encoders(robot.winch, 4096)
    r = enc.resolution
    rng = np.random.default_rng(1)
    L0 = np.concatenate([rng.uniform(0.0, 6.0, 50), np.arange(5) * r, [-2.5 * r]])
    L0_prev = L0 - rng.uniform(-3e-4, 3e-4, L0.shape)
    lengths, rates = enc.measure(L0, L0_prev, 0.001)
    np.testing.assert_array_equal(lengths, np.floor(L0 / r) * r)
    np.testing.assert_array_equal(rates, (np.floor(L0 / r) - np.floor(L0_prev / r)) * (r / 0.001))
    np.testing.assert_array_equal(lengths[50:], np.r_[np.arange(5), -3.0] * r)


def test_latency_queue_delivers_the_newest_available_sample_once():
    config = OdometryConfig(latency=0.012).noiseless()
    odometry = _odometry(config)
    zeros = np.zeros(3)
    assert odometry.latest(0.0) is None and odometry.poll(1.0) == 0
    for k in range(4):
        odometry.sample(k * 0.005, np.eye(3), np.array([k, 0.0, 0.0]), zeros, zeros)
    assert odometry.latest(0.0119) is None
    first = odometry.latest(0.012)
    assert first.t == 0.0 and odometry.latest(0.0169) is first  # same object until a new one
    assert odometry.latest(0.022).t == 0.01  # two became available: the newest
    assert odometry.poll(0.03) == 4 and odometry.latest_array[0] == 0.015
    # never read: the ring keeps the newest samples, the oldest are dropped
    for k in range(4, 100):
        odometry.sample(k * 0.005, np.eye(3), np.array([k, 0.0, 0.0]), zeros, zeros)
    assert odometry.latest(0.49).t == pytest.approx(95 * 0.005)  # available at 0.487
    assert odometry.latest(10.0).t == pytest.approx(99 * 0.005)
    assert odometry.latest_array[11] == pytest.approx(99 + 0.02)  # camera 2 cm ahead (x)
    assert odometry.poll(10.0) < 100  # dropped ones were never delivered


@njit
def _sensor_loop(t0, R, p, v, w, od_params, od_state, noise, cursor, qt, qs, qi, latest,
                 currents, sigma, cnoise, ccursor, measured):  # fmt: skip
    """Ten ticks of the sensor kernels, driven from compiled code."""
    for k in range(10):
        t = t0 + k * 0.001
        if k % 5 == 0:
            odometry_sample(t, R, p, v, w, True, True, od_params, od_state, noise, cursor,
                            qt, qs, qi)  # fmt: skip
        odometry_deliver(t, qt, qs, qi, latest)
        current_measure(currents, sigma, cnoise, ccursor, measured[k])


def test_sensor_kernels_run_inside_another_compiled_function():
    config = OdometryConfig()
    compiled, python = _odometry(config), _odometry(config)
    R, p, v, w = np.eye(3), np.array([0.0, 0.0, 0.5]), np.zeros(3), np.array([0, 0, 0.2])
    currents = np.ones(8)
    c_sensor = CurrentSensor(0.01, sensor_rng(3, STREAM_CURRENT))
    p_sensor = CurrentSensor(0.01, sensor_rng(3, STREAM_CURRENT))
    measured = np.empty((10, 8))
    for batch in range(5):
        t0 = batch * 0.01
        compiled.noise.reserve(2 * 16)  # what the batch will consume
        c_sensor.block.reserve(10 * 8)
        _sensor_loop(t0, R, p, v, w, compiled.params, compiled.state, compiled.noise.values,
                     compiled.noise.cursor, compiled.queue_times, compiled.queue_samples,
                     compiled.queue_index, compiled.latest_array, currents, 0.01,
                     c_sensor.block.values, c_sensor.block.cursor, measured)  # fmt: skip
        for k in range(10):
            t = t0 + k * 0.001
            if k % 5 == 0:
                python.sample(t, R, p, v, w)
            python.poll(t)
            np.testing.assert_array_equal(measured[k], p_sensor.measure(currents))
        np.testing.assert_array_equal(compiled.latest_array, python.latest_array)
    np.testing.assert_array_equal(compiled.state, python.state)
    assert compiled.queue_index[2] == python.queue_index[2] == 9


def test_well_typed_commands_with_bad_values_are_still_rejected(robot, empty_env):
    """The compiled fast path of SimRobot.command (float64 currents, int64 modes)."""
    backend = SimRobot(SimWorld(robot, empty_env))
    modes = np.full(8, int(WinchMode.CURRENT), dtype=np.int64)
    bad = np.zeros(8)
    bad[3] = np.inf
    with pytest.raises(SimError, match="currents must be finite"):
        backend.command(WinchCommand(bad, modes))
    for mode in (-1, 4):
        with pytest.raises(SimError, match=rf"unknown winch mode\(s\) \[{mode}\]"):
            backend.command(WinchCommand(np.zeros(8), np.r_[modes[:7], mode]))
    for payout in (-0.5, math.nan):
        with pytest.raises(SimError, match="payout_tension must be a finite tension >= 0"):
            backend.command(WinchCommand(np.zeros(8), modes, payout))
    good = WinchCommand(np.full(8, 0.25), modes, 3)
    backend.command(good)
    winches = backend.world.winches
    np.testing.assert_array_equal(winches.commanded_currents, good.currents)
    np.testing.assert_array_equal(winches.modes, modes)
    assert winches.payout_tension == 3.0
