"""Drones that can hit things (sim.drone_contact): pillars, each other, the ceiling.

The fleet is driven without a robot (a stub world: clock, environment, seed, events),
so each test takes well under a second. Tolerances:

- penetration: pymunk's slop (``DroneContactConfig.slop``, 1 mm) plus the distance
  the drone covers in one 5 ms step at its approach speed (pymunk finds a contact
  after the step's position update and corrects it over the next steps); steady
  pushing settles within the slop plus 0.5 mm;
- no contact: the trajectory equals the pre-contact model's, recorded before
  sim.drone_contact existed (tests/sim/data/drone_free_flight.npz, every 5th step of
  ``free_flight``), to 1e-12 m (measured: identical).
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from cubix_mission.cli import main
from cubix_mission.environment import Environment, Pillar
from cubix_mission.log import LogReader
from sim.drone_contact import TELLO_RADIUS, DroneContactConfig
from sim.drones import SimDroneConfig
from sim.fleet import DroneFleet

H = SimDroneConfig().step  #: the stub world's step: the drones' own
RECORDED_STEP = 0.005  #: the step of the recorded free flight
R = TELLO_RADIUS
SLOP = DroneContactConfig().slop
DATA = Path(__file__).parent / "data" / "drone_free_flight.npz"
ROOT = Path(__file__).resolve().parents[2]


def stub_world(env: Environment, seed: int = 7, dt: float = H) -> SimpleNamespace:
    world = SimpleNamespace(dt=dt, environment=env, seed=seed, t=0.0, events=[])
    world.now = lambda: world.t
    return world


def advance(fleet: DroneFleet, world, seconds: float, commands=None, watch=None) -> None:
    """Step the fleet; ``commands``: name -> velocity (FLU) re-sent every step."""
    for _ in range(round(seconds / H)):
        for name, v in (commands or {}).items():
            fleet.drones[name].set_velocity_command(v, 0.0)
        world.t += H
        fleet.step()
        if watch is not None:
            watch(fleet)


def pillar(name="p", x=1.0, y=0.0, size=(0.35, 0.70), z=(0.0, 2.5)) -> Pillar:
    return Pillar(name, np.array([x, y]), np.array(size), z[0], z[1])


def gap(p: Pillar, xy) -> float:
    """Distance from the drone's disc to the pillar's box (negative: penetration) [m]."""
    dx = abs(xy[0] - p.position[0]) - 0.5 * p.size[0]
    dy = abs(xy[1] - p.position[1]) - 0.5 * p.size[1]
    if dx > 0.0 or dy > 0.0:
        return math.hypot(max(dx, 0.0), max(dy, 0.0)) - R
    return max(dx, dy) - R


def hovering(env: Environment, drones=(("d", (0.0, 0.0, 0.0)),), seed=7, **config):
    world = stub_world(env, seed)
    fleet = DroneFleet(world)
    for name, p in drones:
        fleet.add(name, p, 0.0, SimDroneConfig(**config) if config else None)
        fleet.drones[name].takeoff()
    advance(fleet, world, 3.0)
    return fleet, world


def free_flight(fleet: DroneFleet, world, seconds: float = 12.0) -> np.ndarray:
    """The recorded scenario: two drones take off, then weave (gusts and drift on)."""
    config = SimDroneConfig(step=world.dt)
    a = fleet.add("a", (0.0, 0.0, 0.0), 0.0, config)
    b = fleet.add("b", (0.0, 1.0, 0.0), 0.5, config)
    a.takeoff()
    b.takeoff()
    rows, touched = [], []
    for k in range(round(seconds / world.dt)):
        t = k * world.dt
        if t > 3.0:
            a.set_velocity_command(
                [0.6 * np.cos(0.7 * t), 0.4 * np.sin(0.5 * t), 0.1 * np.sin(t)], 0.3
            )
            b.set_velocity_command([0.8, -0.2 * np.sin(t), 0.0], -0.2)
        fleet.step()
        world.t += world.dt
        touched += list(fleet.contact.contacts)
        sa, sb = a.state, b.state
        rows.append(
            [*sa.position_in_world, *sa.velocity_in_world, sa.yaw_in_world]
            + [*sb.position_in_world, *sb.velocity_in_world, sb.yaw_in_world]
        )
    assert touched == []
    return np.array(rows)


def test_without_contact_the_trajectory_is_the_pre_contact_models():
    recorded = np.load(DATA)["trajectory"]
    # the recording's pillar, plus one right above drone b's arc (its disc passes
    # 1.5-2 cm from the face): in pymunk's reach, never touched
    bx, by = recorded[:, 7], recorded[:, 8]
    near = np.abs(bx - 1.8) < 0.175 + R
    face = float(by[near].max()) + R + 0.015
    close = pillar("close", 1.8, face + 0.35)
    env = Environment(pillars=(pillar("p", 2.0, 0.0), close))
    world = stub_world(env, dt=RECORDED_STEP)
    got = free_flight(DroneFleet(world), world)
    clearance = min(gap(close, xy) for xy in got[:, 7:9])
    assert 0.005 < clearance < 0.03
    np.testing.assert_allclose(got[4::5], recorded, rtol=0.0, atol=1e-12)


def test_a_drone_flown_into_a_pillar_is_pushed_back_without_passing_through():
    p = pillar(x=0.6)
    fleet, world = hovering(Environment(pillars=(p,)), gust_sigma=0.0)
    drone, log = fleet.drones["d"], []

    def watch(f):
        s = drone.state
        log.append((gap(p, s.position_in_world), s.velocity_in_world[0], f.contact.contacts))

    v = 0.5
    advance(fleet, world, 4.0, {"d": [v, 0.0, 0.0]}, watch)
    gaps = np.array([g for g, _, _ in log])
    first = next(i for i, (_, _, c) in enumerate(log) if "d" in c)
    record = log[first][2]["d"]
    assert record.others == ["p"]
    # the impulse pushes it back along -x (the face normal), about m (1 + e) v_n
    assert record.impulse[0] < -0.5 * drone.config.mass * v and abs(record.impulse[1]) < 1e-9
    assert record.force[0] == pytest.approx(record.impulse[0] / H)
    assert log[first][1] < 0.0  # it bounced
    assert gaps.min() > -(SLOP + v * H)  # never deeper than the slop and one step
    assert gaps[-200:].min() > -(SLOP + 5e-4)  # pushing on, it rests at the face
    assert drone.crashed is None and drone.flying
    # it bounces (restitution 0.3) and comes back slower, never a crash
    assert {e["kind"] for e in world.events} == {"drone_contact"}
    speeds = [e["speed"] for e in world.events]
    assert speeds[0] == pytest.approx(v, abs=0.05) and max(speeds[1:]) < 0.5 * v


def test_a_gentle_touch_is_no_crash_a_fast_hit_is_and_the_drone_falls():
    p = pillar(x=1.2)
    fleet, world = hovering(Environment(pillars=(p,)), gust_sigma=0.0)
    drone = fleet.drones["d"]
    advance(fleet, world, 3.0, {"d": [1.5, 0.0, 0.0]})
    assert drone.crashed is not None and drone.crashed.startswith("hit p at 1.")
    kinds = [e["kind"] for e in world.events]
    assert kinds == ["drone_contact", "drone_crash"]
    assert world.events[0]["speed"] > DroneContactConfig().crash_speed
    # motors off: it fell to the ground and stays down; takeoff does nothing
    assert not drone.armed and not drone.flying and drone.phase == "idle"
    assert drone.state.position_in_world[2] == pytest.approx(0.0)
    drone.takeoff()
    advance(fleet, world, 1.0)
    assert not drone.flying
    # the link says so
    link = fleet.create_link("d")
    link.connect()
    state = link.state()
    assert state.crashed and state.ok and "hit p" in state.message


def test_two_drones_collide_with_each_other():
    fleet, world = hovering(
        Environment(), (("a", (0.0, 0.0, 0.0)), ("b", (0.6, 0.0, 0.0))), gust_sigma=0.0
    )
    a, b = fleet.drones["a"], fleet.drones["b"]
    seen = []

    def watch(f):
        if f.contact.contacts:
            seen.append({k: c.impulse.copy() for k, c in f.contact.contacts.items()})

    advance(fleet, world, 2.0, {"a": [0.4, 0.0, 0.0], "b": [-0.4, 0.0, 0.0]}, watch)
    first = seen[0]
    assert set(first) == {"a", "b"}
    np.testing.assert_allclose(first["a"], -first["b"], atol=1e-12)  # action = reaction
    assert first["a"][0] < 0.0  # a is pushed back towards -x
    gap_ab = b.state.position_in_world[0] - a.state.position_in_world[0] - 2 * R
    assert gap_ab > -(SLOP + 0.8 * H)
    assert a.crashed is None and b.crashed is None  # 0.8 m/s closing: below the threshold
    contact = [e for e in world.events if e["kind"] == "drone_contact"]
    assert {e["drone"] for e in contact} == {"a", "b"}
    # head-on at 1.5 m/s each: both crash
    fleet, world = hovering(
        Environment(), (("a", (0.0, 0.0, 0.0)), ("b", (0.6, 0.0, 0.0))), gust_sigma=0.0
    )
    advance(fleet, world, 1.5, {"a": [1.5, 0.0, 0.0], "b": [-1.5, 0.0, 0.0]})
    assert fleet.drones["a"].crashed.startswith("hit b")
    assert fleet.drones["b"].crashed.startswith("hit a")


def test_the_ceiling_and_a_pillars_underside_are_propeller_strikes():
    fleet, world = hovering(Environment(ceiling=1.2), gust_sigma=0.0)
    drone = fleet.drones["d"]
    advance(fleet, world, 3.0, {"d": [0.0, 0.0, 0.3]})
    assert drone.crashed.startswith("propeller strike on the ceiling")
    assert drone.state.position_in_world[2] <= 1.2 - DroneContactConfig().half_height + 1e-9
    p = pillar(x=0.0, z=(1.2, 2.5))
    fleet, world = hovering(Environment(pillars=(p,)), gust_sigma=0.0)
    drone = fleet.drones["d"]
    advance(fleet, world, 3.0, {"d": [0.0, 0.0, 0.3]})
    assert drone.crashed.startswith("propeller strike under p")
    assert not drone.flying  # it fell; no sideways shove out of the footprint on the way
    assert abs(drone.state.position_in_world[0]) < 1e-3


def test_contact_and_crash_are_deterministic():
    def run(seed):
        fleet, world = hovering(
            Environment(pillars=(pillar(x=1.0),)),
            (("a", (0.0, 0.0, 0.0)), ("b", (0.0, 0.5, 0.0))),
            seed=seed,
        )
        # a flies into b's path: they meet at 1.6 m/s, both crash (seeds 3 and 4)
        advance(fleet, world, 2.5, {"a": [0.0, 1.2, 0.0], "b": [0.6, -0.4, 0.0]})
        states = [fleet.drones[n].state for n in ("a", "b")]
        return np.concatenate([[*s.position_in_world, *s.velocity_in_world] for s in states]), [
            (e["kind"], e["drone"], e.get("other")) for e in world.events
        ]

    x1, e1 = run(3)
    x2, e2 = run(3)
    x3, _ = run(4)
    np.testing.assert_array_equal(x1, x2)
    assert e1 == e2 and ("drone_contact", "a", "b") in e1 and ("drone_crash", "a", None) in e1
    assert not np.array_equal(x1, x3)


def test_a_crash_in_a_mission_is_a_drone_crash_fault_and_the_robot_brakes(tmp_path):
    """One drone, one takeoff step, under a pillar hung 0.5 m above the ground: the climb
    strikes the propellers, the step fails, the run stops safely (exit 1), all logged."""
    doc = yaml.safe_load((ROOT / "missions" / "flying_anchors.yaml").read_text())
    doc["name"] = "drone_crash"
    doc["environment"]["pillars"] = doc["environment"]["pillars"][:1]
    doc["environment"]["pillars"][0]["z_bottom"] = 0.5
    doc["wires"] = doc["wires"][:1]
    doc["drones"] = doc["drones"][:1]
    doc["drones"][0]["start"]["position"] = [0.0, 1.4, 0.0]  # under pillar_a
    deploy = doc["steps"][0]["parallel"]["steps"][0]  # never reached (the wire needs it)
    doc["steps"] = [{"takeoff": {"name": "up", "drone": "d_a", "timeout": 10}}, deploy]
    path, log = tmp_path / "crash.yaml", tmp_path / "crash.mcap"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    assert main(["run", str(path), "--log", str(log), "--quiet", "--reality", "ideal"]) == 1
    reader = LogReader(log)
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    assert [f["kind"] for f in faults] == ["drone_crash", "safe_stop"]
    assert "drone d_a: crashed: propeller strike under pillar_a" in faults[0]["message"]
    assert "all winches braked" in faults[1]["message"]
    steps = [m for _, m in reader.read_topic("/mission/step")]
    assert [(m["name"], m["status"]) for m in steps] == [("up", "started"), ("up", "failed")]
    assert "crashed" in steps[-1]["message"]
    t_crash = reader.read_topic("/mission/fault")[0][0]
    after = [m["modes"] for t, m in reader.read_topic("/cubix/current") if t > t_crash + 0.02]
    assert after and all(set(modes) == {"brake"} for modes in after)
