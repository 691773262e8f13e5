"""Golden trajectories of the physics step, and the scenarios that drive them.

``python -m tests.sim.record_golden`` writes ``tests/sim/data/golden_step.npz``.
The committed file was recorded from the numpy implementation of the step
(``sim.integrator`` before the compiled kernel replaced it), on commit 4488eb7;
``tests/sim/test_physics_kernel.py`` replays the same scenarios on the current
code and compares. Do not re-record unless the physics is meant to change, and
then say so in the commit.

Each scenario builds a world and a per-step driver ``drive(world, k)`` called
before step ``k``; every ``EVERY`` steps the recorder keeps the time, pose, twist,
drum rates, free lengths, tensions, winch currents and the contact normal
forces (sum and count); at the end, the events.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from cubix_mission.environment import Environment, Payload, Platform
from cubix_mission.interfaces import WinchMode
from cubix_mission.robot import load_robot
from sim import SimWorld

CURRENT, BRAKE, PAYOUT, OFF = (int(m) for m in WinchMode)
EVERY = 10
DATA = Path(__file__).parent / "data" / "golden_step.npz"
FRAME = np.array(
    [[sx * 0.5, sy * 0.5, z] for z in (1.0, 0.0) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
)

Driver = Callable[[SimWorld, int], None]


def _robot():
    """The shipped robot on the constant-radius drum and the gear as efficient both ways
    the golden file was recorded with (the description's layered-drum law and back-drive
    efficiency came later; their closed forms are tested in tests/sim/test_reality.py and
    tests/cubix_mission/test_drum_law.py)."""
    robot = load_robot("cubix")
    winch = replace(robot.winch, drum_radius_growth=0.0, efficiency_backdrive=0.0)
    return robot.with_overrides(winch=winch)


def _current_8wires() -> tuple[SimWorld, Driver, int]:
    """Suspended on 8 wires, all CURRENT with varying currents; fault scales; a gust;
    winch 3 switched to PAYOUT half way."""
    world = SimWorld(_robot(), Environment(), start_position=(0.05, -0.03, 0.5))
    for i in range(8):
        world.attach_wire(i, FRAME[i], slack=0.0 if i < 4 else -0.001)
    s = world.model_scale
    s.winch_efficiency[0] = 0.8
    s.winch_friction[1] = 1.5
    s.wire_stiffness = 0.9
    world.winches.current_limit_scale[2] = 0.3
    world.winches.refresh()
    freq = 0.5 + 0.3 * np.arange(8)

    def drive(w: SimWorld, k: int) -> None:
        t = k * w.dt
        currents = np.where(np.arange(8) < 4, 0.55, 0.2) + 0.12 * np.sin(2.0 * np.pi * freq * t)
        modes = np.full(8, CURRENT)
        if k >= 1500:
            modes[3] = PAYOUT
        w.set_winch_command(currents, modes, 2.5)
        w.external_wrench_in_world[:] = (1.5, -0.5, 0.0, 0.0, 0.1, 0.0) if 800 <= k < 900 else 0.0

    return world, drive, 3000


def _ground_drop_braked() -> tuple[SimWorld, Driver, int]:
    """Dropped tumbling onto the ground, all drums braked: impacts, friction, rest."""
    world = SimWorld(
        _robot(),
        Environment(),
        start_position=(0.3, -0.2, 0.6),
        start_rpy=(0.3, 0.2, 0.5),
    )
    return world, lambda w, k: None, 3000


def _ground_pull_slide() -> tuple[SimWorld, Driver, int]:
    """On the ground, two wires pull horizontally with 1.5 mu m g: Coulomb sliding."""
    world = SimWorld(_robot(), Environment())
    exits = world.wires.exit_points_in_world(world.rotation, world.position)
    for i in (4, 7):
        world.attach_wire(i, exits[i] + [3.0, 0.0, 0.0], slack=0.0)
    robot = world.robot
    force = 1.5 * world.environment.ground.friction * robot.mass * 9.80665 / 2.0
    currents = np.zeros(8)
    currents[[4, 7]] = force * robot.winch.amps_per_newton
    modes = np.full(8, BRAKE)
    modes[[4, 7]] = CURRENT
    world.set_winch_command(currents, modes, 2.0)
    return world, lambda w, k: None, 2000


def _slack_and_break() -> tuple[SimWorld, Driver, int]:
    """Two undamped braked wires caught after a 1 m fall (they break above 1000 N), a third
    one slack until it catches the body later."""
    robot = _robot()
    undamped = robot.with_overrides(wire=replace(robot.wire, axial_damping=0.0))
    world = SimWorld(undamped, Environment(), start_position=(0.0, 0.0, 3.0))
    exits = world.wires.exit_points_in_world(world.rotation, world.position)
    for i in (0, 2):
        world.attach_wire(i, exits[i] + [0.0, 0.0, 0.2], slack=1.0)
    world.attach_wire(1, exits[1] + [0.3, 0.0, 0.2], slack=1.6)
    return world, lambda w, k: None, 1500


def _end_stops() -> tuple[SimWorld, Driver, int]:
    """Free drums at full current: 0-3 pay out into the 5.3 m end, 4-7 wind in to 0."""
    world = SimWorld(_robot(), Environment(), initial_payout=5.2)
    world.L0[4:] = 0.1
    world._L0_previous[4:] = 0.1
    world.set_winch_command(np.array([-3.0] * 4 + [3.0] * 4), np.full(8, CURRENT), 2.0)
    return world, lambda w, k: None, 1000


def _payout_drag() -> tuple[SimWorld, Driver, int]:
    """A moving anchor drags wire 4 off a PAYOUT drum while the body rests on the ground."""
    world = SimWorld(_robot(), Environment())
    exit_point = world.wires.exit_points_in_world(world.rotation, world.position)[4]
    anchor = exit_point + np.array([1.0, 0.0, 0.0])
    world.attach_wire(4, anchor, slack=0.0)
    modes = np.full(8, BRAKE)
    modes[4] = PAYOUT
    world.set_winch_command(np.zeros(8), modes, 3.0)

    def drive(w: SimWorld, k: int) -> None:
        t = k * w.dt
        w.move_anchor(4, anchor + [0.1 * t, 0.0, 0.0], (0.1, 0.0, 0.0))

    return world, drive, 2000


def _platform_payload() -> tuple[SimWorld, Driver, int]:
    """Hooked box set down on a platform (2 substeps, mass and friction faults), released."""
    env = Environment(
        platforms=(Platform("table", np.array([1.0, 0.0, 0.3]), np.array([0.5, 0.5])),),
        payloads=(Payload("box", np.array([0.0, 0.0, 0.5]), np.array([0.2, 0.2, 0.2]), 1.0),),
    )
    world = SimWorld(
        _robot(),
        env,
        start_position=(1.0, 0.0, 0.3 + 0.1 + 0.23 + 0.05),
        start_rpy=(0.02, -0.01, 0.1),
        substeps=2,
    )
    world.payloads["box"].position[:] = [1.0, 0.0, 0.45]
    world.attach_payload("box", max_distance=0.1)
    world.model_scale.contact_friction = 0.8

    def drive(w: SimWorld, k: int) -> None:
        if k == 300:
            w.model_scale.mass = 1.1
        if k == 700:
            w.release_payload()

    return world, drive, 1200


SCENARIOS: dict[str, Callable[[], tuple[SimWorld, Driver, int]]] = {
    "current_8wires": _current_8wires,
    "ground_drop_braked": _ground_drop_braked,
    "ground_pull_slide": _ground_pull_slide,
    "slack_and_break": _slack_and_break,
    "end_stops": _end_stops,
    "payout_drag": _payout_drag,
    "platform_payload": _platform_payload,
}


def _sample(world: SimWorld) -> np.ndarray:
    truth = world.truth()
    forces = truth["contact_forces"]
    return np.concatenate(
        [
            [world.now()],
            world.position,
            world.rotation.ravel(),
            world.twist_in_world,
            world.paid_out_rates,
            world.L0,
            world.wires.tensions,
            world.winches.currents,
            [float(np.sum(forces)), float(len(forces))],
        ]
    )


#: column slices of a recorded row
COLUMNS = {
    "t": slice(0, 1),
    "position": slice(1, 4),
    "rotation": slice(4, 13),
    "twist": slice(13, 19),
    "rates": slice(19, 27),
    "L0": slice(27, 35),
    "tensions": slice(35, 43),
    "currents": slice(43, 51),
    "contact": slice(51, 53),
}


def run(name: str) -> tuple[np.ndarray, list[dict]]:
    """Run scenario ``name``; returns the rows (one per ``EVERY`` steps) and the events."""
    world, drive, steps = SCENARIOS[name]()
    rows = [_sample(world)]
    for k in range(steps):
        drive(world, k)
        world.step()
        if (k + 1) % EVERY == 0:
            rows.append(_sample(world))
    return np.array(rows), world.events


def main() -> None:
    out = {}
    for name in SCENARIOS:
        rows, events = run(name)
        out[name] = rows
        out[f"{name}_events"] = np.array(json.dumps(events))
        print(name, rows.shape, len(events), "events")
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **out)


if __name__ == "__main__":
    main()
