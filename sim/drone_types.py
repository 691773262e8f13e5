"""Configuration and truth types of the simulated drones (:mod:`sim.drones`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cubix_mission.constants import GRAVITY
from cubix_mission.errors import ConfigError
from cubix_mission.spatial import matrix_from_rpy
from drone.camera_model import TRANSFORM_CAMERA_TO_CAMERA_FLU

__all__ = ["GRAVITY", "SimDroneConfig", "DroneTruth", "rotation_from_yaw_tilt"]


@dataclass(frozen=True)
class SimDroneConfig:
    """Response, limits, disturbances, odometry and camera mount of a simulated drone (SI).

    Defaults are Tello-EDU-like; the response values are assumptions.

    Attributes:
        mass: [kg] (Tello EDU with prop guards and the 5 g anchor: 0.092 kg).
        tau: velocity-loop time constant [s].
        tau_yaw: yaw-rate time constant [s].
        disturbance_tau: time the velocity loop's integrator needs to take up a
            steady external force [s].
        max_speed_xy, max_speed_z: speed limits of the command [m/s].
        max_acceleration: thrust acceleration limit [m/s^2] (a 25 deg tilt is 4.6).
        max_yaw_rate: [rad/s].
        hover_height: height above the ground after takeoff [m].
        takeoff_speed, land_speed: automatic climb and descent speeds [m/s].
        command_timeout: hover when no command came for this long [s].
        flight_time: battery endurance while armed [s] (13 min).
        gust_sigma: 1-sigma gust acceleration per horizontal axis [m/s^2]
            (vertical: half of it).
        gust_time_constant: correlation time of the gusts [s].
        odometry_heading_drift: heading random walk [rad/sqrt(s)] while flying.
        odometry_distance_drift: position random walk per travelled distance
            [m/sqrt(m)].
        odometry_time_drift: position random walk per time flown [m/sqrt(s)].
        odometry_scale_error: 1-sigma scale error of the odometry [-] (drawn once).
        odometry_velocity_noise: white velocity noise [m/s].
        camera_position_in_body: camera optical centre in FLU body [m].
        camera_pitch: camera tilt below the body's x axis [rad].
        step: integration step when the world steps the drone [s].
    """

    mass: float = 0.092
    tau: float = 0.25
    tau_yaw: float = 0.15
    disturbance_tau: float = 0.4
    max_speed_xy: float = 1.5
    max_speed_z: float = 1.0
    max_acceleration: float = 4.5
    max_yaw_rate: float = math.radians(100.0)
    hover_height: float = 0.8
    takeoff_speed: float = 0.6
    land_speed: float = 0.5
    command_timeout: float = 0.5
    flight_time: float = 13.0 * 60.0
    gust_sigma: float = 0.15
    gust_time_constant: float = 1.5
    odometry_heading_drift: float = math.radians(0.3)
    odometry_distance_drift: float = 0.01
    odometry_time_drift: float = 0.002
    odometry_scale_error: float = 0.01
    odometry_velocity_noise: float = 0.01
    camera_position_in_body: tuple[float, float, float] = (0.05, 0.0, 0.0)
    camera_pitch: float = 0.0
    step: float = 0.010

    def __post_init__(self) -> None:
        positive = (
            "mass",
            "tau",
            "tau_yaw",
            "disturbance_tau",
            "max_speed_xy",
            "max_speed_z",
            "max_acceleration",
            "max_yaw_rate",
            "hover_height",
            "takeoff_speed",
            "land_speed",
            "command_timeout",
            "flight_time",
            "gust_time_constant",
            "step",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"SimDroneConfig.{name} must be finite and > 0, got {value}")
        for name in (
            "gust_sigma",
            "odometry_heading_drift",
            "odometry_distance_drift",
            "odometry_time_drift",
            "odometry_scale_error",
            "odometry_velocity_noise",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"SimDroneConfig.{name} must be finite and >= 0, got {value}")
        if len(self.camera_position_in_body) != 3:
            raise ConfigError("SimDroneConfig.camera_position_in_body must be 3 numbers [m]")

    @property
    def transform_camera_to_body(self) -> np.ndarray:
        """Optical camera frame (x right, y down, z forward) -> FLU body, 4x4."""
        c, s = math.cos(self.camera_pitch), math.sin(self.camera_pitch)
        T = np.eye(4)
        T[:3, :3] = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # Ry(pitch)
        T[:3, 3] = self.camera_position_in_body
        return T @ TRANSFORM_CAMERA_TO_CAMERA_FLU


@dataclass(frozen=True)
class DroneTruth:
    """Ground truth of a drone at time ``t`` (world frame, z up).

    Attributes:
        t: simulated time [s].
        position_in_world: drone centre [m], (3,).
        yaw_in_world: heading about world z, counter-clockwise [rad].
        velocity_in_world: [m/s], (3,).
        yaw_rate: [rad/s].
        roll, pitch: tilt [rad] (FLU: roll about x, pitch about y, positive pitch
            nose down); body -> world is ``Rz(yaw) Ry(pitch) Rx(roll)``.
        flying: airborne.
        armed: motors armed.
    """

    t: float
    position_in_world: np.ndarray
    yaw_in_world: float
    velocity_in_world: np.ndarray
    yaw_rate: float
    roll: float
    pitch: float
    flying: bool = False
    armed: bool = False

    @property
    def transform_body_to_world(self) -> np.ndarray:
        """FLU body pose (4x4) with the tilt."""
        T = np.eye(4)
        T[:3, :3] = rotation_from_yaw_tilt(self.yaw_in_world, self.roll, self.pitch)
        T[:3, 3] = self.position_in_world
        return T


def rotation_from_yaw_tilt(yaw: float, roll: float, pitch: float) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (3x3): :func:`cubix_mission.spatial.matrix_from_rpy`."""
    return matrix_from_rpy((roll, pitch, yaw))
