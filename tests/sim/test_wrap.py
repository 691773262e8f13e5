"""sim.wrap: contacts and winding round a pillar, payout, catch / slip, release, unwrap.

A scripted stand-in moves the wire's end exactly along planned paths, so the wire
model is checked against the planner's independent winding prediction
(drone.wrap_path.winding_along: supporting corners, not a contact stack).
The winch is the shipped one with its gear as efficient both ways (a back-driven
gear's held tension is anywhere up to ~2x its command; tests/cubix_mission/
test_drum_law.py), so a commanded tension is the tension held.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cubix_mission.environment import Environment, Pillar
from cubix_mission.interfaces import WinchMode
from drone.wrap_path import Section, plan_unwrap, plan_wrap, winding_along
from sim import SimWorld
from sim.wires import SimError
from sim.wrap import WireWrap, WrapState

PILLAR = Pillar("pa", np.array([0.0, 1.2]), np.array([0.35, 0.70]), 0.5, 2.4)
ORIGIN = np.array([0.0, 1.2, 0.0])
SECTION = Section.from_size(PILLAR.size)
HEIGHT = 1.8
WINCH = 0


@pytest.fixture(scope="module")
def robot(robot):
    """The shipped robot, its gear as efficient both ways (module docstring)."""
    return robot.with_overrides(winch=replace(robot.winch, efficiency_backdrive=0.0))


class ScriptedEnd:
    """The drone side of a WireWrap, moved by the test."""

    def __init__(self, position) -> None:
        self.name = "end"
        self.position = np.asarray(position, dtype=float)
        self.force = np.zeros(3)
        self.tether = None

    @property
    def position_in_world(self):
        return self.position.copy()

    def set_external_force(self, force) -> None:
        self.force = np.asarray(force, dtype=float)

    def set_tether(self, centre=None, length=0.0) -> None:
        self.tether = None if centre is None else (np.asarray(centre), length)


def command(world, mode, newtons=0.0, payout=0.3):
    n = world.num_winches
    modes = np.full(n, int(WinchMode.BRAKE))
    modes[WINCH] = int(mode)
    currents = np.zeros(n)
    currents[WINCH] = world.robot.winch.amps_per_newton * newtons
    world.set_winch_command(currents, modes, payout)


def setup(robot, direction=1, turns=1.0):
    world = SimWorld(robot, Environment(pillars=(PILLAR,)), seed=0)
    exit_point = world.rotation @ robot.exit_points_in_body[WINCH] + world.position
    robot_xy = (exit_point - ORIGIN)[:2]
    start = np.array([0.4, 0.3, HEIGHT]) - ORIGIN
    plan = plan_wrap(
        SECTION, 0.4, HEIGHT, start, robot_xy, direction, 2 * math.pi * turns + math.radians(40)
    )
    end = ScriptedEnd(start + ORIGIN)
    wrap = WireWrap(world, WINCH, end)
    world.fleet.wraps[WINCH] = wrap
    world.L0[WINCH] = np.linalg.norm(end.position - exit_point)
    command(world, WinchMode.PAYOUT)
    return world, wrap, end, plan, robot_xy


def follow(world, wrap, end, path, speed=0.2, physics=False):
    """Move the end along ``path`` at ``speed`` [m/s]; with ``physics`` the world steps
    in between (drum, wires), else only the wire geometry is updated."""
    h = 0.005
    samples = []
    for sigma in np.arange(0.0, path.length, speed * h):
        end.position = path.sample(sigma)[0] + ORIGIN
        wrap.update(h)
        if physics:
            for _ in range(round(h / world.dt)):
                world.step()
        samples.append((end.position[:2] - ORIGIN[:2], wrap.winding, wrap.path_length))
    return samples


def run(world, wrap, seconds):
    for _ in range(round(seconds / world.dt)):
        world.step()
        if world._k % 5 == 0:
            wrap.update(0.005)


@pytest.mark.parametrize("direction", [1, -1])
def test_winding_and_first_contact_match_the_planners_prediction(robot, direction):
    world, wrap, end, plan, robot_xy = setup(robot, direction)
    command(world, WinchMode.BRAKE)
    samples = follow(world, wrap, end, plan.path, speed=1.0)
    points = np.array([s[0] for s in samples])
    predicted = winding_along(SECTION, robot_xy, points, direction)
    simulated = np.array([s[1] for s in samples])
    np.testing.assert_allclose(simulated, predicted, atol=math.radians(0.5))
    assert wrap.winding >= 2 * math.pi + math.radians(39.0)
    assert wrap.sign == direction
    np.testing.assert_allclose(wrap.contacts[0].point[:2] - ORIGIN[:2], plan.first_contact)


def test_payout_follows_the_path_up_to_the_winding_speed(robot):
    world, wrap, end, plan, _ = setup(robot)
    command(world, WinchMode.BRAKE)
    follow(world, wrap, end, plan.path, speed=1.0)  # geometry only: wound round the pillar
    world.L0[WINCH] = wrap.path_length
    command(world, WinchMode.PAYOUT)
    start = end.position.copy()
    away = np.array([0.6, 0.8, 0.0])  # straight out along (0.6, 0.8), first at 0.2 m/s ...
    for k in range(400):
        end.position = start + away * 0.2 * 0.005 * (k + 1)
        wrap.update(0.005)
        for _ in range(5):
            world.step()
    # the drum pays out the path, the end is pulled towards the last contact at 0.3 N
    assert world.L0[WINCH] == pytest.approx(wrap.path_length, abs=0.005)
    towards = wrap.contacts[-1].point - end.position
    np.testing.assert_allclose(end.force, 0.3 * towards / np.linalg.norm(towards))
    # ... then at 0.6 m/s: the drum cannot follow faster than the winding speed, and the
    # wire holds the end back (its tether is the paid-out length)
    L0 = world.L0[WINCH]
    start = end.position.copy()
    for k in range(200):
        end.position = start + away * 0.6 * 0.005 * (k + 1)
        wrap.update(0.005)
        for _ in range(5):
            world.step()
    rate = (world.L0[WINCH] - L0) / 1.0
    assert rate == pytest.approx(robot.winch.winding_speed, rel=0.05)
    centre, length = end.tether
    behind = wrap.path_length - np.linalg.norm(end.position - centre)
    assert behind + length == pytest.approx(world.L0[WINCH], abs=0.02)


def test_tension_up_catches_a_full_turn_and_the_encoder_does_not_jump(robot):
    world, wrap, end, plan, _ = setup(robot)
    command(world, WinchMode.BRAKE)
    follow(world, wrap, end, plan.path, speed=1.0)
    world.L0[WINCH] = wrap.path_length + 0.005  # paid out as the payout loop would have
    world.step()
    encoder_before = world.encoder_readings()[0][WINCH]
    command(world, WinchMode.CURRENT, newtons=10.0)
    h = 0.005
    wrap.update(h)
    assert wrap.state is WrapState.ANCHORED
    anchor = np.array([*(plan.first_contact + ORIGIN[:2]), HEIGHT])
    np.testing.assert_allclose(world.wires.anchors_in_world[WINCH], anchor, atol=1e-9)
    assert world.encoder_readings()[0][WINCH] == pytest.approx(encoder_before, abs=1e-6)
    run(world, wrap, 3.0)
    # 3 s later: the free length is the exit-to-anchor distance, the wire holds ~10 N
    exit_point = world.rotation @ robot.exit_points_in_body[WINCH] + world.position
    assert world.L0[WINCH] == pytest.approx(np.linalg.norm(anchor - exit_point), abs=0.01)
    assert world.wires.tensions[WINCH] == pytest.approx(10.0, abs=1.5)
    caught = [e for e in world.events if e["kind"] == "anchor_caught"]
    assert len(caught) == 1 and caught[0]["winding"] >= 2 * math.pi
    # release: the payout loop slackens it, the anchor drops, the loop is still round the pillar
    command(world, WinchMode.PAYOUT)
    run(world, wrap, 2.0)
    assert wrap.state is WrapState.CARRIED and wrap.contacts
    assert [e["kind"] for e in world.events].count("anchor_released") == 1
    # flying the loop back unwinds it completely
    back = plan_unwrap(plan, end.position - ORIGIN)
    follow(world, wrap, end, back.path, speed=1.0)
    assert wrap.winding == 0.0 and not wrap.contacts


def test_too_few_turns_slip_at_tension_up(robot):
    world, wrap, end, plan, _ = setup(robot, turns=0.75)
    command(world, WinchMode.BRAKE)
    follow(world, wrap, end, plan.path, speed=1.0)
    assert math.radians(300) < wrap.winding < 2 * math.pi
    command(world, WinchMode.CURRENT, newtons=10.0)
    wrap.update(0.005)
    assert wrap.state is WrapState.CARRIED and not wrap.contacts
    (slip,) = [e for e in world.events if e["kind"] == "anchor_slipped"]
    assert slip["winding"] == pytest.approx(wrap.max_winding)
    assert not world.wires.attached[WINCH]


def test_a_wire_passing_below_a_hanging_pillar_does_not_touch_it(robot):
    world = SimWorld(robot, Environment(pillars=(PILLAR,)), seed=0)
    end = ScriptedEnd([0.0, 3.0, 0.6])  # beyond the pillar, low: the wire runs under it
    wrap = WireWrap(world, WINCH, end)
    wrap.update(0.005)
    assert not wrap.contacts
    end.position = np.array([0.0, 3.0, HEIGHT + 1.5])  # high: through the pillar's height
    wrap.update(0.005)
    assert [c.corner for c in wrap.contacts] == [0, 1]  # over both east corners


def test_carry_wire_checks(robot):
    world = SimWorld(robot, Environment(pillars=(PILLAR,)), seed=0)
    world.add_drone("d1", (0.4, 0.3, 0.0))
    world.carry_wire(1, "d1")
    assert world.L0[1] == pytest.approx(
        np.linalg.norm([0.4, 0.3, 0.0] - (robot.exit_points_in_body[1] + world.position))
    )
    with pytest.raises(SimError, match="wire 1 is already carried by drone d1"):
        world.carry_wire(1, "d1")
    world.attach_wire(2, (1.0, 1.0, 2.0))
    with pytest.raises(SimError, match="wire 2 is tied to an anchor"):
        world.carry_wire(2, "d1")
