"""Penalty contact: resting on the ground and platforms, friction, payload boxes."""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.environment import Environment, Ground, Payload, Platform
from cubix_mission.interfaces import WinchCommand, WinchMode
from cubix_mission.spatial import rpy_from_matrix
from sim import SimRobot, SimWorld
from sim.body import GRAVITY
from sim.contact import PLATFORM_DEPTH, Surfaces
from sim.wires import SimError

PLATFORM = Platform("table", np.array([1.0, 0.0, 0.3]), np.array([0.5, 0.5]))
BOX = Payload("box", np.array([0.0, 0.0, 0.5]), np.array([0.2, 0.2, 0.2]), 1.0)


def test_dropped_cube_comes_to_rest_flat_at_the_penetration_the_stiffness_gives(robot):
    """Dropped tumbling from 0.6 m: rests flat on four corners at z = size/2 - m g / (4 k)
    (0.055 mm) within 1e-7 m, the corner forces sum to m g, and nothing creeps over 5 s."""
    env = Environment()
    world = SimWorld(robot, env, start_position=(0.3, -0.2, 0.6), start_rpy=(0.3, 0.2, 0.5))
    world.sleep_until(2.0)
    penetration = robot.mass * GRAVITY / (4.0 * env.ground.stiffness)
    assert penetration < 1e-3
    assert world.position[2] == pytest.approx(0.5 * robot.size - penetration, abs=1e-7)
    roll, pitch, _ = rpy_from_matrix(world.rotation)
    assert abs(roll) < 1e-9 and abs(pitch) < 1e-9
    forces = world.truth()["contact_forces"]
    assert len(forces) == 4
    assert sum(forces) == pytest.approx(robot.mass * GRAVITY, rel=1e-9)
    rest = world.transform_body_to_world
    world.sleep_until(7.0)
    np.testing.assert_allclose(world.transform_body_to_world, rest, atol=1e-9)
    onsets = [e for e in world.events if e["kind"] == "contact_onset"]
    assert len(onsets) == 1 and onsets[0]["surface"] == "ground"
    assert 0.25 < onsets[0]["t"] < 0.35  # the lowest corner falls ~0.4 m


def _pull_on_ground(robot, fraction: float):
    """Winches 4 and 7 (lower +x edge) pull horizontally with fraction * mu m g in total."""
    env = Environment()
    world = SimWorld(robot, env)
    backend = SimRobot(world)
    exits = world.wires.exit_points_in_world(world.rotation, world.position)
    for i in (4, 7):
        world.attach_wire(i, exits[i] + [3.0, 0.0, 0.0], slack=0.0)
    force = fraction * env.ground.friction * robot.mass * GRAVITY / 2.0
    currents = np.zeros(8)
    currents[[4, 7]] = force * robot.winch.amps_per_newton
    modes = np.full(8, int(WinchMode.BRAKE))
    modes[[4, 7]] = int(WinchMode.CURRENT)
    backend.command(WinchCommand(currents, modes))
    return world, env


def test_friction_holds_below_mu_n_with_the_regularised_creep(robot):
    """Half of mu m g: the body only creeps, at the regularised law's speed
    v = eps F / sqrt((mu N)^2 - F^2) (within 5 %), below 1 mm/s."""
    world, env = _pull_on_ground(robot, 0.5)
    world.sleep_until(1.0)
    x0 = world.position[0]
    world.sleep_until(2.0)
    creep = world.position[0] - x0
    pull = sum(world.truth()["tensions"])
    mu_n = env.ground.friction * robot.mass * GRAVITY
    expected = world.contact.friction_band * pull / np.sqrt(mu_n**2 - pull**2)
    assert creep == pytest.approx(expected, rel=0.05)
    assert 0.0 < creep < 1e-3


def test_friction_slides_above_mu_n_with_coulomb_friction(robot):
    """1.5 mu m g: the body slides; the friction impulse (wire impulse minus momentum
    gained minus air drag) over 0.3 s of sliding is mu m g t within 0.5 %."""
    world, env = _pull_on_ground(robot, 1.5)
    world.sleep_until(0.1)
    v0, t0, impulse, drag = world.twist_in_world[0], world.now(), 0.0, 0.0
    for k in range(1, 301):
        world.sleep_until(t0 + k * 0.001)
        impulse += sum(world.truth()["tensions"]) * 0.001
        drag += world.aero_linear_damping * world.twist_in_world[0] * 0.001
    assert world.twist_in_world[0] > 0.1  # sliding
    friction = impulse - robot.mass * (world.twist_in_world[0] - v0) - drag
    mu_n = env.ground.friction * robot.mass * GRAVITY
    assert friction == pytest.approx(mu_n * 0.3, rel=5e-3)


def test_surfaces_pick_the_platform_top_within_its_extent():
    surfaces = Surfaces(Environment(ground=Ground(height=0.05), platforms=(PLATFORM,)))
    points = np.array(
        [
            [1.0, 0.0, 0.31],  # above the top
            [1.2, 0.2, 0.3 - 0.5 * PLATFORM_DEPTH],  # slightly into it
            [1.0, 0.0, 0.3 - 2.0 * PLATFORM_DEPTH],  # far below the top: not on it
            [1.3, 0.0, 0.31],  # outside the extent
        ]
    )
    height, index = surfaces.support(points)
    np.testing.assert_allclose(height, [0.3, 0.3, 0.05, 0.05])
    assert [surfaces.names[i] for i in index] == ["table", "table", "ground", "ground"]


def test_payload_rests_until_hooked_then_is_carried_and_set_down_on_a_platform(robot):
    """The box settles on the ground at start; hooked, its mass joins the body and its
    corners rest on the ground (total contact force = (m + m_box) g); released on the
    platform it stays on the platform top."""
    env = Environment(platforms=(PLATFORM,), payloads=(BOX,))
    world = SimWorld(robot, env, start_position=(0.0, 0.0, 0.1 + 0.23))
    np.testing.assert_allclose(world.payload_pose("box")[:3, 3], [0.0, 0.0, 0.1])
    world.attach_payload("box")
    assert world.mass_properties.mass == pytest.approx(robot.mass + 1.0)
    world.sleep_until(1.0)
    total = (robot.mass + 1.0) * GRAVITY
    assert sum(world.truth()["contact_forces"]) == pytest.approx(total, rel=1e-6)
    penetration = total / (4.0 * env.ground.stiffness)
    assert world.position[2] == pytest.approx(0.33 - penetration, abs=1e-6)
    assert world.truth()["payloads"]["box"]["hooked"] is True

    # Carried over the platform and set down (dropped from 5 cm) on its top.
    world2 = SimWorld(robot, env, start_position=(1.0, 0.0, 0.3 + 0.1 + 0.23 + 0.05))
    world2.payloads["box"].position[:] = [1.0, 0.0, 0.45]  # put the box under the hook
    world2.attach_payload("box")
    world2.sleep_until(1.0)
    pose = world2.payload_pose("box")
    assert pose[2, 3] == pytest.approx(0.3 + 0.1, abs=1e-4)  # box bottom on the table
    assert any(e["kind"] == "contact_onset" and e["surface"] == "table" for e in world2.events)
    assert world2.release_payload() == "box"
    world2.sleep_until(1.5)
    assert world2.payload_pose("box")[2, 3] == pytest.approx(0.4, abs=1e-9)
    assert world2.truth()["payloads"]["box"]["hooked"] is False
    assert world2.mass_properties.mass == pytest.approx(robot.mass)


def test_hooking_keeps_the_momentum(robot):
    """Hooking a resting box while falling: v_after = m / (m + m_box) v_before."""
    env = Environment(payloads=(BOX,))
    world = SimWorld(
        robot, env, start_position=(0.0, 0.0, 0.36), aero_linear_damping=0.0,
        aero_angular_damping=0.0,
    )  # fmt: skip
    world.sleep_until(0.05)
    v_before = world.twist_in_world
    world.attach_payload("box")
    np.testing.assert_allclose(
        world.twist_in_world, v_before * robot.mass / (robot.mass + 1.0), atol=1e-12
    )


def test_payload_errors(robot):
    env = Environment(payloads=(BOX,))
    world = SimWorld(robot, env, start_position=(0.5, 0.0, 0.33))
    with pytest.raises(SimError, match=r"box centre is 0\.500 m from the hook point"):
        world.attach_payload("box")
    with pytest.raises(SimError, match="unknown payload 'crate'; free payloads: \\['box'\\]"):
        world.attach_payload("crate")
    with pytest.raises(SimError, match="no payload is hooked"):
        world.release_payload()
    with pytest.raises(SimError, match="unknown payload 'crate'"):
        world.payload_pose("crate")
    world.attach_payload("box", max_distance=1.0)
    with pytest.raises(SimError, match="'box' is already hooked"):
        world.attach_payload("box")
