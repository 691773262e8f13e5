"""Drones that can hit things: 2D contact in the horizontal plane (pymunk), 1D vertically.

:class:`DroneContact` is owned by :class:`sim.fleet.DroneFleet` and runs after the
drones' own steps (every 10 ms). The drone's dynamics (:mod:`sim.drones`) stay as
they are; contact only corrects what they produced:

- **Horizontal (pymunk).** Each drone is a dynamic circle of radius
  :attr:`DroneContactConfig.radius` (mass: the drone's, no rotation); pillars and
  platforms are static boxes, tree trunks static circles, frame posts static
  squares at a frame's four corners. Each obstacle has a vertical extent, and a
  drone's disc (centre ``z`` +- ``half_height``) collides with it only where
  they overlap in ``z``; two drones only when their discs overlap in ``z``. A
  step: the body starts at the drone's position before its step, with the
  velocity of the displacement its own dynamics made, ``(p_new - p_old) / h``;
  pymunk steps ``h`` (positions first, then contacts and impulses). A drone
  that touched something this step or the last (pymunk's penetration bias acts
  one step late) takes the resolved horizontal position and the velocity
  change ``v_after - v_before`` (the contact impulse over the mass); any other
  drone keeps its own state untouched, so without contact the trajectory is
  exactly the pre-contact model's (``tests/sim/test_drone_contact.py``).
- **Vertical (1D, before the horizontal solve).** The ceiling (``environment.ceiling``)
  and the underside of an obstacle the drone rises into are hit by the top of
  the drone, where its propellers are: a **propeller strike**, a crash at any
  speed. Coming down onto an obstacle's top the drone rests on it (``z``
  clamped, downward speed zeroed). The ground is the drone model's own
  touchdown; one faster than ``crash_speed`` is a crash.

Crash. A first contact (no contact with that obstacle the step before) whose
normal approach speed exceeds :attr:`DroneContactConfig.crash_speed` is a crash
(:meth:`sim.drones.SimDrone.crash`: motors off, it falls and stays down; its link
reports ``crashed``). Both drones of a hard drone-drone hit crash. A gentler
contact only pushes the drone (and disturbs its guidance: its velocity loop
sees the changed velocity).

World events (``world.events`` where the world has them): ``drone_contact``
(``drone``, ``other``, ``speed`` [m/s]) at each first contact, ``drone_crash``
(``drone``, ``reason``). Parameters and their sources: docs/simulator.md,
"Drone contact".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymunk

from cubix_mission.errors import ConfigError

__all__ = ["DroneContactConfig", "ContactRecord", "DroneContact", "TELLO_RADIUS"]

_EPS = 1e-9  #: [m] a touch of exactly zero overlap is no contact (a drone resting on a top)

#: Tello EDU footprint 98 mm x 92.5 mm with its propeller guards (DJI / Ryze spec
#: sheet): the circle through its corners, 0.5 sqrt(98^2 + 92.5^2) mm
TELLO_RADIUS = 0.5 * math.hypot(0.098, 0.0925)


@dataclass(frozen=True)
class DroneContactConfig:
    """Contact parameters of the drones of one fleet (SI; sources in docs/simulator.md).

    Attributes:
        radius: drone disc radius [m] (:data:`TELLO_RADIUS`, 0.067 m).
        half_height: half the drone's height [m] (Tello: 41 mm tall).
        restitution: normal coefficient of restitution [-] (ABS guard on
            concrete or wood; assumption).
        friction: Coulomb friction coefficient of the guard [-] (assumption).
        crash_speed: normal approach speed above which a hit is a crash [m/s]
            (assumption: what the thin guards survive).
        slop: penetration pymunk leaves uncorrected [m].
        correction: fraction of a penetration beyond ``slop`` pymunk removes per
            drone step [-] (36 % per 10 ms step, the rate of 20 % per 5 ms; pymunk's
            default is 10 % per 1/60 s step, 6 % per 10 ms: a drone pushing on
            would settle 2 mm deep).
        iterations: pymunk solver iterations per step.
        post_size: edge of a frame's square corner posts [m] (assumption).
    """

    radius: float = TELLO_RADIUS
    half_height: float = 0.0205
    restitution: float = 0.3
    friction: float = 0.3
    crash_speed: float = 1.0
    slop: float = 0.001
    correction: float = 0.36
    iterations: int = 10
    post_size: float = 0.04

    def __post_init__(self) -> None:
        for name in ("radius", "half_height", "crash_speed", "slop", "post_size"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"DroneContactConfig.{name} must be finite and > 0, got {value}")
        for name in ("restitution", "correction"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"DroneContactConfig.{name} must be in [0, 1], got {value}")
        if not (math.isfinite(self.friction) and self.friction >= 0.0):
            raise ConfigError(f"DroneContactConfig.friction must be >= 0, got {self.friction}")
        if self.iterations < 1:
            raise ConfigError(f"DroneContactConfig.iterations must be >= 1, got {self.iterations}")


@dataclass
class ContactRecord:
    """One drone's contact in the last step.

    Attributes:
        others: names of what it touched (obstacles, drones, ``ceiling``).
        impulse: horizontal contact impulse on the drone [N s, world] (``m dv``).
        force: ``impulse / h`` [N].
    """

    others: list[str] = field(default_factory=list)
    impulse: np.ndarray = field(default_factory=lambda: np.zeros(2))
    force: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass(frozen=True)
class _Obstacle:
    name: str
    z_low: float
    z_high: float
    #: horizontal footprint for the vertical test: box (centre, half size) or disc
    centre: tuple[float, float]
    half_size: tuple[float, float] | None
    radius: float = 0.0


class DroneContact:
    """The drones' pymunk space and the vertical contacts (module docstring).

    Args:
        environment: :class:`cubix_mission.environment.Environment` (pillars,
            platforms, trees, frames, ceiling, ground).
        config: contact parameters.
        events: a list to append world events to, or None.
    """

    def __init__(self, environment, config: DroneContactConfig | None = None, events=None) -> None:
        self.config = c = config or DroneContactConfig()
        self.events = events
        self.ceiling = environment.ceiling
        self.space = space = pymunk.Space()
        space.collision_slop = c.slop
        space.iterations = c.iterations
        self.obstacles: dict[Any, _Obstacle] = {}
        for o in self._obstacles(environment):
            if o.half_size is not None:
                (x, y), (a, b) = o.centre, o.half_size
                corners = [(x - a, y - b), (x + a, y - b), (x + a, y + b), (x - a, y + b)]
                shape = pymunk.Poly(space.static_body, corners)
            else:
                shape = pymunk.Circle(space.static_body, o.radius, o.centre)
            space.add(shape)
            self.obstacles[shape] = o
        self.bodies: dict[str, pymunk.Body] = {}
        self._drones: dict[Any, Any] = {}  #: shape -> SimDrone
        self._before: dict[str, np.ndarray] = {}
        self._touching: set[tuple[str, str]] = set()
        self._touching_now: set[tuple[str, str]] = set()
        self._impacts: list[tuple[Any, str, float]] = []
        self._crashes: list[tuple[Any, str]] = []
        self._biased: set[str] = set()
        self._h = 0.0
        #: drone name -> its contact in the last step (only drones that touched)
        self.contacts: dict[str, ContactRecord] = {}
        space.on_collision(None, None, pre_solve=self._pre_solve)

    def _obstacles(self, env) -> list[_Obstacle]:
        ground, half = env.ground.height, 0.5 * self.config.post_size
        out = []
        for p in env.pillars:
            half = (0.5 * float(p.size[0]), 0.5 * float(p.size[1]))
            centre = (float(p.position[0]), float(p.position[1]))
            out.append(_Obstacle(p.name, float(p.z_bottom), float(p.z_top), centre, half))
        for p in env.platforms:
            half = (0.5 * float(p.size[0]), 0.5 * float(p.size[1]))
            centre = (float(p.center[0]), float(p.center[1]))
            out.append(_Obstacle(p.name, ground, p.top, centre, half))
        for t in env.trees:
            centre = (float(t.position[0]), float(t.position[1]))
            out.append(_Obstacle(t.name, ground, ground + t.height, centre, None, float(t.radius)))
        for f in env.frames:
            (x, y, z), (sx, sy, sz) = f.origin, f.size
            for k, (ex, ey) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
                centre = (float(x + ex * (0.5 * sx - half)), float(y + ey * (0.5 * sy - half)))
                name = f"{f.name}.post{k}"
                out.append(_Obstacle(name, float(z), float(z + sz), centre, (half, half)))
        return out

    def add(self, drone) -> None:
        """Give ``drone`` (a :class:`sim.drones.SimDrone`) a disc in the space."""
        c = self.config
        body = pymunk.Body(drone.config.mass, math.inf)
        body.position = tuple(drone.position_in_world[:2])
        shape = pymunk.Circle(body, c.radius)
        self.space.add(body, shape)
        self.bodies[drone.name] = body
        self._drones[shape] = drone

    # ------------------------------------------------------------------ stepping
    def before_step(self) -> None:
        """Remember each drone's position before its own step."""
        for drone in self._drones.values():
            self._before[drone.name] = drone.position_in_world

    def after_step(self, h: float, t: float) -> None:
        """Resolve the contacts of the step the drones just took (module docstring):
        vertical first (a drone clamped under an obstacle then misses it sideways),
        then the horizontal solve, then crashes."""
        if h != self._h:  # pymunk's bias is the overlap left after 1 s
            self._h = h
            self.space.collision_bias = (1.0 - self.config.correction) ** (1.0 / h)
        self.contacts = {}
        self._touching_now = set()
        self._impacts = []
        self._crashes = []
        drones = list(self._drones.values())
        for drone in drones:
            self._vertical(drone, self._before[drone.name])
        v_own: dict[str, tuple[float, float]] = {}
        states = {}
        for drone in drones:
            body, p_old = self.bodies[drone.name], self._before[drone.name]
            body.position = (float(p_old[0]), float(p_old[1]))
            s = states[drone.name] = (drone.position_in_world, drone.velocity_in_world)
            v_own[drone.name] = tuple((s[0][:2] - p_old[:2]) / h)
            body.velocity = v_own[drone.name]
        self.space.step(h)
        touched = {name for pair in self._touching_now for name in pair}
        for drone in drones:
            name, body, s = drone.name, self.bodies[drone.name], states[drone.name]
            if name in touched or name in self._biased:
                dv = np.subtract(body.velocity, v_own[name])
                p, v = s
                p[:2] = body.position
                v[:2] += dv
                drone.apply_contact(p, v)
                if name in touched:
                    impulse = drone.config.mass * dv
                    record = self.contacts.setdefault(name, ContactRecord())
                    record.impulse, record.force = impulse, impulse / h
                    record.others += sorted(
                        {b if a == name else a for a, b in self._touching_now if name in (a, b)}
                    )
            else:
                body.position = (float(s[0][0]), float(s[0][1]))
        self._biased = touched
        self._touching = self._touching_now
        for drone, other, speed in self._impacts:
            self._event(t, "drone_contact", drone=drone.name, other=other, speed=speed)
            if speed > self.config.crash_speed:
                self._crashes.append((drone, f"hit {other} at {speed:.2f} m/s"))
        for drone, reason in self._crashes:
            if drone.crashed is None:
                self._event(t, "drone_crash", drone=drone.name, reason=reason)
            drone.crash(reason)

    def _pre_solve(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        a, b = arbiter.shapes
        da, db = self._drones.get(a), self._drones.get(b)
        hh = self.config.half_height
        if da is not None and db is not None:
            overlap = abs(da._p[2] - db._p[2]) < 2.0 * hh - _EPS
            names = (da.name, db.name)
        else:
            drone = da or db
            o = self.obstacles[b if da is not None else a]
            z = drone._p[2]
            overlap = z + hh > o.z_low + _EPS and z - hh < o.z_high - _EPS
            names = (drone.name, o.name)
        if not overlap:
            arbiter.process_collision = False
            return
        arbiter.restitution = self.config.restitution
        arbiter.friction = self.config.friction
        pair = tuple(sorted(names))
        self._touching_now.add(pair)
        if pair in self._touching:
            return
        va, vb = a.body.velocity, b.body.velocity
        n = arbiter.normal
        speed = max(0.0, (va.x - vb.x) * n.x + (va.y - vb.y) * n.y)
        for d, other in ((da, names[1]), (db, names[0])):
            if d is not None:
                self._impacts.append((d, other, float(speed)))

    def _vertical(self, drone, p_old: np.ndarray) -> None:
        """Ceiling, obstacle undersides and tops, ground (1D in z, module docstring)."""
        c = self.config
        p, v = drone.position_in_world, drone.velocity_in_world
        hh, hit = c.half_height, []
        if self.ceiling is not None and p[2] + hh > self.ceiling:
            p[2] = self.ceiling - hh
            hit.append(("ceiling", f"propeller strike on the ceiling at {max(v[2], 0.0):.2f} m/s"))
            v[2] = min(v[2], 0.0)
        for o in self.obstacles.values():
            if not self._over(o, p[0], p[1]):
                continue
            if p_old[2] + hh <= o.z_low + _EPS and p[2] + hh > o.z_low:  # rose into its underside
                p[2] = o.z_low - hh
                hit.append((o.name, f"propeller strike under {o.name} at {max(v[2], 0.0):.2f} m/s"))
                v[2] = min(v[2], 0.0)
            elif p_old[2] - hh >= o.z_high - _EPS and p[2] - hh < o.z_high:  # came down on top
                speed = max(-v[2], 0.0)
                p[2], v[2] = o.z_high + hh, max(v[2], 0.0)
                hit.append((o.name, f"hit the top of {o.name} at {speed:.2f} m/s"))
                if speed <= c.crash_speed:
                    hit[-1] = (o.name, None)
        if drone.touchdown_speed > c.crash_speed:
            hit.append(("ground", f"hit the ground at {drone.touchdown_speed:.2f} m/s"))
        drone.touchdown_speed = 0.0
        if not hit:
            return
        if any(other != "ground" for other, _ in hit):
            drone.apply_contact(p, v)
        for other, reason in hit:
            record = self.contacts.setdefault(drone.name, ContactRecord())
            if other not in record.others:
                record.others.append(other)
            if reason is not None:
                self._crashes.append((drone, reason))

    def _over(self, o: _Obstacle, x: float, y: float) -> bool:
        """The drone's disc overlaps the obstacle's footprint."""
        r = self.config.radius
        dx, dy = x - o.centre[0], y - o.centre[1]
        if o.half_size is None:
            return math.hypot(dx, dy) < o.radius + r
        ex = max(abs(dx) - o.half_size[0], 0.0)
        ey = max(abs(dy) - o.half_size[1], 0.0)
        return math.hypot(ex, ey) < r

    def _event(self, t: float, kind: str, **fields: Any) -> None:
        if self.events is not None:
            self.events.append({"t": round(t, 9), "kind": kind, **fields})
