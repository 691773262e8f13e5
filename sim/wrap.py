"""The wire a flying anchor carries: from CubiX's exit point, round a pillar, to the drone.

Geometry: an exact 2D wrapping model with tangent points. A pillar's section
is a rectangle, so the wire touches it only at corners; seen from above, the
wire is a polyline from the exit point ``E`` over a stack of contact corners
``C_1 .. C_n`` to the drone ``D``, every bend turning the same way (the wrap
sign ``s``: +1 counter-clockwise seen from above). Each drone step:

- unwrap: while the last bend opens, ``s (C_n - B) x (D - C_n) < 0`` with ``B``
  the point before ``C_n``, the wire leaves ``C_n`` (pop);
- wrap: while the segment from the last point to ``D`` cuts the section, the
  wire catches the next corner: with contacts, the neighbour ``N`` of ``C_n`` in
  the wrap direction when ``s (N - C_n) x (D - C_n) > 0``; without, the corner
  the line ``E -> D`` swept across when the segment ``E -> D`` crosses the
  section (within the pillar's height), and ``s`` is the side the pillar is on.

The winding angle is the wire's total turn at its contacts, the sum of the
signed bend angles ``theta = s sum angle(C_k - B_k, A_k - C_k)``; one full turn
(``2 pi``) brings the last segment parallel to the incoming one, past the first
contact: the wire crosses itself. Contacts keep the height at which the wire
met the corner. (Measured: one update with a few contacts is about 20-40 us
of Python; a pymunk rope of 0.02 m segments for 5 m of wire is 250 bodies and
needs sub-millisecond steps to stay inextensible under 10 N, which is 100x the
cost, and its winding angle and tangent points would still have to be
extracted. The exact model is the one shipped.)

The drum, by state (``WireWrap.state``) and winch mode:

- ``carried`` (the drone holds the end): in ``PAYOUT`` the winch firmware's
  payout loop is modelled as tension-controlled (it compensates the drum's
  friction and 4 kg of reflected inertia, which an 90 g drone could never
  pull): the drum's paid-out length follows the wire's path length, at most
  at the winch's no-load speed (242 mm/s; faster, the back-EMF exceeds the
  supply and the motor brakes, so a drone that outruns it is held back), and
  the drone feels ``payout_tension`` along the wire's last segment. In ``BRAKE`` /
  ``OFF`` the drum holds and the drone is tethered at the paid-out length. In
  ``CURRENT`` winding in (tension-up), the wire is tied if friction can hold it: by
  the capstan law it holds ``T_hold e^(mu theta)``
  (:func:`sim.reality.capstan_capacity`; ``theta`` the winding, the sum of the corner
  bends, ``mu`` the plant's ``pillar_friction``), ``T_hold`` the clip's hold once the
  loop has crossed itself (winding at least ``2 pi + catch_margin``), else the
  hovering drone's. With a capacity the anchor *catches*: the wire is then tied in the
  world at the first contact corner, at the height of the loop (the drone's) where the
  tightened loop holds the incoming wire (``anchored``); with none (no hold) the loop
  *slips* off at once (its contacts are dropped, event ``anchor_slipped``), the drum
  reels in unloaded and drags the drone. The ideal plant (``mu`` infinite, no drone
  hold) is the fixed rule: it catches at ``2 pi + catch_margin`` and never slips.
- ``anchored``: the world's wire runs from the exit point to the first contact
  (the anchor the mission computes from the pillar geometry). The wound part
  is no longer free wire: it goes to the encoder offset, so the encoder keeps
  reading the paid-out length. The drone hangs on the tail at the knot
  (tethered). Whenever the tension exceeds the capacity, the physics step slides
  the wire round the pillar out of that wound part (``DRUM_HOLD``,
  :mod:`sim.physics_kernel`); each drone step the slip shortens the winding and
  so the capacity, a slip episode is logged (``anchor_slip`` with its length), and
  when the wound part is used up the wire is off the pillar (``anchor_slipped``).
  In ``PAYOUT`` the payout loop lets wire out while the tension is above
  ``payout_tension``; when the tension stays below ``release_tension``
  (the drone's weight frees the anchor from the knot) for ``release_time``, the
  anchor drops free (event ``anchor_released``) and the wire is ``carried``
  again, still looped round the pillar until the drone flies the loop back.

The wire's pull on the robot body while carried (a few tenths of a newton)
is neglected.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cubix_mission.environment import Pillar
from cubix_mission.errors import ConfigError
from cubix_mission.interfaces import WinchMode
from sim.drones import SimDrone
from sim.reality import capstan_capacity
from sim.winches import DRUM_HOLD

__all__ = ["WrapConfig", "WrapState", "WireWrap", "PillarContact"]

_PAYOUT, _CURRENT = int(WinchMode.PAYOUT), int(WinchMode.CURRENT)


@dataclass(frozen=True)
class WrapConfig:
    """Parameters of the anchor and the payout (SI).

    Attributes:
        catch_margin: winding beyond one full turn the anchor needs to bite [rad].
        release_tension: below this wire tension the drone's weight pulls the
            anchor out of the knot [N] (0.092 kg x g = 0.9 N).
        release_time: how long the tension must stay below it [s].
        payout_speed: top speed of the payout loop [m/s]; None: the winch's no-load
            winding speed (242 mm/s), beyond which the motor's back-EMF exceeds the
            supply and the drum brakes.
        slack_speed: speed at which the payout loop lets wire out of an anchored
            wire whose tension is above ``payout_tension`` [m/s].
        tail_slack: extra length of the drone's tether at the knot [m].
    """

    catch_margin: float = math.radians(15.0)
    release_tension: float = 0.9
    release_time: float = 0.3
    payout_speed: float | None = None
    slack_speed: float = 0.1
    tail_slack: float = 0.05

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if value is None and name == "payout_speed":
                continue
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"WrapConfig.{name} must be finite and >= 0, got {value}")


class WrapState(enum.Enum):
    CARRIED = "carried"
    ANCHORED = "anchored"


@dataclass
class PillarContact:
    """One corner the wire touches: pillar index, corner index, point (3,) [m, world]."""

    pillar: int
    corner: int
    point: np.ndarray


def _corners(pillar: Pillar) -> np.ndarray:
    """(4, 2) section corners in world, counter-clockwise from (+x, -y)."""
    x, y = float(pillar.position[0]), float(pillar.position[1])
    hx, hy = 0.5 * float(pillar.size[0]), 0.5 * float(pillar.size[1])
    return np.array([[x + hx, y - hy], [x + hx, y + hy], [x - hx, y + hy], [x - hx, y - hy]])


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _angle(a, b) -> float:
    """Signed angle from 2D vector a to b [rad]."""
    return math.atan2(_cross(a, b), float(a[0] * b[0] + a[1] * b[1]))


class WireWrap:
    """The carried wire of one winch (module docstring).

    Attributes:
        OUTRUN_SLACK: how far past the paid-out length a drone that outruns the
            payout gets before the wire holds it [m].

    Args:
        world: the :class:`sim.world.SimWorld`.
        winch: winch index.
        drone: the drone holding the wire's end.
        config: anchor and payout parameters.
    """

    OUTRUN_SLACK = 0.01

    def __init__(self, world, winch: int, drone: SimDrone, config: WrapConfig | None = None):
        self.world = world
        self.winch = int(winch)
        self.drone = drone
        self.config = config or WrapConfig()
        self.pillars = list(world.environment.pillars)
        self._corners = [_corners(p) for p in self.pillars]
        #: each section's centre and circumradius [m] (a quick reject in _first_contact)
        self._circles = [
            ((float(c[:, 0].mean()), float(c[:, 1].mean())), 0.5 * math.dist(c[0], c[2]))
            for c in self._corners
        ]
        self.state = WrapState.CARRIED
        self.contacts: list[PillarContact] = []
        self.sign = 0
        self.winding = 0.0
        self.max_winding = 0.0
        self.path_length = 0.0
        self.anchor_in_world: np.ndarray | None = None
        self._below_since: float | None = None
        self._tail = 0.0
        #: load the anchored wire holds by capstan friction [N] (inf: the ideal plant)
        self.capacity = 0.0
        #: wire slid round the pillar since the anchor caught [m]
        self.slip_length = 0.0
        self._mu = float(world.plant.get("pillar_friction"))
        self._bends: list[tuple[float, float]] = []
        self._wound = 0.0
        self._slipping: tuple[float, float, float] | None = None
        self._came_off = False
        self._peak = 0.0
        speed = self.config.payout_speed
        self.payout_speed = world.robot.winch.winding_speed if speed is None else speed

    # ------------------------------------------------------------------ geometry
    def _exit(self) -> np.ndarray:
        w = self.world
        return w.rotation @ w.robot.exit_points_in_body[self.winch] + w.position

    def _points(self, exit_point: np.ndarray) -> list[np.ndarray]:
        return [exit_point, *(c.point for c in self.contacts)]

    def _update_contacts(self, exit_point: np.ndarray, d: np.ndarray) -> None:
        # unwrap: the last bend opens
        while self.contacts:
            c = self.contacts[-1]
            b = self.contacts[-2].point if len(self.contacts) > 1 else exit_point
            if self.sign * _cross(c.point[:2] - b[:2], d[:2] - c.point[:2]) < 0.0:
                self.contacts.pop()
            else:
                break
        if not self.contacts:
            self.sign = 0
        # wrap: the last segment cuts the section
        for _ in range(8):
            if self.contacts:
                c = self.contacts[-1]
                corners = self._corners[c.pillar]
                nxt = (c.corner + self.sign) % 4
                n = corners[nxt]
                if self.sign * _cross(n - c.point[:2], d[:2] - c.point[:2]) > 0.0:
                    self._push(c.pillar, nxt, c.point, d)
                    continue
                return
            if not self._first_contact(exit_point, d):
                return

    def _push(self, pillar: int, corner: int, a: np.ndarray, d: np.ndarray) -> None:
        xy = self._corners[pillar][corner]
        seg = d[:2] - a[:2]
        t = float(np.clip((xy - a[:2]) @ seg / max(float(seg @ seg), 1e-12), 0.0, 1.0))
        z = float(a[2] + t * (d[2] - a[2]))
        self.contacts.append(PillarContact(pillar, corner, np.array([xy[0], xy[1], z])))

    def _first_contact(self, e: np.ndarray, d: np.ndarray) -> bool:
        seg = d[:2] - e[:2]
        length2 = float(seg @ seg)
        if length2 < 1e-12:
            return False
        ex, ey, sx, sy = float(e[0]), float(e[1]), float(seg[0]), float(seg[1])
        for k, (pillar, corners) in enumerate(zip(self.pillars, self._corners, strict=True)):
            # A segment that passes farther than 3 circumradii from the section's centre
            # cannot cut it (a corner's foot on the line is within 2 radii of the line's
            # chord through the section): skip the corner tests for such a pillar.
            (cx, cy), radius = self._circles[k]
            u = min(max(((cx - ex) * sx + (cy - ey) * sy) / length2, 0.0), 1.0)
            if math.hypot(ex + u * sx - cx, ey + u * sy - cy) > 3.0 * radius + 1e-9:
                continue
            rel = corners - e[:2]
            side = rel[:, 0] * seg[1] * -1.0 + rel[:, 1] * seg[0]  # cross(seg, rel)
            t = rel @ seg / length2
            left, right = side > 0.0, side < 0.0
            if not (left.any() and right.any()):
                continue
            minority = right if right.sum() <= left.sum() else left
            if not (minority & (t > 0.0) & (t < 1.0)).any():
                continue
            sign = 1 if minority is right else -1
            # the corner the sweeping line met first: the tangent corner seen from E
            # with the whole section on the wire's side (left for sign +1)
            corner = min(
                range(4),
                key=lambda j: (
                    -min(
                        sign * _cross(corners[j] - e[:2], corners[m] - e[:2])
                        for m in range(4)
                        if m != j
                    )
                ),
            )
            z = float(e[2] + t[corner] * (d[2] - e[2]))
            if not pillar.z_bottom <= z <= pillar.z_top:
                continue
            self.sign = sign
            self._push(k, corner, e, d)
            return True
        return False

    def _measure(self, exit_point: np.ndarray, d: np.ndarray) -> None:
        # on Python floats: this runs at the drones' rate for every carried wire
        points = [exit_point.tolist(), *(c.point.tolist() for c in self.contacts), d.tolist()]
        self.path_length = sum(math.dist(points[k], points[k + 1]) for k in range(len(points) - 1))
        theta = 0.0
        for k in range(1, len(points) - 1):
            (ax, ay, _), (bx, by, _), (cx, cy, _) = points[k - 1], points[k], points[k + 1]
            theta += _angle((bx - ax, by - ay), (cx - bx, cy - by))
        self.winding = self.sign * theta if self.contacts else 0.0
        self.max_winding = max(self.max_winding, self.winding)

    # ------------------------------------------------------------------ physics
    def update(self, h: float) -> None:
        """One drone step: contacts, winding, drum, the drone's force and tether."""
        w, i, c = self.world, self.winch, self.config
        exit_point = self._exit()
        d = self.drone.position_in_world
        mode = int(w.winches.modes[i])
        if self.state is WrapState.ANCHORED:
            self._update_anchored(h, mode, d)
            return
        self._update_contacts(exit_point, d)
        self._measure(exit_point, d)
        last = self._points(exit_point)[-1]
        towards = last - d
        distance = math.dist(last.tolist(), d.tolist())
        before_last = self.path_length - distance
        L0 = float(w.L0[i])
        if mode == _PAYOUT:
            v = self.payout_speed
            rate = min(max((self.path_length - L0) / h, -v), v)
            w.drive_drum(i, rate)
            tension = w.winches.payout_tension
            force = tension * towards / distance if distance > 1e-9 else np.zeros(3)
            self.drone.set_external_force(force)
            # a drone that outruns the payout is held back by the wire
            self.drone.set_tether(last, max(L0 + rate * h - before_last, 0.0) + self.OUTRUN_SLACK)
            return
        self.drone.set_external_force(np.zeros(3))
        winding_in = mode == _CURRENT and w.winches.commanded_currents[i] > 0.0
        if not winding_in:
            self._came_off = False
        if winding_in and self.contacts and self._came_off:
            # the wire's end has slid round the pillar: it runs off while the drum winds
            self.contacts.clear()
            self.sign = 0
            self._measure(exit_point, d)
            last, before_last = exit_point, 0.0
        elif winding_in and self.contacts:
            self.capacity = capstan_capacity(self._hold(self.winding), self._mu, self.winding)
            if self.capacity > 0.0:
                self._anchor(exit_point, d)
                return
            w._event(
                w.now(),
                "anchor_slipped",
                winch=i,
                winding=self.winding,
                needed=2.0 * math.pi + c.catch_margin,
            )
            self.contacts.clear()
            self.sign = 0
            self._measure(exit_point, d)
            last, before_last = exit_point, 0.0
        self.drone.set_tether(last, max(L0 - before_last, 0.0))

    def _anchor(self, exit_point: np.ndarray, d: np.ndarray) -> None:
        w, i = self.world, self.winch
        # the loop tightens at its own height (the drone's): the incoming wire meets it there
        first = self.contacts[0].point.copy()
        first[2] = float(d[2])
        free = float(np.linalg.norm(first - exit_point))
        # slack goes to the free segment; a wire short of the path (a drone held at
        # its outrun slack) is tied just taut, not pre-stretched
        wound = min(self.path_length - free, float(w.L0[i]) - free)
        w.anchor_carried_wire(i, first, wound)
        self.state = WrapState.ANCHORED
        self.anchor_in_world = first
        knot = self.contacts[-1].point
        self._bends = self._bend_table(exit_point, d)
        self._wound = wound
        self.slip_length = 0.0
        w.winches.drum[DRUM_HOLD, i] = self.capacity
        self._tail = float(np.linalg.norm(d - knot)) + self.config.tail_slack
        self.drone.set_tether(knot, self._tail)
        w._event(
            w.now(),
            "anchor_caught",
            winch=i,
            winding=self.winding,
            anchor=first.tolist(),
            wound_length=wound,
        )

    def _hold(self, winding: float) -> float:
        """Tail tension [N] the wire's end holds: the clip's once the loop has crossed
        itself (it bites on the incoming wire), else the hovering drone's pull."""
        plant = self.world.plant
        if winding >= 2.0 * math.pi + self.config.catch_margin:
            return float(plant.get("clip_hold_force"))
        return float(plant.get("drone_hold_force"))

    def _bend_table(self, exit_point: np.ndarray, d: np.ndarray) -> list[tuple[float, float]]:
        """``(wound length before the contact [m], bend angle there [rad])`` per contact,
        from the first contact: a slipping wire loses the bends its end passes."""
        points = [*self._points(exit_point), d]
        table, along = [], 0.0
        for k in range(1, len(points) - 1):
            if k > 1:
                along += float(np.linalg.norm(points[k] - points[k - 1]))
            a, b = points[k][:2] - points[k - 1][:2], points[k + 1][:2] - points[k][:2]
            table.append((along, self.sign * _angle(a, b)))
        return table

    def _remaining_winding(self) -> float:
        """Winding [rad] of the wire still round the pillar after ``slip_length``."""
        left = self._wound - self.slip_length
        return sum(bend for along, bend in self._bends if along < left)

    def _slip(self, tension: float) -> bool:
        """Capstan friction of an anchored wire. The physics step
        (:mod:`sim.physics_kernel`) slides the wire round the pillar, out of the part
        wound behind the anchor, whenever its tension exceeds the hold
        ``T_hold e^(mu theta)`` (``DRUM_HOLD``); here, each drone step, the slip so far
        shortens the winding, which lowers the hold (the clip lets go once the end
        slides back past the crossing), and a slip episode is logged with its length.
        Returns True when the end came round: the wire is off the pillar."""
        w, i = self.world, self.winch
        slip = self._wound - float(w.encoder_offsets[i])
        if slip > self.slip_length + 1e-12:
            if self._slipping is None:
                self._slipping = (w.now(), self.slip_length, tension)
            self.slip_length = slip
            winding = self._remaining_winding()
            self.capacity = capstan_capacity(self._hold(winding), self._mu, winding)
            w.winches.drum[DRUM_HOLD, i] = self.capacity
            self._peak = max(self._peak, tension)
            if float(w.encoder_offsets[i]) <= 1e-9:
                self._slip_event("anchor_slipped", tension)  # the wire is off the pillar
                w.release_anchored_wire(i)
                self.state = WrapState.CARRIED
                self.anchor_in_world = None
                self.contacts.clear()
                self.sign = 0
                self._came_off = True
                return True
        elif self._slipping is not None:
            self._slip_event("anchor_slip", tension)  # held again
        return False

    def _slip_event(self, kind: str, tension: float) -> None:
        w = self.world
        t0, s0, _ = self._slipping
        w._event(
            w.now(),
            kind,
            winch=self.winch,
            since=t0,
            slip_length=self.slip_length - s0,
            total_slip=self.slip_length,
            peak_tension=max(self._peak, tension),
            capacity=self.capacity,
            winding=self._remaining_winding(),
        )
        self._slipping, self._peak = None, 0.0

    def _update_anchored(self, h: float, mode: int, d: np.ndarray) -> None:
        w, i, c = self.world, self.winch, self.config
        tension = float(w.wires.tensions[i])
        if math.isfinite(self.capacity) and self._slip(tension):
            self.drone.set_tether(None)
            return
        if mode == _PAYOUT and tension > w.winches.payout_tension:
            w.drive_drum(i, c.slack_speed)
        now = w.now()
        if tension < c.release_tension:
            self._below_since = now if self._below_since is None else self._below_since
            if now - self._below_since >= c.release_time:
                w.release_anchored_wire(i)
                self.state = WrapState.CARRIED
                self.anchor_in_world = None
                self._below_since = None
                self.drone.set_tether(None)
                w._event(now, "anchor_released", winch=i)
        else:
            self._below_since = None

    # ------------------------------------------------------------------ truth
    def truth(self) -> dict[str, Any]:
        """Plain-data state of the wrap (for ``/sim/drones``)."""
        d = self.drone.position_in_world.tolist()
        clearances = [
            max(abs(float(d[0] - p.position[0])) - 0.5 * float(p.size[0]), 0.0) ** 2
            + max(abs(float(d[1] - p.position[1])) - 0.5 * float(p.size[1]), 0.0) ** 2
            for p in self.pillars
            if p.z_bottom - 0.3 <= d[2] <= p.z_top + 0.3
        ]
        return {
            "winch": self.winch,
            "drone": self.drone.name,
            "state": self.state.value,
            "winding": self.winding,
            "max_winding": self.max_winding,
            "direction": self.sign,
            "contacts": [dict(zip("xyz", c.point.tolist(), strict=True)) for c in self.contacts],
            "pillar": self.pillars[self.contacts[0].pillar].name if self.contacts else "",
            "path_length": self.path_length,
            "anchor": None if self.anchor_in_world is None else self.anchor_in_world.tolist(),
            "drone_clearance": math.sqrt(min(clearances)) if clearances else None,
        }
