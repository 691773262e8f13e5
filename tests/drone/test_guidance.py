"""Guidance: PID commands, and in closed loop on rendered images that it follows what it sees.

The closed-loop tests fly a :class:`sim.drones.SimDrone` (no robot body: a small clock
steps it) through :class:`sim.drone_link.SimDroneLink`, with the camera at 240 x 180
(Tello intrinsics scaled by 0.25) and 0.16 m tags to keep them fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cubix_mission.environment import AprilTagPlacement, Pillar
from cubix_mission.errors import ConfigError
from drone.estimator import TagMap
from drone.guidance import FlightPhase, GuidanceConfig, PositionController, WrapFlight
from drone.pilot import Pilot
from drone.wrap_path import Section
from sim.camera import PlacedTag, TagRenderer, pillar_surfaces, tag_transforms_for_pillar
from sim.drone_link import SimDroneLink
from sim.drones import SimDrone

HEIGHT = 1.9
TAGS = tuple(
    AprilTagPlacement(i, f, 0.16, HEIGHT + 0.1) for i, f in enumerate(["+x", "-x", "+y", "-y"])
)
PILLAR = Pillar("pa", np.array([0.0, 1.5]), np.array([0.35, 0.70]), 1.2, 2.6, TAGS)
SECTION = Section.from_size(PILLAR.size)


def test_position_controller_commands_in_the_body_frame_within_limits():
    config = GuidanceConfig()
    control = PositionController(config)
    # facing +y (yaw 90 deg): a pillar-frame +y error is a forward (body +x) command
    v, rate = control.command(
        0.04, np.zeros(3), math.pi / 2, np.array([0, 0.1, 0]), np.zeros(3), 0.0
    )
    np.testing.assert_allclose(v, [config.kp * 0.1, 0.0, 0.0], atol=1e-12)
    assert rate == pytest.approx(
        -config.kp_yaw * math.pi / 2
        if config.kp_yaw * math.pi / 2 < config.max_yaw_rate
        else -config.max_yaw_rate
    )
    v, _ = control.command(0.04, np.zeros(3), 0.0, np.array([5.0, 5.0, 5.0]), np.zeros(3), 0.0)
    assert math.hypot(v[0], v[1]) == pytest.approx(config.max_speed_xy)
    assert v[2] == pytest.approx(config.max_speed_z)
    with pytest.raises(ConfigError, match=r"command_rate_hz must be in \[5, 100\] Hz"):
        GuidanceConfig(command_rate_hz=200.0)


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def fly(tags_shift=(0.0, 0.0, 0.0), prior_error=(0.0, 0.0, 0.0), hidden=False, wrap_time=12.0):
    """Take off at (0.4, 0.2), fly the approach and ``wrap_time`` of the wrap's sweep
    (truth and estimates in the pillar frame are recorded on the sweep).

    ``tags_shift`` moves the rendered tags (what the camera sees) away from the tag
    map; ``prior_error`` is the error of the start pose the pilot believes."""
    clock = Clock()
    start = np.array([0.4, 0.2, 0.0])
    drone = SimDrone(start, math.pi / 2, rng=np.random.default_rng(1))
    shift = np.eye(4)
    shift[:3, 3] = tags_shift
    seen = [
        PlacedTag(t.tag_id, t.size, shift @ t.transform_tag_to_world)
        for t in tag_transforms_for_pillar(PILLAR)
    ]
    intrinsics = SimDroneLink.default_intrinsics(0.25)
    link = SimDroneLink(
        drone,
        clock,
        TagRenderer(intrinsics, seen, pillar_surfaces(PILLAR)),
        rng=np.random.default_rng(2),
    )
    link.tags_hidden = hidden
    link.connect()
    pilot = Pilot(link, drone.config.transform_camera_to_body, start + prior_error, math.pi / 2)
    tag_map = TagMap.from_pillar(PILLAR)
    estimator = pilot.estimator_for(tag_map)
    flight = WrapFlight(
        estimator,
        pilot.guidance,
        height=HEIGHT,
        clearance=0.45,
        robot_xy=tag_map.pillar_from_world([0.0, 0.0, 0.0])[:2],
    )
    link.takeoff()
    truth, estimates = [], []
    t_wrap = None
    while clock.t < 60.0 and not flight.done:
        if drone.phase == "fly" and pilot.flight is None:
            pilot.fly(flight)
        record = pilot.tick()
        for _ in range(8):  # 25 Hz commands, 5 ms drone steps
            drone.step(0.005)
            clock.t += 0.005
        on_sweep = flight.phase is FlightPhase.WRAP and (
            flight.follower.sigma > flight.plan.path.lengths[0] + 0.3
        )
        if on_sweep:
            t_wrap = clock.t if t_wrap is None else t_wrap
            truth.append(tag_map.pillar_from_world(drone.state.position_in_world))
            estimates.append(record.estimate[0])
            if clock.t - t_wrap > wrap_time:
                break
    return flight, np.array(truth), np.array(estimates), drone, tag_map


def test_the_path_follows_the_tags_it_sees_not_the_map():
    """Rendered tags moved 0.2 m along x from where the map has them: the drone wraps the
    pillar it *sees* (at the shifted tags) at its clearance, so its true distance to the
    real section is off by up to the shift; an unshifted run keeps the clearance."""
    shift = np.array([0.2, 0.0, 0.0])
    flight, truth, est, _, _ = fly(tags_shift=shift)
    assert flight.phase is FlightPhase.WRAP and len(truth) > 100
    seen_distance = np.array([SECTION.distance(p[:2] - shift[:2]) for p in truth])
    real_distance = np.array([SECTION.distance(p[:2]) for p in truth])
    # what it saw: the clearance (0.45 m) within the tracking error
    assert np.abs(seen_distance - 0.45).max() < 0.06
    # the real pillar: off by the shift on the faces normal to x
    assert np.abs(real_distance - 0.45).max() > 0.15
    # its estimate is of the seen frame: estimate - truth is the shift
    np.testing.assert_allclose(np.median(est - truth, axis=0), -shift, atol=0.03)
    flight0, truth0, _, _, _ = fly()
    assert np.abs(np.array([SECTION.distance(p[:2]) for p in truth0]) - 0.45).max() < 0.06


def test_a_blind_drone_flies_on_its_prior_and_fails_the_approach():
    """Tags hidden the whole approach and a start pose believed 0.3 m off: the drone goes
    where odometry and the prior say (0.3 m off the true approach point) and the flight
    fails with a clear message after the search."""
    flight, _, _, drone, tag_map = fly(prior_error=(0.3, 0.0, 0.0), hidden=True)
    assert flight.phase is FlightPhase.FAILED
    assert "no AprilTag of pa seen during the approach" in flight.message
    believed_target = flight._approach_point()
    true = tag_map.pillar_from_world(drone.state.position_in_world)
    # it believes it is at the approach point; in truth it is off by the prior's error
    np.testing.assert_allclose(true[:2] + [0.3, 0.0], believed_target[:2], atol=0.1)
