"""The simulated world: body, wires, winches, contact and sensors, and its clock.

:class:`SimWorld` is the :class:`cubix_mission.interfaces.Clock` of a simulated
run: ``sleep_until(t)`` advances the physics in fixed steps of ``dt``.

Integrator (one step of size ``h = dt / substeps``). The generalized velocity
``x = [xi; dL0/dt]`` (body twist, then the ``m`` drum rates) is kept at half
steps (Stoermer-Verlet / leapfrog); positions at whole steps:

.. math::

    (M + h D)\\,(x_{n+1/2} - x_{n-1/2}) = h\\, F(q_n, x_{n-1/2}), \\qquad
    q_{n+1} = q_n \\oplus h\\, x_{n+1/2}

``M`` is the body's spatial inertia about its centre (:mod:`sim.body`) with the
drums' reflected inertias on the diagonal, ``F`` all forces (gravity, wires,
motors, friction, contact, aerodynamic damping, gyroscopic terms) and ``D`` the
velocity derivative of their dissipative part (wire damping ``c_i g_i g_i^T``,
contact normal damping and friction, drum friction and back-EMF, air). The
stiff springs are explicit and the dampers implicit (backward Euler), so:

- without damping the step is the symplectic leapfrog: energy oscillates at
  ``O(h^2)`` without drift, and a constant force is integrated exactly
  (free fall ``z = z_0 - g t^2 / 2`` to rounding);
- it is stable while ``omega_max h < 2`` for the stiffest spring mode. The
  stiffest shipped case (8 wires of 0.3 m, ``EA/L = 1e5`` N/m each, about
  8e3 N m/rad on ``I = 0.05`` kg m^2, or 4 corners on the ground) has
  ``omega_max h`` about 0.4-0.8 at 1 ms; ``substeps`` refines the step;
- dampers of any size are unconditionally stable (the ground's 2 kN s/m per
  corner has ``c h / I`` > 2 about a horizontal axis: explicit would diverge).

Rotation is drifted on SO(3) with the exponential map and re-orthonormalised
(:func:`sim.body.rotate_in_place`). A one-way element (wire,
contact normal) whose implicit damping would make its force negative is
dropped and the step re-solved; so are drums hitting an end stop, which are
then held at the stop. The first step is a half kick ``h/2`` (leapfrog start).

The step itself is the compiled :func:`sim.physics_kernel.physics_step`; the world
owns the state arrays it mutates (``rotation``, ``position``, the velocities,
``L0``, the wires' and winches' arrays) and turns its event flags into
:attr:`SimWorld.events`. Those arrays are updated in place: a reference to
``world.rotation`` follows the body (copy it to keep a pose).

This module holds the world's state, clock, physics step, events and wire
ties; the rest of its API comes from mixins, one concept each:
:mod:`sim.world_payloads` (hooking and releasing payloads),
:mod:`sim.world_truth` (true state, encoder readings, ``truth()``) and
:mod:`sim.world_drones` (drones and the wires they carry). The fault-injection
factors are :class:`sim.model_scale.ModelScale`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cubix_mission.environment import Environment, Payload
from cubix_mission.robot import Robot, WinchParams
from cubix_mission.spatial import matrix_from_rpy
from sim.body import GRAVITY, MassProperties
from sim.contact import ContactModel, FreeBox, Surfaces
from sim.integrator import Integrator
from sim.model_scale import ModelScale
from sim.physics_kernel import EVENT_CONTACT_ONSET, EVENT_STOP, EVENT_WIRE_BROKE, SURFACE_ONSET
from sim.reality import Plant, anchor_kind, draw_plant
from sim.sensors import (
    STREAM_CURRENT,
    STREAM_ODOMETRY,
    CurrentSensor,
    Encoders,
    Odometry,
    OdometryConfig,
    sensor_rng,
)
from sim.winches import DRUM_ANCHOR_COMPLIANCE, DRUM_PAID_OFFSET, WinchBank
from sim.wires import SimError, WireSet
from sim.world_disturbances import Disturbances
from sim.world_drones import WorldDronesMixin
from sim.world_payloads import WorldPayloadsMixin
from sim.world_truth import WorldTruthMixin

__all__ = ["ModelScale", "SimWorld"]

Array = NDArray[np.float64]

#: A contact surface must be free this long before a new touch is an onset event [s].
CONTACT_DEBOUNCE = 0.05


#: a paced world sleeps only once it is this far ahead of the wall clock [s]: sleeping
#: after every 10 ms batch (up to 200 times a second) cost 15 % more CPU for the same
#: work than sleeping every 20 ms (each wake-up starts on cold caches; measured on a
#: one-drone deploy at real time, 18.4 against 15.6 CPU-s)
PACE_SLACK = 0.02


class SimWorld(WorldPayloadsMixin, WorldTruthMixin, WorldDronesMixin):
    """A CubiX body in an environment, with physics, sensors and a clock.

    Args:
        robot: the robot description (the controller's model).
        environment: ground, platforms, payloads (frames, trees and pillars only
            provide anchor points; they are not obstacles here).
        seed: run seed; every sensor noise stream derives from it.
        dt: physics and clock step [s].
        start_position: body centre at t = 0 [m, world]; default: resting on the
            ground below the origin.
        start_rpy: body orientation at t = 0 [rad].
        true_winch: winch parameters of the physics if they differ from
            ``robot.winch`` (model mismatch on purpose).
        substeps: integration substeps per ``dt``.
        odometry: tracking-camera parameters.
        current_noise: 1-sigma current measurement noise [A].
        aero_linear_damping: air drag on the CoM velocity [N s/m].
        aero_angular_damping: air drag on the angular velocity [N m s].
        friction_band: Coulomb regularisation of drums and contacts [m/s].
        encoder_counts_per_rev: motor encoder resolution.
        initial_payout: paid-out length of every (unattached) wire at t = 0 [m].
        reality: the plant (:mod:`sim.reality`): a
            :class:`~cubix_mission.mission.reality_schema.RealitySpec`, a preset name or
            a drawn :class:`sim.reality.Plant`; None: ``ideal``, the robot description
            itself (bit for bit the simulator before plant and model were apart).
    """

    def __init__(
        self,
        robot: Robot,
        environment: Environment,
        *,
        seed: int = 0,
        dt: float = 0.001,
        start_position: ArrayLike | None = None,
        start_rpy: ArrayLike = (0.0, 0.0, 0.0),
        true_winch: WinchParams | None = None,
        substeps: int = 1,
        odometry: OdometryConfig | None = None,
        current_noise: float = 0.005,
        aero_linear_damping: float = 0.05,
        aero_angular_damping: float = 0.005,
        friction_band: float = 1e-3,
        encoder_counts_per_rev: int = 4096,
        initial_payout: float = 0.05,
        reality: Any = None,
    ) -> None:
        if not (dt > 0.0 and math.isfinite(dt)):
            raise SimError(f"dt must be a positive number of seconds, got {dt!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise SimError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.robot, self.environment = robot, environment
        self.seed, self.dt, self.substeps = int(seed), float(dt), substeps
        self.gravity = GRAVITY
        self._aero = (float(aero_linear_damping), float(aero_angular_damping))
        m = robot.num_winches
        self.num_winches = m
        winch = true_winch if true_winch is not None else robot.winch
        self.wire_capacity = winch.wire_capacity
        if not 0.0 <= initial_payout <= winch.wire_capacity:
            raise SimError(
                f"initial_payout {initial_payout} m outside [0, {winch.wire_capacity}] m"
            )
        self.wires = WireSet(robot.exit_points_in_body, robot.wire)
        self.winches = WinchBank(winch, robot.winch, m, friction_band=friction_band)
        #: the drawn plant (:mod:`sim.reality`)
        self.plant = (
            reality if isinstance(reality, Plant) else draw_plant(reality, seed, m, robot.wire)
        )
        self.plant.apply(self)
        self.environment = environment = self.plant.true_environment(environment)
        self.wires.compliance = self.winches.drum[DRUM_ANCHOR_COMPLIANCE]
        self.surfaces = Surfaces(environment)
        self.contact = ContactModel(
            self.surfaces, friction_band=friction_band, debounce=CONTACT_DEBOUNCE
        )
        self.model_scale = ModelScale(
            m,
            winch_friction=self.winches.friction_scale,
            winch_efficiency=self.winches.efficiency_scale,
        )
        self._wrench = np.zeros(6)
        #: at most this many simulated seconds per wall second (0: as fast as it can):
        #: set for missions whose drones fly over MAVLink or Tello links, whose timeouts
        #: are wall time (a link lost for 1 s of wall time must not become 10 s of
        #: simulated time, longer than the sim-time guidance timeouts)
        self.real_time_pacing = 0.0
        self._wall_start: float | None = None
        #: callables ``hook(t)`` run before every step (fault injection)
        self.pre_step_hooks: list = []
        self._fleet = None  # sim.fleet.DroneFleet, created by the first add_drone
        self._body_props = self.plant.mass_properties(
            MassProperties(robot.mass, robot.com_in_body, robot.inertia_about_com)
        )
        self._hooked: Payload | None = None
        self._applied_mass_scale = 1.0
        self._props = self._body_props
        self._robot_corners = robot.corners_in_body
        self.contact_points_in_body = self._robot_corners
        # state
        R0 = matrix_from_rpy(np.asarray(start_rpy, dtype=float))
        if start_position is None:
            lowest = float(np.min(self._robot_corners @ R0.T, axis=0)[2])
            start_position = (0.0, 0.0, environment.ground.height - lowest)
        self._R = np.ascontiguousarray(R0, dtype=float)
        self._p = np.array(start_position, dtype=float)
        if self._p.shape != (3,) or not np.all(np.isfinite(self._p)):
            raise SimError(f"start_position must be 3 finite numbers [m], got {start_position!r}")
        n = 6 + m
        self._x = np.zeros(n)  # generalized velocity at the last half step
        self._x_now = np.zeros(n)  # estimate at the current whole step
        self._L0 = np.full(m, float(initial_payout))
        self._L0_previous = self.L0.copy()
        #: (m,) wire wound round a pillar behind an anchor (sim.wrap): the encoders read
        #: L0 + offset, the paid-out length, while L0 is the free length to the anchor
        #: (a view of the winches' plant row: the drum radius follows the paid-out length)
        self.encoder_offsets = self.winches.drum[DRUM_PAID_OFFSET]
        self._k = 0
        self._now = 0.0
        self._first_kick = True
        self._integrator = Integrator(self)
        self._set_contact_points(self._robot_corners)
        self.events: list[dict[str, Any]] = []
        self.payloads: dict[str, FreeBox] = {}
        for p in environment.payloads:
            box = FreeBox(p.name, p.size, p.position)
            box.settle(self.surfaces)
            self.payloads[p.name] = box
        # sensors
        self.odometry_config = odometry if odometry is not None else OdometryConfig()
        scale_error = self.plant.get("odometry_scale_error")
        if scale_error != 0.0:  # the plant's camera, not the configured one
            self.odometry_config = replace(self.odometry_config, scale_error=scale_error)
        T_cam_body = robot.transform_camera_to_body
        self.transform_odom_to_world = self.transform_body_to_world @ T_cam_body
        self.odometry = Odometry(
            self.odometry_config,
            T_cam_body,
            self.transform_odom_to_world,
            sensor_rng(self.seed, STREAM_ODOMETRY),
        )
        steps = 1.0 / (self.odometry_config.rate_hz * self.dt)
        self._odometry_every = max(1, round(steps))
        self.encoders = Encoders(robot.winch, encoder_counts_per_rev)
        self.current_sensor = CurrentSensor(current_noise, sensor_rng(self.seed, STREAM_CURRENT))
        self.odometry.sample(
            0.0, self.rotation, self.position, self._x[:3], self._x[3:6], delayed=False
        )
        #: wind outdoors and relocalisation jumps (sim.world_disturbances)
        self.disturbances = Disturbances(self)

    # ----------------------------------------------------------------- clock
    def now(self) -> float:
        """Simulated time [s] (a whole number of steps)."""
        return self._now

    def sleep_until(self, t: float) -> None:
        """Advance the physics in steps of ``dt`` until ``now() >= t`` (no more).

        A target within 1e-6 ``dt`` of a step boundary counts as that boundary
        (so float noise in ``t`` never costs an extra step); ``now()`` then
        reports ``t``. Targets in the past do nothing.
        """
        target = int(math.ceil(t / self.dt - 1e-6))
        while self._k < target:
            self.step()
        if self._now < t:
            self._now = float(t)
        if self.real_time_pacing > 0.0:
            self._pace()

    def _pace(self) -> None:
        """Hold simulated time at most ``real_time_pacing`` times wall time (ahead of it by
        at most :data:`PACE_SLACK` of wall time between sleeps)."""
        now = time.monotonic()
        factor = self.real_time_pacing
        if self._wall_start is None:
            self._wall_start = now - self._now / factor
        ahead = self._wall_start + self._now / factor - now
        if ahead > PACE_SLACK:
            time.sleep(ahead)

    def step(self) -> None:
        """Advance one ``dt``: physics (``substeps``), events, sensor sampling."""
        self._L0_previous[:] = self.L0
        for hook in self.pre_step_hooks:
            hook(self._k * self.dt)
        if self.disturbances.due(self._k):
            self.disturbances.update(self)
        self._apply_model_scale()
        h = self.dt / self.substeps
        t0 = self._k * self.dt
        for j in range(self.substeps):
            self._substep(h, t0 + (j + 1) * h)
        self._k += 1
        self._now = self._k * self.dt
        if self._fleet is not None and self._fleet.due(self._k):
            self._fleet.step()
        if self._k % self._odometry_every == 0:
            x = self._x_now
            self.odometry.sample(self._now, self.rotation, self.position, x[:3], x[3:6])

    # ------------------------------------------------------------- state
    @property
    def rotation(self) -> Array:
        """Body-to-world rotation (3x3), updated in place by every step."""
        return self._R

    @rotation.setter
    def rotation(self, value: ArrayLike) -> None:
        self._R[:] = value

    @property
    def position(self) -> Array:
        """Body centre [m, world], updated in place by every step."""
        return self._p

    @position.setter
    def position(self, value: ArrayLike) -> None:
        self._p[:] = value

    @property
    def L0(self) -> Array:
        """(m,) unstretched free wire lengths [m], updated in place by every step."""
        return self._L0

    @L0.setter
    def L0(self, value: ArrayLike) -> None:
        self._L0[:] = value

    @property
    def external_wrench_in_world(self) -> Array:
        """Extra wrench on the body about its centre, world axes [N, N m] (gusts, faults)."""
        return self._wrench

    @external_wrench_in_world.setter
    def external_wrench_in_world(self, value: ArrayLike) -> None:
        self._wrench[:] = value

    @property
    def aero_linear_damping(self) -> float:
        """Air drag on the CoM velocity [N s/m]."""
        return self._aero[0]

    @aero_linear_damping.setter
    def aero_linear_damping(self, value: float) -> None:
        self._aero = (float(value), self._aero[1])
        self._integrator.set_mass(self._props)

    @property
    def aero_angular_damping(self) -> float:
        """Air drag on the angular velocity [N m s]."""
        return self._aero[1]

    @aero_angular_damping.setter
    def aero_angular_damping(self, value: float) -> None:
        self._aero = (self._aero[0], float(value))
        self._integrator.set_mass(self._props)

    # ------------------------------------------------------------- physics
    def _apply_model_scale(self) -> None:
        s = self.model_scale
        self.wires.stiffness_scale = s.wire_stiffness
        self.contact.friction_scale = s.contact_friction
        winches = self.winches
        if s.winch_friction is not winches.friction_scale:  # replaced, not mutated
            winches.friction_scale[:] = s.winch_friction
        if s.winch_efficiency is not winches.efficiency_scale:
            winches.efficiency_scale[:] = s.winch_efficiency
        if s.mass != self._applied_mass_scale:
            self._applied_mass_scale = s.mass
            self._update_mass_properties()

    def _update_mass_properties(self) -> None:
        props = self._body_props.scaled(self._applied_mass_scale)
        if self._hooked is not None:
            p = self._hooked
            mass, inertia = p.mass, p.inertia_about_com
            scale = self.plant.get("payload_mass_scale")
            if scale != 1.0:  # the box weighs other than the mission says
                mass, inertia = mass * scale, np.asarray(inertia) * scale
            props = props.combined_with(MassProperties(mass, p.hook_offset_in_body, inertia))
        self._props = props
        self._integrator.set_mass(props)

    def _set_contact_points(self, points_in_body: Array) -> None:
        self.contact_points_in_body = points_in_body
        #: bounding radius of the contact points about the body centre [m]
        self.contact_radius = float(np.max(np.linalg.norm(points_in_body, axis=1)))
        self._integrator.set_contact_points(points_in_body)

    def _substep(self, h: float, t: float) -> None:
        events = self._integrator.step(h, t)
        if events:
            self._record_events(events, t)
        for box in self.payloads.values():
            if not box.resting:
                box.step(h, self.surfaces, self.gravity)

    def _record_events(self, events: int, t: float) -> None:
        """Events of one step from the kernel's flags."""
        if events & EVENT_WIRE_BROKE:
            wires = self.wires
            for i in np.flatnonzero(wires.broke_now):
                tension = float(wires.break_tensions[i])
                self._event(t, "wire_break", winch=int(i), tension=tension)
        if events & EVENT_STOP:
            for i in np.flatnonzero(self._integrator.stop_reached):
                kind = "end_of_wire" if self.L0[i] >= self.wire_capacity else "wire_fully_wound"
                self._event(t, kind, winch=int(i), length=float(self.L0[i]))
        if events & EVENT_CONTACT_ONSET:
            for s in np.flatnonzero(self._integrator.surface_flags[SURFACE_ONSET]):
                self._event(t, "contact_onset", surface=self.surfaces.names[int(s)])

    def _event(self, t: float, kind: str, **fields: Any) -> None:
        self.events.append({"t": round(t, 9), "kind": kind, **fields})

    # --------------------------------------------------------------- wires
    def attach_wire(self, winch: int, anchor_in_world: ArrayLike, slack: float = 0.02) -> None:
        """Tie wire ``winch`` to a point: ``L0`` = current distance + ``slack``.

        Args:
            winch: winch index.
            anchor_in_world: anchor [m, world].
            slack: extra free length [m] (the wire starts just slack; negative
                values tie it pre-stretched).

        Raises:
            SimError: bad index or point, a broken wire, or the anchor out of
                reach of the wire on the drum.
        """
        i = self.wires.check_winch(winch)
        anchor = self.wires.check_point(anchor_in_world)
        if self.wires.broken[i]:
            raise SimError(f"wire {i} is broken and cannot be attached again")
        kind = anchor_kind(self, anchor)
        offset = self.plant.anchor_offset(i, kind)
        if np.any(offset):  # the true anchor is not quite where the mission says
            anchor = anchor + offset
        self.winches.drum[DRUM_ANCHOR_COMPLIANCE, i] = self.plant.anchor_compliance(kind)
        distance = self.wires.distance(i, self.rotation, self.position, anchor)
        length = distance + float(slack)
        if not 0.0 < length <= self.wire_capacity:
            raise SimError(
                f"cannot attach wire {i}: it needs {length:.3f} m of free wire (distance "
                f"{distance:.3f} m + slack {slack} m) but the drum holds 0..{self.wire_capacity} m"
            )
        self.wires.attach(i, anchor)
        self.L0[i] = length
        self._L0_previous[i] = length
        self._x[6 + i] = 0.0
        self._x_now[6 + i] = 0.0
        self._event(self._now, "wire_attached", winch=i, length=length)

    def detach_wire(self, winch: int) -> None:
        """Untie wire ``winch`` (it keeps its paid-out length)."""
        i = self.wires.check_winch(winch)
        self.wires.detach(i)
        self._event(self._now, "wire_detached", winch=i)

    def move_anchor(
        self, winch: int, anchor_in_world: ArrayLike, velocity_in_world: ArrayLike = (0, 0, 0)
    ) -> None:
        """Move an attached wire's anchor (drone carrying the end, wrap point) [m, m/s]."""
        self.wires.move_anchor(winch, anchor_in_world, velocity_in_world)

    def set_winch_command(self, currents: Array, modes: Array, payout_tension: float) -> None:
        """Winch command (validated by :class:`sim.robot.SimRobot`); acts from the next step."""
        self.winches.set_command(currents, modes, payout_tension)
