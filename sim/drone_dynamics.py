"""A minimal velocity-mode multicopter for the simulated drone endpoints.

Stand-in for ``sim.drones.SimDrone`` (same method names, so the endpoints in
:mod:`sim.mavlink_vehicle` and :mod:`sim.tello_server` can take either). The
autopilot of a small drone tracks a velocity command; seen from outside, that
closed loop is close to first order, with acceleration and speed limits:

.. math::

    v^{ref}_{world} = R_z(\\psi)\\, \\mathrm{sat}(v^{cmd}_{body}), \\qquad
    \\dot v = \\mathrm{sat}_{a_{max}}\\big((v^{ref} - v) / \\tau\\big), \\qquad
    \\dot r = (r^{cmd} - r) / \\tau_\\psi, \\qquad \\dot \\psi = r

(``body``: FLU, level, heading ``psi`` about world z counter-clockwise; ``r``
the yaw rate [rad/s]). Each step uses the exact first-order decay
``1 - exp(-dt / tau)`` before the acceleration limit, so it is stable for any
``dt``. Tilt is the small-angle attitude that produces the horizontal
acceleration: ``pitch = atan(a_forward / g)``, ``roll = -atan(a_left / g)``
(nose down accelerates forward).

Ground: the drone starts resting at ``position_in_world`` (ground height
``z0``) and cannot go below it. It leaves the ground only while armed and
commanded up. :meth:`takeoff` arms and climbs at ``takeoff_speed`` to
``hover_height`` above the ground (slowing with the critically damped gain
``1 / (4 tau)`` near it) (velocity commands are ignored until then);
:meth:`land` descends at ``land_speed`` and disarms on touchdown;
:meth:`emergency` stops the motors: the drone falls (``g``) to the ground.

Odometry: the drone's own frame ``odom`` is its pose at construction (z up, x
along its heading); readings drift with a constant, seeded velocity bias
``drift_velocity`` [m/s] (per axis, 1 sigma) while flying, as visual odometry does.
Battery: drains at ``1 / flight_time`` per second while armed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cubix_mission.errors import ConfigError

__all__ = ["VelocityDroneParams", "DroneTruth", "VelocityDrone"]

GRAVITY = 9.81  #: [m/s^2]


@dataclass(frozen=True)
class VelocityDroneParams:
    """Closed-loop response and limits (Tello-EDU-like defaults; SI).

    Attributes:
        tau: velocity time constant [s].
        tau_yaw: yaw-rate time constant [s].
        max_speed_xy: horizontal speed limit [m/s].
        max_speed_z: vertical speed limit [m/s].
        max_acceleration: acceleration limit [m/s^2].
        max_yaw_rate: [rad/s].
        hover_height: height above ground after :meth:`VelocityDrone.takeoff` [m].
        takeoff_speed, land_speed: auto climb and descent speeds [m/s].
        flight_time: battery endurance while armed [s] (Tello EDU: 13 min).
        drift_velocity: odometry drift, 1-sigma per axis [m/s].
    """

    tau: float = 0.25
    tau_yaw: float = 0.15
    max_speed_xy: float = 2.0
    max_speed_z: float = 1.0
    max_acceleration: float = 4.0
    max_yaw_rate: float = math.radians(100.0)
    hover_height: float = 1.0
    takeoff_speed: float = 0.8
    land_speed: float = 0.6
    flight_time: float = 13.0 * 60.0
    drift_velocity: float = 0.002

    def __post_init__(self) -> None:
        for name in ("tau", "tau_yaw", "max_speed_xy", "max_speed_z", "max_acceleration"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(
                    f"VelocityDroneParams.{name} must be > 0, got {getattr(self, name)}"
                )
        for name in ("max_yaw_rate", "hover_height", "takeoff_speed", "land_speed", "flight_time"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(
                    f"VelocityDroneParams.{name} must be > 0, got {getattr(self, name)}"
                )
        if self.drift_velocity < 0.0:
            raise ConfigError(f"drift_velocity must be >= 0, got {self.drift_velocity}")


@dataclass(frozen=True)
class DroneTruth:
    """Ground truth of the drone at time ``t`` (world frame, z up).

    Attributes:
        t: simulated time [s].
        position_in_world: [m], (3,).
        yaw_in_world: heading about world z, counter-clockwise [rad].
        velocity_in_world: [m/s], (3,).
        yaw_rate: [rad/s].
        roll, pitch: small-angle tilt [rad] (FLU: roll about x, pitch about y).
    """

    t: float
    position_in_world: np.ndarray
    yaw_in_world: float
    velocity_in_world: np.ndarray
    yaw_rate: float
    roll: float
    pitch: float


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class VelocityDrone:
    """A velocity-mode multicopter (module docstring for the model).

    Args:
        position_in_world: start position, resting on the ground [m].
        yaw_in_world: start heading [rad].
        params: response and limits.
        seed: seed of the odometry drift.
    """

    def __init__(
        self,
        position_in_world=(0.0, 0.0, 0.0),
        yaw_in_world: float = 0.0,
        params: VelocityDroneParams | None = None,
        seed: int = 0,
    ) -> None:
        self.params = params or VelocityDroneParams()
        self._p = np.array(position_in_world, dtype=float).reshape(3)
        self._ground_z = float(self._p[2])
        self._origin = self._p.copy()
        self._yaw0 = float(yaw_in_world)
        self._yaw = float(yaw_in_world)
        self._v = np.zeros(3)
        self._r = 0.0
        self._a = np.zeros(3)
        self._t = 0.0
        self._cmd_v = np.zeros(3)
        self._cmd_r = 0.0
        self._phase = "idle"  # idle | takeoff | fly | land | fall
        self.armed = False
        self.battery = 1.0
        self._drift_v = np.random.default_rng(seed).normal(0.0, self.params.drift_velocity, 3)
        self._drift_p = np.zeros(3)

    # -- commands ---------------------------------------------------------
    @property
    def flying(self) -> bool:
        """Off the ground (or falling to it)."""
        return self._phase in ("takeoff", "fly", "land", "fall") and self._height() > 1e-3

    def arm(self) -> None:
        """Spin up the motors on the ground (no lift until commanded up)."""
        if self._phase == "fall":
            raise ConfigError("cannot arm while falling after an emergency stop")
        self.armed = True

    def disarm(self) -> None:
        """Stop the motors; in the air this is an emergency stop."""
        if self.flying:
            self.emergency()
        self.armed = False
        self._phase = "idle"

    def takeoff(self) -> None:
        """Arm and climb to ``hover_height`` above the ground."""
        self.arm()
        self._phase = "takeoff"

    def land(self) -> None:
        """Descend at ``land_speed``; disarm on touchdown."""
        if self.armed:
            self._phase = "land"

    def emergency(self) -> None:
        """Motors off at once: the drone falls."""
        self.armed = False
        self._phase = "fall" if self._height() > 1e-3 else "idle"

    def set_velocity_command(self, v_body_flu, yaw_rate: float) -> None:
        """Velocity setpoint in the level body frame FLU [m/s] and yaw rate [rad/s]."""
        v = np.asarray(v_body_flu, dtype=float).reshape(3)
        if not (np.all(np.isfinite(v)) and math.isfinite(yaw_rate)):
            raise ConfigError(f"velocity command must be finite, got {v}, {yaw_rate}")
        p = self.params
        speed_xy = math.hypot(v[0], v[1])
        if speed_xy > p.max_speed_xy:
            v[:2] *= p.max_speed_xy / speed_xy
        v[2] = min(max(v[2], -p.max_speed_z), p.max_speed_z)
        self._cmd_v = v
        self._cmd_r = min(max(float(yaw_rate), -p.max_yaw_rate), p.max_yaw_rate)

    # -- physics ----------------------------------------------------------
    def _height(self) -> float:
        return float(self._p[2] - self._ground_z)

    def _reference(self) -> tuple[np.ndarray, float]:
        p = self.params
        if self._phase == "takeoff":
            left = p.hover_height - self._height()
            if left <= 0.01:
                self._phase = "fly"
                self._cmd_v, self._cmd_r = np.zeros(3), 0.0
            else:  # critically damped approach: gain 1 / (4 tau) on the first-order lag
                climb = min(p.takeoff_speed, left / (4.0 * p.tau) + 0.02)
                return np.array([0.0, 0.0, climb]), 0.0
        if self._phase == "land":
            return np.array([0.0, 0.0, -p.land_speed]), 0.0
        if self.armed and self._phase == "fly":
            return _rz(self._yaw) @ self._cmd_v, self._cmd_r
        if self.armed and self._phase == "idle":  # on the ground: only a climb lifts it
            return np.array([0.0, 0.0, max(self._cmd_v[2], 0.0)]), 0.0
        return np.zeros(3), 0.0

    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s]."""
        if not dt > 0.0:
            raise ConfigError(f"step dt must be > 0, got {dt}")
        p = self.params
        v_ref, r_ref = self._reference()
        v_old = self._v.copy()
        if self._phase == "fall":
            self._v = self._v + np.array([0.0, 0.0, -GRAVITY]) * dt
        elif self.armed:
            dv = (v_ref - self._v) * (1.0 - math.exp(-dt / p.tau))
            dv_max = p.max_acceleration * dt
            n = float(np.linalg.norm(dv))
            if n > dv_max:
                dv *= dv_max / n
            self._v = self._v + dv
            self._r += (r_ref - self._r) * (1.0 - math.exp(-dt / p.tau_yaw))
        self._a = (self._v - v_old) / dt
        self._p = self._p + 0.5 * (v_old + self._v) * dt
        self._yaw = math.remainder(self._yaw + self._r * dt, 2.0 * math.pi)
        if self._p[2] <= self._ground_z:
            self._p[2] = self._ground_z
            if self._v[2] <= 0.0:
                self._v[:] = 0.0
                self._r = 0.0
                if self._phase in ("land", "fall"):
                    self.armed = False
                    self._phase = "idle"
        elif self._phase == "idle" and self.armed:
            self._phase = "fly"  # lifted off by a velocity command
        if self.flying:
            self._drift_p += self._drift_v * dt
        if self.armed:
            self.battery = max(0.0, self.battery - dt / p.flight_time)
        self._t += dt

    # -- readings ---------------------------------------------------------
    @property
    def state(self) -> DroneTruth:
        """Ground truth."""
        R_T = _rz(self._yaw).T
        a_body = R_T @ self._a
        return DroneTruth(
            t=self._t,
            position_in_world=self._p.copy(),
            yaw_in_world=self._yaw,
            velocity_in_world=self._v.copy(),
            yaw_rate=self._r,
            roll=-math.atan2(a_body[1], GRAVITY),
            pitch=math.atan2(a_body[0], GRAVITY),
        )

    def odometry(self) -> tuple[np.ndarray, float, np.ndarray]:
        """The drone's own estimate in ``odom``: position [m], yaw [rad], velocity [m/s].

        .. math::

            p_{odom} = R_z(\\psi_0)^T (p_{world} - p_0) + d(t), \\qquad
            \\psi_{odom} = \\psi - \\psi_0
        """
        R0_T = _rz(self._yaw0).T
        position = R0_T @ (self._p - self._origin) + self._drift_p
        velocity = R0_T @ self._v + (self._drift_v if self.flying else 0.0)
        return position, math.remainder(self._yaw - self._yaw0, 2.0 * math.pi), velocity
