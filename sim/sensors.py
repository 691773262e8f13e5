"""Simulated sensors: tracking-camera odometry, winch encoders, motor current.

Randomness: every sensor draws from its own generator,
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(k,)))`` with a fixed
``k`` per sensor (:data:`STREAM_ODOMETRY`, :data:`STREAM_CURRENT`), i.e. the
``k``-th child of ``default_rng(seed)``. Adding a sensor with a new ``k`` leaves
the other streams unchanged; the same seed gives bit-identical readings.

Odometry (an Intel RealSense T265-like V-SLAM camera, paper Sec. III-A) samples
the CAMERA frame (``Robot.transform_camera_to_body``) at ``rate_hz`` and reports
it in its odometry frame, which is the camera's pose at start-up, after
``latency``:

.. math::

    T^{meas}_{cam \\to odom} = N \\, D(t) \\, T_{cam \\to odom}, \\qquad
    D = (R_z(\\psi_d), p_d)

with a drift transform ``D`` whose translation and yaw are random walks
(``position_drift`` [m/sqrt(s)], ``yaw_drift`` [rad/sqrt(s)]) and a white noise
``N`` (``position_noise`` [m], ``rotation_noise`` [rad] per axis, rotation
noise applied as ``exp([n])`` in the odometry frame). The camera's linear and
angular velocity in the odometry frame are rotated by the drift yaw and get
white noise too. Defaults: 1 mm, 0.1 deg, 5 mm/s, 0.01 rad/s, drift 0.2 mm/sqrt(s)
and 0.01 deg/sqrt(s) (about 2 mm and 0.1 deg after 100 s), latency 5 ms.

Encoders: one per motor, ``counts_per_rev`` (4096) per motor revolution, so a
count is ``2 pi r / (G 4096)`` = 0.23 um of wire; the paid-out length is
reported quantised and its rate as the count difference over one step.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cubix_mission.odometry import OdometrySample
from cubix_mission.robot import WinchParams
from sim.body import cross3, rotate_by_world_rotation_vector

__all__ = [
    "STREAM_ODOMETRY",
    "STREAM_CURRENT",
    "sensor_rng",
    "OdometryConfig",
    "Odometry",
    "Encoders",
    "CurrentSensor",
]

Array = NDArray[np.float64]

STREAM_ODOMETRY = 0  #: child stream index of the odometry noise
STREAM_CURRENT = 1  #: child stream index of the current-sensor noise


def sensor_rng(seed: int, stream: int) -> np.random.Generator:
    """The generator of sensor ``stream`` for a run seed (module docstring)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))


@dataclass(frozen=True)
class OdometryConfig:
    """Tracking-camera parameters (SI; 1-sigma values per axis).

    Attributes:
        rate_hz: sample rate [Hz].
        latency: delay from measurement to availability [s].
        position_noise: white position noise [m].
        rotation_noise: white rotation noise [rad].
        linear_velocity_noise: [m/s].
        angular_velocity_noise: [rad/s].
        position_drift: random-walk intensity of the position drift [m/sqrt(s)].
        yaw_drift: random-walk intensity of the yaw drift [rad/sqrt(s)].
        timeout: a sample older than this makes ``odometry_ok`` False [s].
    """

    rate_hz: float = 200.0
    latency: float = 0.005
    position_noise: float = 0.001
    rotation_noise: float = math.radians(0.1)
    linear_velocity_noise: float = 0.005
    angular_velocity_noise: float = 0.01
    position_drift: float = 2.0e-4
    yaw_drift: float = math.radians(0.01)
    timeout: float = 0.1

    def noiseless(self) -> OdometryConfig:
        """The same timing without noise or drift (for tests and debugging)."""
        return OdometryConfig(rate_hz=self.rate_hz, latency=self.latency, position_noise=0.0,
                              rotation_noise=0.0, linear_velocity_noise=0.0,
                              angular_velocity_noise=0.0, position_drift=0.0, yaw_drift=0.0,
                              timeout=self.timeout)  # fmt: skip


class Odometry:
    """200 Hz camera odometry with noise, drift and latency (module docstring).

    Args:
        config: noise and timing.
        transform_camera_to_body: camera mount.
        transform_odom_to_world: where the odometry frame lies (the camera's
            pose at start-up).
        rng: this sensor's generator.
    """

    def __init__(
        self,
        config: OdometryConfig,
        transform_camera_to_body: Array,
        transform_odom_to_world: Array,
        rng: np.random.Generator,
    ) -> None:
        self.config = config
        self.rotation_camera_to_body = np.asarray(transform_camera_to_body)[:3, :3].copy()
        self.position_camera_in_body = np.asarray(transform_camera_to_body)[:3, 3].copy()
        self.rotation_world_to_odom = np.asarray(transform_odom_to_world)[:3, :3].T.copy()
        self.position_odom_in_world = np.asarray(transform_odom_to_world)[:3, 3].copy()
        self.rng = rng
        self.enabled = True  #: fault hook: False drops samples (tracking lost)
        self.drift_position = np.zeros(3)
        self.drift_yaw = 0.0
        self._queue: deque[tuple[float, tuple]] = deque()
        self._latest: OdometrySample | None = None
        self._last_sample_t: float | None = None

    def sample(
        self, t: float, R: Array, p: Array, v: Array, omega: Array, *, delayed: bool = True
    ) -> None:
        """Measure the camera at body state ``(R, p, v, omega)`` (world) at time ``t``.

        ``delayed=False`` makes the sample available at once (the start-up sample:
        the camera was tracking before the run began).
        """
        c = self.config
        dt = 0.0 if self._last_sample_t is None else t - self._last_sample_t
        self._last_sample_t = t
        rng = self.rng
        # Draw every number every time so the stream does not depend on `enabled`.
        noise = rng.standard_normal(16)
        if dt > 0.0:
            self.drift_position += c.position_drift * math.sqrt(dt) * noise[0:3]
            self.drift_yaw += c.yaw_drift * math.sqrt(dt) * noise[3]
        if not self.enabled:
            return
        lever = R @ self.position_camera_in_body
        Rwo = self.rotation_world_to_odom
        R_cam = Rwo @ R @ self.rotation_camera_to_body
        p_cam = Rwo @ (p + lever - self.position_odom_in_world)
        v_cam = Rwo @ (v + cross3(omega, lever))
        w_cam = Rwo @ omega
        cy, sy = math.cos(self.drift_yaw), math.sin(self.drift_yaw)
        Rd = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[:3, :3] = rotate_by_world_rotation_vector(Rd @ R_cam, c.rotation_noise * noise[4:7])
        T[:3, 3] = Rd @ p_cam + self.drift_position + c.position_noise * noise[7:10]
        raw = (
            t,
            T,
            Rd @ v_cam + c.linear_velocity_noise * noise[10:13],
            Rd @ w_cam + c.angular_velocity_noise * noise[13:16],
        )
        self._queue.append((t + c.latency if delayed else t, raw))

    def latest(self, now: float) -> OdometrySample | None:
        """The newest sample (:class:`cubix_mission.odometry.OdometrySample`) available
        at ``now``; None before the first."""
        q = self._queue
        newest = None
        while q and q[0][0] <= now + 1e-12:
            newest = q.popleft()[1]
        if newest is not None:  # build (and validate) only the sample that is read
            self._latest = OdometrySample(*newest)
        return self._latest


class Encoders:
    """Motor encoders on every winch: quantised paid-out length and its rate.

    Args:
        winch: winch parameters (drum radius, gear ratio).
        counts_per_rev: encoder counts per motor revolution.
    """

    def __init__(self, winch: WinchParams, counts_per_rev: int = 4096) -> None:
        if counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be positive, got {counts_per_rev}")
        self.resolution = 2.0 * math.pi * winch.drum_radius / (winch.gear_ratio * counts_per_rev)

    def measure(self, L0: Array, L0_previous: Array, dt: float) -> tuple[Array, Array]:
        """``(lengths [m], rates [m/s])`` from the true paid-out lengths now and one step ago."""
        counts = np.floor(L0 / self.resolution)
        previous = np.floor(L0_previous / self.resolution)
        return counts * self.resolution, (counts - previous) * (self.resolution / dt)


class CurrentSensor:
    """Motor current measurement: true current plus white noise.

    Args:
        noise: 1-sigma noise [A].
        rng: this sensor's generator.
    """

    def __init__(self, noise: float, rng: np.random.Generator) -> None:
        self.noise = noise
        self.rng = rng

    def measure(self, currents: Array) -> Array:
        return currents + self.noise * self.rng.standard_normal(currents.shape[0])
