"""SimDrone: velocity-mode response, limits, phases, wire hooks, odometry; the world's fleet."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cubix_mission.environment import AprilTagPlacement, Environment, Pillar
from cubix_mission.errors import ConfigError, LinkError
from drone.apriltag import TagDetector
from drone.link import DroneLink
from sim import SimWorld
from sim.camera import tag_transforms_for_pillar
from sim.drones import SimDrone, SimDroneConfig

H = 0.005


def fly(drone: SimDrone, seconds: float, command=None, yaw_rate: float = 0.0) -> None:
    for _ in range(round(seconds / H)):
        if command is not None:
            drone.set_velocity_command(command, yaw_rate)
        drone.step(H)


def airborne(config: SimDroneConfig | None = None, yaw: float = 0.0) -> SimDrone:
    drone = SimDrone((1.0, 2.0, 0.0), yaw, config)
    drone.takeoff()
    fly(drone, 4.0)
    assert drone.phase == "fly"
    return drone


def test_takeoff_climbs_to_hover_height_and_ignores_commands():
    drone = SimDrone((0.0, 0.0, 0.0), 0.0)
    assert not drone.flying and not drone.armed
    drone.takeoff()
    for _ in range(100):  # 0.5 s into the climb: a sideways command is ignored
        drone.set_velocity_command([1.0, 0.0, 0.0], 0.0)
        drone.step(H)
    s = drone.state
    assert abs(s.position_in_world[0]) < 1e-9 and s.velocity_in_world[2] > 0.2
    fly(drone, 3.5)
    assert drone.state.position_in_world[2] == pytest.approx(drone.config.hover_height, abs=0.01)
    assert drone.flying and drone.armed and drone.phase == "fly"


def test_velocity_response_is_first_order_in_the_body_frame():
    """v(t) = v_c (1 - exp(-t / tau)) along the body's x rotated by the heading."""
    yaw = 0.6
    drone = airborne(yaw=yaw)
    t0 = drone.t
    command = np.array([0.4, 0.0, 0.0])
    for _ in range(60):
        drone.set_velocity_command(command, 0.0)
        drone.step(H)
        t = drone.t - t0
        expected = 0.4 * (1.0 - math.exp(-t / drone.config.tau))
        v = drone.state.velocity_in_world
        assert v[0] == pytest.approx(expected * math.cos(yaw), abs=1e-9)
        assert v[1] == pytest.approx(expected * math.sin(yaw), abs=1e-9)
    # accelerating forward tilts the nose down (positive pitch in FLU) and not sideways
    s = drone.state
    assert s.pitch > 0.02 and abs(s.roll) < 1e-9


def test_speed_and_acceleration_limits():
    config = SimDroneConfig()
    drone = airborne(config)
    v_before = drone.state.velocity_in_world.copy()
    drone.set_velocity_command([10.0, 10.0, 5.0], 10.0)
    drone.step(H)
    dv = drone.state.velocity_in_world - v_before
    assert np.linalg.norm(dv) / H <= config.max_acceleration + 1e-9
    fly(drone, 2.0, [10.0, 10.0, 5.0], 10.0)
    assert drone.state.yaw_rate == pytest.approx(config.max_yaw_rate, rel=1e-3)
    fly(drone, 3.0, [10.0, 10.0, 5.0], 0.0)  # a steady heading: the speed settles at the limit
    s = drone.state
    assert math.hypot(*s.velocity_in_world[:2]) == pytest.approx(config.max_speed_xy, rel=1e-3)
    assert s.velocity_in_world[2] == pytest.approx(config.max_speed_z, rel=1e-3)


def test_command_timeout_makes_it_hover():
    drone = airborne()
    fly(drone, 1.0, [0.5, 0.0, 0.0])
    assert drone.state.velocity_in_world[0] > 0.4
    fly(drone, 0.5 + 2.0)  # no more commands
    assert np.linalg.norm(drone.state.velocity_in_world) < 0.01


def test_land_descends_and_disarms_on_the_ground():
    drone = airborne()
    drone.land()
    fly(drone, 3.0)
    assert drone.state.position_in_world[2] == 0.0
    assert not drone.flying and not drone.armed


def test_steady_force_is_rejected_and_a_strong_one_drags_it():
    """Below the thrust margin the velocity loop's integrator holds the drone; above it
    the drone is pulled along at the force's excess acceleration."""
    config = SimDroneConfig()
    drone = airborne(config)
    drone.set_external_force([0.3, 0.0, 0.0])  # 3.3 m/s^2 < 4.5 m/s^2
    p0 = drone.state.position_in_world.copy()
    fly(drone, 6.0, [0.0, 0.0, 0.0])
    assert np.linalg.norm(drone.state.velocity_in_world) < 1e-3
    # pushed during the integrator's lag only: x = (F / m) tau tau_d
    # (V(s) = E(s) / (s + 1/tau), E(s) = d / (s + 1/tau_d), final value at s -> 0)
    displaced = drone.state.position_in_world - p0
    expected = 0.3 / config.mass * config.tau * config.disturbance_tau
    assert displaced[0] == pytest.approx(expected, rel=0.03)
    strong = config.mass * (config.max_acceleration + 2.0)
    drone.set_external_force([0.0, strong, 0.0])
    fly(drone, 2.0, [0.0, 0.0, 0.0])  # the thrust saturates against the pull ...
    v1 = drone.state.velocity_in_world[1]
    fly(drone, 1.0, [0.0, 0.0, 0.0])  # ... leaving (F / m - a_max) = 2 m/s^2 of drag
    assert drone.state.velocity_in_world[1] - v1 == pytest.approx(2.0, rel=0.02)


def test_tether_holds_it_at_the_wire_length():
    drone = airborne()
    centre = drone.state.position_in_world.copy()
    drone.set_tether(centre, 0.5)
    fly(drone, 4.0, [1.0, 0.0, 0.0])
    s = drone.state
    assert np.linalg.norm(s.position_in_world - centre) == pytest.approx(0.5, abs=1e-9)
    assert abs(s.velocity_in_world[0]) < 1e-9  # no outward velocity left
    drone.set_tether(None)
    fly(drone, 1.0, [1.0, 0.0, 0.0])
    assert np.linalg.norm(drone.state.position_in_world - centre) > 0.8


def test_odometry_without_noise_is_the_displacement_in_the_start_frame():
    yaw0 = 0.7
    drone = SimDrone((1.0, -2.0, 0.0), yaw0)
    drone.takeoff()
    fly(drone, 3.0)
    fly(drone, 3.0, [0.3, -0.2, 0.1], 0.3)
    s = drone.state
    position, yaw, velocity = drone.odometry()
    c, sn = math.cos(yaw0), math.sin(yaw0)
    R0 = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(position, R0.T @ (s.position_in_world - [1.0, -2.0, 0.0]), atol=1e-9)
    np.testing.assert_allclose(velocity, R0.T @ s.velocity_in_world, atol=1e-9)
    assert math.remainder(yaw - (s.yaw_in_world - yaw0), 2 * math.pi) == pytest.approx(0, abs=1e-9)


def test_odometry_drifts_with_distance_and_reading_it_draws_nothing():
    config = SimDroneConfig(gust_sigma=0.0)
    errors = []
    for seed in range(4):
        drone = SimDrone((0.0, 0.0, 0.0), 0.0, config, np.random.default_rng(seed))
        drone.takeoff()
        fly(drone, 3.0)
        for _ in range(3):  # a 1.2 m square, three times: ~14 m flown
            for v in ([0.6, 0, 0], [0, 0.6, 0], [-0.6, 0, 0], [0, -0.6, 0]):
                fly(drone, 2.0, v)
                drone.odometry()  # reads do not consume random numbers
        errors.append(np.linalg.norm(drone.odometry()[0] - drone.state.position_in_world))
    twin = SimDrone((0.0, 0.0, 0.0), 0.0, config, np.random.default_rng(3))
    twin.takeoff()
    fly(twin, 3.0)
    for _ in range(3):
        for v in ([0.6, 0, 0], [0, 0.6, 0], [-0.6, 0, 0], [0, -0.6, 0]):
            fly(twin, 2.0, v)
    assert np.linalg.norm(twin.odometry()[0] - twin.state.position_in_world) == errors[-1]
    # 1 % scale error, 0.3 deg/sqrt(s) heading walk, 1 cm/sqrt(m) walk over ~14 m: cm level
    assert 0.003 < np.median(errors) < 0.3


def test_bad_input_is_refused():
    with pytest.raises(ConfigError, match="SimDroneConfig.tau must be finite and > 0"):
        SimDroneConfig(tau=0.0)
    drone = SimDrone()
    with pytest.raises(ConfigError, match="velocity command must be 3 finite numbers"):
        drone.set_velocity_command([0.0, math.nan, 0.0], 0.0)
    with pytest.raises(ConfigError, match="step dt must be > 0"):
        drone.step(0.0)
    with pytest.raises(ConfigError, match="below the ground"):
        SimDrone((0.0, 0.0, -1.0), ground_height=0.0)


# -- the world's fleet and the in-process link ----------------------------------------


def pillar_env() -> Environment:
    tags = (AprilTagPlacement(3, "-x", 0.16, 1.5), AprilTagPlacement(4, "+y", 0.16, 1.5))
    pillar = Pillar("p", np.array([2.0, 0.0]), np.array([0.35, 0.70]), 0.8, 2.5, tags)
    return Environment(pillars=(pillar,))


def test_world_steps_its_drones_deterministically(robot):
    def run(seed, with_drone=True):
        world = SimWorld(robot, pillar_env(), seed=seed)
        if with_drone:
            drone = world.add_drone("d1", (0.5, 0.0, 0.0), 0.0)
            drone.takeoff()
        world.sleep_until(2.0)
        if with_drone:
            drone.set_velocity_command([0.3, 0.1, 0.0], 0.1)
        world.sleep_until(4.0)
        body = world.odometry.latest(world.now())
        d = world.drones["d1"].state if with_drone else None
        return world, d, body

    world, a, body_a = run(3)
    assert world.drones["d1"].t == pytest.approx(4.0, abs=1e-9)
    _, b, _ = run(3)
    _, c, _ = run(4)
    _, _, body_alone = run(3, with_drone=False)
    np.testing.assert_array_equal(a.position_in_world, b.position_in_world)
    assert not np.array_equal(a.position_in_world, c.position_in_world)  # gusts differ
    # the drone's streams leave the body's sensor streams alone
    np.testing.assert_array_equal(
        body_a.transform_camera_to_odom, body_alone.transform_camera_to_odom
    )
    with pytest.raises(ConfigError, match="drone 'd1' exists already"):
        world.add_drone("d1", (0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="whole number of world steps"):
        world.add_drone("d2", (0.0, 0.0, 0.0), config=SimDroneConfig(step=0.0025 + 1e-4))


def test_link_reports_odometry_and_renders_from_the_true_camera_pose(robot):
    env = pillar_env()
    world = SimWorld(robot, env, seed=1)
    drone = world.add_drone("d1", (0.9, 0.0, 0.0), 0.0)
    link = world.create_drone_link("d1", camera_scale=0.5, latency=0.1)
    assert isinstance(link, DroneLink)
    with pytest.raises(LinkError, match="link not connected"):
        link.state()
    link.connect()
    link.takeoff()
    world.sleep_until(3.0)
    while drone.state.position_in_world[2] < 1.5:  # climb, facing the pillar's -x face
        link.send_velocity(np.array([0.0, 0.0, 0.4]), 0.0)
        world.sleep_until(world.now() + 0.04)
    link.send_velocity(np.zeros(3), 0.0)
    world.sleep_until(world.now() + 1.0)
    assert link.frame() is not None  # the newest frame so far
    frames = []
    t0 = world.now()
    for k in range(1, 1001):
        world.sleep_until(t0 + k * 0.001)
        f = link.frame()
        if f is not None:
            frames.append(f)
    assert len(frames) == 30  # 30 Hz of simulated time
    last = frames[-1]
    assert last.t == pytest.approx(math.floor((world.now() - 0.1) * 30 + 1e-9) / 30)
    assert last.image.shape == (360, 480)
    detector = TagDetector(last.intrinsics, 0.16)
    seen = [d for d in detector.detect(last.image) if d.ok]
    assert [d.tag_id for d in seen] == [3]
    # the tag pose it saw puts the camera where the truth had it at the frame's time
    tag = next(t for t in tag_transforms_for_pillar(env.pillars[0]) if t.tag_id == 3)
    T_cam = tag.transform_tag_to_world @ np.linalg.inv(seen[0].transform_tag_to_camera)
    truth = drone.transform_camera_to_world_at(last.t)
    assert np.linalg.norm(T_cam[:3, 3] - truth[:3, 3]) < 0.01
    state = link.state()
    assert state.ok and state.flying and state.t == pytest.approx(world.now())
    # faults: hidden tags, then a lost link
    link.tags_hidden = True
    world.sleep_until(world.now() + 0.05)
    f = link.frame()
    assert f is not None and detector.detect(f.image) == []
    link.lost = True
    world.sleep_until(world.now() + 0.1)
    assert link.frame() is None
    assert not link.state().ok
    link.send_velocity(np.array([1.0, 0.0, 0.0]), 0.0)  # not delivered
    world.sleep_until(world.now() + 0.3)
    assert np.linalg.norm(drone.state.velocity_in_world[:2]) < 0.05
