"""Drones of a :class:`sim.world.SimWorld` and the wires they carry.

:class:`WorldDronesMixin` holds the drone part of the world's API: the
:class:`sim.fleet.DroneFleet` (made and imported at first use: a world without
drones does not load it nor its camera renderer), drone links and faults, and
the wires a drone carries round pillars (:class:`sim.wrap.WireWrap`). It keeps
no state of its own beyond the world's ``_fleet``; carried wires work on the
world's ``L0``, ``encoder_offsets``, velocity arrays and wires.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sim.winches import DRUM_HOLD
from sim.wires import SimError

__all__ = ["WorldDronesMixin"]


class WorldDronesMixin:
    """The drone and carried-wire methods of :class:`sim.world.SimWorld` (a mixin of it)."""

    # ------------------------------------------------------------ drones
    @property
    def fleet(self):
        """The world's :class:`sim.fleet.DroneFleet` (drones, links, wire wraps)."""
        if self._fleet is None:
            from sim.fleet import DroneFleet

            self._fleet = DroneFleet(self)
        return self._fleet

    @property
    def drones(self) -> dict:
        """Drone name -> :class:`sim.drones.SimDrone`."""
        return self.fleet.drones

    def add_drone(
        self,
        name: str,
        position_in_world: ArrayLike,
        yaw_in_world: float = 0.0,
        config: Any = None,
        **config_fields: Any,
    ):
        """Put a drone on the ground at ``position_in_world`` (z: where it rests) [m, rad].

        The world steps it every ``config.step`` (10 ms) after the body's physics;
        its gusts, odometry drift and image noise come from child streams of the
        run seed (:mod:`sim.fleet`). ``config`` is a :class:`sim.drones.SimDroneConfig`;
        or give some of its fields as keywords. Returns the :class:`sim.drones.SimDrone`.
        """
        if config_fields:
            from dataclasses import replace

            from sim.drones import SimDroneConfig

            config = replace(config or SimDroneConfig(), **config_fields)
        return self.fleet.add(name, position_in_world, yaw_in_world, config)

    def create_drone_link(self, name: str, **options: Any):
        """The in-process :class:`drone.link.DroneLink` of drone ``name``
        (:meth:`sim.fleet.DroneFleet.create_link` options)."""
        return self.fleet.create_link(name, **options)

    def serve_drone_link(self, config: Any, drone: Any) -> Any:
        """A MAVLink / Tello link to ``drone`` served on loopback by a simulated endpoint
        (:func:`sim.served_links.serve_link`); the world keeps stepping the drone."""
        from sim.served_links import serve_link

        return serve_link(config, drone, step_physics=False)

    def inject_drone_fault(self, fault: Any, t: float) -> None:
        """Start a drone fault (``drone_link_loss``, ``tag_occlusion``), see :mod:`sim.fleet`."""
        self.fleet.inject_fault(fault, t)

    def clear_drone_fault(self, fault: Any) -> None:
        """End a drone fault."""
        self.fleet.clear_fault(fault)

    def drone_truth(self) -> dict[str, Any]:
        """Drone and wire-wrap ground truth (the ``/sim/drones`` topic)."""
        return self.fleet.truth()

    def _drone_truth_fields(self) -> dict[str, Any]:
        if self._fleet is None or not self._fleet.drones:
            return {}
        truth = self._fleet.truth()
        return {"drones": truth["drones"], "wraps": truth["wraps"]}

    # -------------------------------------------------- wires carried by drones
    def carry_wire(self, winch: int, drone: str, config: Any = None):
        """Clip the end of wire ``winch`` to drone ``drone`` (done before takeoff).

        The wire must be untied; its paid-out length becomes the distance from the
        exit point to the drone. From then on :class:`sim.wrap.WireWrap` models it
        (payout, wrapping round pillars, catching or slipping at tension-up,
        release). Returns the wrap.

        Raises:
            SimError: bad or tied winch, a winch already carried, an unknown drone.
        """
        from sim.wrap import WireWrap

        i = self.wires.check_winch(winch)
        if self.wires.attached[i]:
            raise SimError(f"wire {i} is tied to an anchor; untie it before a drone carries it")
        fleet = self.fleet
        if i in fleet.wraps:
            raise SimError(f"wire {i} is already carried by drone {fleet.wraps[i].drone.name}")
        wrap = WireWrap(self, i, fleet.drone(drone), config)
        exit_point = self.rotation @ self.robot.exit_points_in_body[i] + self.position
        length = float(np.linalg.norm(wrap.drone.state.position_in_world - exit_point))
        self.L0[i] = self._L0_previous[i] = min(max(length, 0.0), self.wire_capacity)
        fleet.wraps[i] = wrap
        self._event(self._now, "wire_carried", winch=i, drone=drone, length=float(self.L0[i]))
        return wrap

    def drive_drum(self, winch: int, rate: float) -> None:
        """Set drum ``winch``'s paid-out rate [m/s] (the payout loop of :mod:`sim.wrap`);
        the integrator carries it on from there."""
        self._x[6 + winch] = rate
        self._x_now[6 + winch] = rate

    def anchor_carried_wire(self, winch: int, anchor_in_world: ArrayLike, wound: float) -> None:
        """Tie a carried wire at ``anchor_in_world`` with ``wound`` [m] of it round the pillar.

        The free length becomes ``L0 - wound`` and the encoder offset grows by
        ``wound``, so the encoder reading does not jump.
        """
        i = self.wires.check_winch(winch)
        self.wires.attach(i, anchor_in_world)
        self.L0[i] -= wound
        self._L0_previous[i] -= wound
        self.encoder_offsets[i] += wound
        self._event(self._now, "wire_attached", winch=i, length=float(self.L0[i]))

    def release_anchored_wire(self, winch: int) -> None:
        """Untie an anchored carried wire: its wound part is free wire again."""
        i = self.wires.check_winch(winch)
        self.wires.detach(i)
        self.winches.drum[DRUM_HOLD, i] = math.inf  # no anchor: nothing to slip
        self.L0[i] += self.encoder_offsets[i]
        self._L0_previous[i] += self.encoder_offsets[i]
        self.encoder_offsets[i] = 0.0
        self._event(self._now, "wire_detached", winch=i)
