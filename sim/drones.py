"""A simulated small multicopter in velocity mode (Tello-EDU-like), with drifting odometry.

Public API of :class:`SimDrone` (kept small on purpose: the simulated MAVLink and
Tello endpoints and the in-process :class:`sim.drone_link.SimDroneLink` drive it):

- commands: :meth:`~SimDrone.takeoff`, :meth:`~SimDrone.land`,
  :meth:`~SimDrone.set_velocity_command` ``(v_body_flu, yaw_rate)``,
  :meth:`~SimDrone.arm`, :meth:`~SimDrone.disarm`, :meth:`~SimDrone.emergency`;
- readings: :attr:`~SimDrone.state` (truth, :class:`DroneTruth`),
  :meth:`~SimDrone.odometry` (the drone's own drifting estimate),
  :attr:`~SimDrone.armed`, :attr:`~SimDrone.flying`, :attr:`~SimDrone.battery`;
- stepping: :meth:`~SimDrone.step` ``(dt)`` (a :class:`sim.world.SimWorld` calls it
  for the drones it owns; a stand-alone endpoint may call it itself);
- wire hooks (used by :mod:`sim.wrap`): :meth:`~SimDrone.set_external_force` and
  :meth:`~SimDrone.set_tether`;
- contact hooks (used by :mod:`sim.drone_contact`): :meth:`~SimDrone.apply_contact`,
  :meth:`~SimDrone.crash` and :attr:`~SimDrone.crashed`.

Model. The autopilot tracks the velocity command in the level body frame FLU
(x forward, y left, z up; heading ``psi`` about world z). Seen from outside, that
loop is first order with limits, and its integrator rejects a steady external
force (wire back-tension, wind) after a lag:

.. math::

    v^{ref} = R_z(\\psi)\\, \\mathrm{sat}(v^{cmd}), \\qquad
    a^{des} = (v^{ref} - v)\\,\\frac{1 - e^{-h/\\tau}}{h}, \\qquad
    \\dot{\\hat d} = (d - \\hat d) / \\tau_d,

    a^{thr} = \\mathrm{sat}_{a_{max}}(a^{des} - \\hat d), \\qquad
    \\dot v = a^{thr} + d, \\qquad d = F_{ext} / m + a_{gust}

(``h`` the step; the exact first-order decay makes the undisturbed response
exact for any step). ``a_gust`` is an Ornstein-Uhlenbeck acceleration (seeded).
The yaw rate follows its command with ``tau_yaw``. The attitude is the small
tilt that produces ``a^thr``: ``pitch = atan(a_fwd / g)`` (nose down
accelerates forward), ``roll = -atan(a_left / g)``; the camera tilts with it.

A tether (:meth:`set_tether`, the wire end held at a fixed free length)
is a kinematic constraint: past its length the drone is put back on the sphere
and loses its outward velocity (an inelastic wire; the wire is far stiffer than
anything the drone can pull, so no spring is integrated).

Phases: on the ground (disarmed or idle), taking off (climbs at up to
``takeoff_speed`` to ``hover_height`` above the ground with a critically damped
height hold, commands ignored),
flying, landing (descends at ``land_speed``, disarms on touchdown), falling
(after :meth:`emergency` or :meth:`crash`; a crashed drone does not arm again).
Without a velocity command for ``command_timeout`` the drone hovers (commands zero
velocity), as Tello's and PX4's do.

Odometry (visual-inertial, like the Tello's downward camera): the frame
``odom`` is the drone's pose at construction (z up, x along its heading).
Readings integrate the true displacement rotated by a heading error that
random-walks, scaled by ``1 + scale_error``, plus a random walk per metre
travelled and per second flown:

.. math::

    p^{odom} \\mathrel{+}= R_z(\\delta\\psi)\\,(1 + s)\\,R_z(\\psi_0)^T \\Delta p
        + \\sigma_{d} \\sqrt{|\\Delta p|}\\, n_1 + \\sigma_{t} \\sqrt{h}\\, n_2,
    \\qquad \\psi^{odom} = \\psi - \\psi_0 + \\delta\\psi.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from cubix_mission.errors import ConfigError
from drone.rotation import matrix_from_yaw, rotate_by_yaw
from sim.drone_types import GRAVITY, DroneTruth, SimDroneConfig, rotation_from_yaw_tilt

__all__ = ["SimDroneConfig", "DroneTruth", "SimDrone", "rotation_from_yaw_tilt"]

_IDLE, _TAKEOFF, _FLY, _LAND, _FALL = "idle", "takeoff", "fly", "land", "fall"
#: gust scale per axis (vertical gusts half the horizontal ones)
_GUST_AXES = np.array([1.0, 1.0, 0.5])


@dataclass
class _Tether:
    centre: np.ndarray
    length: float


@dataclass
class _Odometry:
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    heading_error: float = 0.0
    scale: float = 1.0
    velocity_noise: np.ndarray = field(default_factory=lambda: np.zeros(3))


class SimDrone:
    """A velocity-mode multicopter (model in the module docstring).

    Args:
        position_in_world: start position, resting on the ground [m].
        yaw_in_world: start heading [rad].
        config: response, limits, noise and camera mount.
        rng: source of gusts and odometry drift (a world gives each drone its
            own child generator of the run seed); None: no gusts, no drift.
        ground_height: z of the ground below the drone [m] (default: the start z).
        name: for messages.
    """

    def __init__(
        self,
        position_in_world=(0.0, 0.0, 0.0),
        yaw_in_world: float = 0.0,
        config: SimDroneConfig | None = None,
        rng: np.random.Generator | None = None,
        ground_height: float | None = None,
        name: str = "drone",
    ) -> None:
        self.config = config or SimDroneConfig()
        self.name = name
        p = np.array(position_in_world, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)) or not math.isfinite(yaw_in_world):
            raise ConfigError(f"drone {name}: start pose must be finite, got {p}, {yaw_in_world}")
        self.ground_height = float(p[2] if ground_height is None else ground_height)
        if p[2] < self.ground_height:
            raise ConfigError(f"drone {name}: start z {p[2]} m is below the ground")
        self.rng = rng
        self._p = p
        self._v = np.zeros(3)
        self._yaw = float(yaw_in_world)
        self._r = 0.0
        self._a_thrust = np.zeros(3)
        self._d_hat = np.zeros(3)
        self._gust = np.zeros(3)
        self._force = np.zeros(3)
        self._tether: _Tether | None = None
        self._t = 0.0
        self._cmd_v = np.zeros(3)
        self._cmd_r = 0.0
        self._t_cmd = -math.inf
        self._phase = _IDLE
        self.armed = False
        self.battery = 1.0
        #: why the drone crashed (:meth:`crash`), None while it is whole
        self.crashed: str | None = None
        #: downward speed of the last touchdown on the ground [m/s] (0 before any)
        self.touchdown_speed = 0.0
        self._origin = p.copy()
        self._yaw0 = float(yaw_in_world)
        self._R0_T = matrix_from_yaw(-self._yaw0)
        self._odo = _Odometry()
        if rng is not None:
            self._odo.scale = 1.0 + float(rng.normal(0.0, self.config.odometry_scale_error))
        #: (t, x, y, z, yaw, roll, pitch) after each step, for delayed camera frames
        self.history: deque[tuple[float, ...]] = deque(maxlen=200)
        self._record()

    # ----------------------------------------------------------------- commands
    @property
    def flying(self) -> bool:
        """Off the ground (or falling to it)."""
        return self._phase != _IDLE and self._height() > 1e-3

    @property
    def phase(self) -> str:
        """``idle``, ``takeoff``, ``fly``, ``land`` or ``fall``."""
        return self._phase

    @property
    def t(self) -> float:
        """Time of the last step [s]."""
        return self._t

    def arm(self) -> None:
        """Spin up the motors on the ground (no lift until commanded up); a crashed
        drone's motors stay off."""
        if self.crashed is not None:
            return
        if self._phase == _FALL:
            raise ConfigError(f"drone {self.name}: cannot arm while falling")
        self.armed = True

    def disarm(self) -> None:
        """Stop the motors; in the air this is an emergency stop."""
        if self.flying:
            self.emergency()
            return
        self.armed = False
        self._phase = _IDLE

    def takeoff(self) -> None:
        """Arm and climb to ``hover_height`` above the ground (no-op when flying)."""
        if self._phase in (_TAKEOFF, _FLY) or self.crashed is not None:
            return
        self.arm()
        self._phase = _TAKEOFF

    def land(self) -> None:
        """Descend at ``land_speed``; disarm on touchdown."""
        if self.armed and self._phase != _IDLE:
            self._phase = _LAND
        elif self.armed:
            self.armed = False

    def emergency(self) -> None:
        """Motors off at once: the drone falls."""
        self.armed = False
        self._phase = _FALL if self._height() > 1e-3 else _IDLE

    def crash(self, reason: str) -> None:
        """A hard hit (:mod:`sim.drone_contact`): motors off, the drone falls and stays
        down; the first ``reason`` is kept in :attr:`crashed`."""
        if self.crashed is None:
            self.crashed = reason
        self.emergency()

    def set_velocity_command(self, v_body_flu, yaw_rate: float) -> None:
        """Velocity setpoint in the level body frame FLU [m/s] and yaw rate [rad/s].

        Saturated to the speed and yaw-rate limits; it holds until replaced or
        until ``command_timeout`` passes without a new one.

        Raises:
            ConfigError: non-finite values or not 3 components.
        """
        v = np.array(v_body_flu, dtype=float).reshape(-1)
        if v.shape != (3,) or not (np.all(np.isfinite(v)) and math.isfinite(yaw_rate)):
            raise ConfigError(
                f"drone {self.name}: velocity command must be 3 finite numbers [m/s] and a "
                f"finite yaw rate [rad/s], got {v_body_flu!r}, {yaw_rate!r}"
            )
        c = self.config
        speed_xy = math.hypot(v[0], v[1])
        if speed_xy > c.max_speed_xy:
            v[:2] *= c.max_speed_xy / speed_xy
        v[2] = min(max(v[2], -c.max_speed_z), c.max_speed_z)
        self._cmd_v = v
        self._cmd_r = min(max(float(yaw_rate), -c.max_yaw_rate), c.max_yaw_rate)
        self._t_cmd = self._t

    # ----------------------------------------------------------------- wire hooks
    def set_external_force(self, force_in_world) -> None:
        """External force on the drone (wire back-tension) [N, world]; holds until replaced."""
        f = np.asarray(force_in_world, dtype=float).reshape(3)
        if not all(map(math.isfinite, f.tolist())):
            raise ConfigError(f"drone {self.name}: external force must be finite, got {f}")
        self._force = f

    def set_tether(self, centre_in_world=None, length: float = 0.0) -> None:
        """Keep the drone within ``length`` [m] of ``centre_in_world`` [m]; None removes it."""
        if centre_in_world is None:
            self._tether = None
            return
        centre = np.asarray(centre_in_world, dtype=float).reshape(3)
        finite = all(map(math.isfinite, centre.tolist()))
        if not (finite and math.isfinite(length) and length >= 0.0):
            raise ConfigError(f"drone {self.name}: bad tether {centre}, {length}")
        self._tether = _Tether(centre, float(length))

    def apply_contact(self, position_in_world, velocity_in_world) -> None:
        """Position [m] and velocity [m/s] a contact solve resolved after :meth:`step`
        (the odometry sees the push, noise-free; the last history entry is redone)."""
        p_old = self._p
        self._p = np.array(position_in_world, dtype=float).reshape(3)
        self._v = np.array(velocity_in_world, dtype=float).reshape(3)
        self._odometry_displacement(self._p - p_old)
        self.history.pop()
        self._record()

    # ----------------------------------------------------------------- physics
    def _height(self) -> float:
        return float(self._p[2] - self.ground_height)

    def _reference(self) -> tuple[np.ndarray, float]:
        c = self.config
        if self._phase == _TAKEOFF:
            # critically damped height hold on the first-order velocity loop: gain 1 / (4 tau)
            gap = c.hover_height - self._height()
            if gap < 5e-3:
                self._phase = _FLY
                self._cmd_v, self._cmd_r, self._t_cmd = np.zeros(3), 0.0, self._t
            else:
                return np.array([0.0, 0.0, min(c.takeoff_speed, gap / (4.0 * c.tau))]), 0.0
        if self._phase == _LAND:
            return np.array([0.0, 0.0, -c.land_speed]), 0.0
        if self._phase == _FLY and self.armed:
            if self._t - self._t_cmd > c.command_timeout:
                return np.zeros(3), 0.0
            return rotate_by_yaw(self._cmd_v, self._yaw), self._cmd_r
        if self.armed and self._phase == _IDLE:  # on the ground: only a climb lifts it
            return np.array([0.0, 0.0, max(self._cmd_v[2], 0.0)]), 0.0
        return np.zeros(3), 0.0

    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s] (module docstring).

        Raises:
            ConfigError: ``dt`` not positive.
        """
        if not dt > 0.0:
            raise ConfigError(f"drone step dt must be > 0, got {dt}")
        c = self.config
        self._update_gust(dt)
        v_ref, r_ref = self._reference()
        p_old = self._p.copy()
        airborne = self.flying or self._phase == _TAKEOFF or (self.armed and v_ref[2] > 0.0)
        if self._phase == _FALL:
            self._a_thrust[:] = 0.0
            self._v = self._v + (np.array([0.0, 0.0, -GRAVITY]) + self._force / c.mass) * dt
        elif self.armed and airborne:
            d = self._force / c.mass + self._gust
            self._d_hat += (d - self._d_hat) * (1.0 - math.exp(-dt / c.disturbance_tau))
            a_des = (v_ref - self._v) * ((1.0 - math.exp(-dt / c.tau)) / dt)
            a_thr = a_des - self._d_hat
            ax, ay, az = a_thr.tolist()
            n = math.sqrt(ax * ax + ay * ay + az * az)
            if n > c.max_acceleration:
                a_thr *= c.max_acceleration / n
            self._a_thrust = a_thr
            self._v = self._v + (a_thr + d) * dt
            self._r += (r_ref - self._r) * (1.0 - math.exp(-dt / c.tau_yaw))
        else:
            self._a_thrust[:] = 0.0
            self._d_hat[:] = 0.0
        self._p = self._p + self._v * dt
        self._yaw = math.remainder(self._yaw + self._r * dt, 2.0 * math.pi)
        self._constrain()
        if self._p[2] <= self.ground_height:
            self._p[2] = self.ground_height
            if self._v[2] <= 0.0:
                self.touchdown_speed = -float(self._v[2])
                self._v[:] = 0.0
                self._r = 0.0
                self._a_thrust[:] = 0.0
                if self._phase in (_LAND, _FALL):
                    self.armed = False
                    self._phase = _IDLE
                elif self._phase == _FLY:
                    self._phase = _IDLE  # touched down under velocity commands
        elif self._phase == _IDLE and self.armed:
            self._phase = _FLY  # lifted off by a climb command
        self._update_odometry(self._p - p_old, dt)
        if self.armed:
            self.battery = max(0.0, self.battery - dt / c.flight_time)
        self._t += dt
        self._record()

    def _constrain(self) -> None:
        tether = self._tether
        if tether is None:
            return
        d = self._p - tether.centre
        dx, dy, dz = d.tolist()
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        if r > tether.length and r > 1e-9:
            n = d / r
            self._p = tether.centre + n * tether.length
            outward = float(self._v @ n)
            if outward > 0.0:
                self._v = self._v - outward * n

    def _update_gust(self, dt: float) -> None:
        c = self.config
        if self.rng is None or c.gust_sigma == 0.0:
            return
        a = math.exp(-dt / c.gust_time_constant)
        sigma = c.gust_sigma * math.sqrt(1.0 - a * a)
        n = self.rng.standard_normal(3)
        self._gust = a * self._gust + sigma * n * _GUST_AXES

    def _odometry_displacement(self, displacement: np.ndarray) -> None:
        odo = self._odo
        odo.position += odo.scale * rotate_by_yaw(self._R0_T @ displacement, odo.heading_error)

    def _update_odometry(self, displacement: np.ndarray, dt: float) -> None:
        odo, c = self._odo, self.config
        self._odometry_displacement(displacement)
        if self.rng is not None and self.flying:
            n = self.rng.standard_normal(7)
            odo.velocity_noise = c.odometry_velocity_noise * n[4:]
            dx, dy, dz = displacement.tolist()
            distance = math.sqrt(dx * dx + dy * dy + dz * dz)
            walk = c.odometry_distance_drift * math.sqrt(distance)
            walk_t = c.odometry_time_drift * math.sqrt(dt)
            odo.position += (walk + walk_t) * n[:3] / math.sqrt(2.0)
            odo.heading_error += c.odometry_heading_drift * math.sqrt(dt) * n[3]

    def _record(self) -> None:
        roll, pitch = self._tilt()
        p = self._p
        self.history.append((self._t, p[0], p[1], p[2], self._yaw, roll, pitch))

    def _tilt(self) -> tuple[float, float]:
        a = self._a_thrust
        a_fwd, a_left, _ = rotate_by_yaw(a, -self._yaw)
        g = GRAVITY + a[2]
        return -math.atan2(a_left, g), math.atan2(a_fwd, g)

    # ----------------------------------------------------------------- readings
    @property
    def position_in_world(self) -> np.ndarray:
        """Where the drone's centre is now [m] (a copy; :attr:`state` without the rest)."""
        return self._p.copy()

    @property
    def velocity_in_world(self) -> np.ndarray:
        """Its velocity now [m/s] (a copy)."""
        return self._v.copy()

    @property
    def state(self) -> DroneTruth:
        """Ground truth now."""
        roll, pitch = self._tilt()
        return DroneTruth(
            t=self._t,
            position_in_world=self._p.copy(),
            yaw_in_world=self._yaw,
            velocity_in_world=self._v.copy(),
            yaw_rate=self._r,
            roll=roll,
            pitch=pitch,
            flying=self.flying,
            armed=self.armed,
        )

    def truth_record(self) -> dict:
        """The drone's entry of ``/sim/truth``'s ``drones`` (plain data, no noise drawn):
        its true position, yaw, velocity, flying, battery and its odometry's position."""
        return {
            "name": self.name,
            "position": self._p.tolist(),
            "yaw": self._yaw,
            "velocity": self._v.tolist(),
            "flying": self.flying,
            "battery": float(self.battery),
            "odometry_position": self._odo.position.tolist(),
        }

    def odometry(self) -> tuple[np.ndarray, float, np.ndarray]:
        """The drone's own estimate in ``odom``: position [m], yaw [rad], velocity [m/s].

        Reading it draws no random numbers (the noise is drawn in :meth:`step`).
        """
        odo = self._odo
        velocity = odo.scale * rotate_by_yaw(self._R0_T @ self._v, odo.heading_error)
        if self.flying:
            velocity = velocity + odo.velocity_noise
        yaw = math.remainder(self._yaw - self._yaw0 + odo.heading_error, 2.0 * math.pi)
        return odo.position.copy(), yaw, velocity

    def transform_camera_to_world_at(self, t: float) -> np.ndarray:
        """Optical camera pose (4x4) at time ``t`` [s], from the recorded history.

        Linear interpolation between recorded steps (yaw along the shorter way);
        times before the history's start give its first entry.
        """
        h = self.history
        if t >= h[-1][0]:
            s = h[-1]
        elif t <= h[0][0]:
            s = h[0]
        else:
            lo, hi = 0, len(h) - 1
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if h[mid][0] <= t:
                    lo = mid
                else:
                    hi = mid
            a, b = h[lo], h[hi]
            w = (t - a[0]) / (b[0] - a[0])
            yaw = a[4] + w * math.remainder(b[4] - a[4], 2.0 * math.pi)
            s = (
                t,
                *(a[k] + w * (b[k] - a[k]) for k in (1, 2, 3)),
                yaw,
                *(a[k] + w * (b[k] - a[k]) for k in (5, 6)),
            )
        T = np.eye(4)
        T[:3, :3] = rotation_from_yaw_tilt(s[4], s[5], s[6])
        T[:3, 3] = s[1:4]
        return T @ self.config.transform_camera_to_body
