"""``SimRobot``: the :class:`cubix_mission.interfaces.RobotBackend` of the simulator.

The controller sees the simulated body only as it would see hardware: the pose
and twist come from the tracking-camera odometry (delivered samples, with their
noise, drift and latency), run through the robot-side odometry pipeline of
:mod:`cubix_mission.odometry` (camera -> body centre with the lever-arm term,
filterpy Kalman filter, prediction to the current time, which also compensates
the camera's latency); the wire lengths and speeds come from the motor
encoders, the currents from the current sensors. Nothing in
:meth:`SimRobot.read` comes from the world's truth. ``filter_odometry=False``
uses the latest raw sample instead (measured: 1.04 mm vs 0.83 mm RMS tracking
on a 0.45 m lift with the filter).

The odometry frame is the camera's pose at start-up; the backend places it in
the world from the start pose it was created with (as a mission's known start
state would on hardware).
"""

from __future__ import annotations

import numpy as np

from cubix_mission.interfaces import RobotState, WinchCommand, WinchMode
from cubix_mission.odometry import OdometryFilter, body_from_camera
from cubix_mission.spatial import quat_xyzw_from_matrix
from sim.wires import SimError
from sim.world import SimWorld

__all__ = ["SimRobot"]

_MODES = {int(mode) for mode in WinchMode}


class SimRobot:
    """The simulated CubiX body as a robot backend.

    Args:
        world: the world it lives in (also the run's clock).
    """

    def __init__(self, world: SimWorld, filter_odometry: bool = True) -> None:
        self.world = world
        self.num_winches = world.num_winches
        self._last_sample = None
        self._last_body = None
        self.filter = (
            OdometryFilter(world.robot.transform_camera_to_body, world.transform_odom_to_world)
            if filter_odometry
            else None
        )

    def read(self) -> RobotState:
        """Latest sensor state: odometry (never truth), encoders, measured currents."""
        w = self.world
        now = w.now()
        sample = w.odometry.latest(now)
        if sample is None:  # not reachable: the start-up sample is available at t = 0
            raise SimError("no odometry sample yet")
        if sample is not self._last_sample:
            # The camera delivers at 200 Hz; process each sample once, not every tick.
            self._last_sample = sample
            if self.filter is not None:
                self.filter.update(sample)
            else:
                self._last_body = body_from_camera(
                    sample, w.robot.transform_camera_to_body, w.transform_odom_to_world
                )
        if self.filter is not None:
            est = self.filter.estimate(now)
            T, v, omega = (
                est.transform_body_to_world,
                est.linear_velocity_in_world,
                est.angular_velocity_in_world,
            )
        else:
            T, v, omega = self._last_body
        age = now - sample.t
        lengths, speeds = w.encoder_readings()
        return RobotState(
            t=now,
            position_in_world=T[:3, 3].copy(),
            quat_xyzw=quat_xyzw_from_matrix(T[:3, :3]),
            linear_velocity_in_world=v.copy(),
            angular_velocity_in_world=omega.copy(),
            wire_lengths=lengths,
            wire_speeds=speeds,
            winch_currents=w.current_sensor.measure(w.winches.currents),
            odometry_ok=bool(age <= w.odometry_config.timeout),
            odometry_age=float(age),
        )

    def command(self, cmd: WinchCommand) -> None:
        """Apply a winch command from the next physics step; it holds until replaced.

        Raises:
            SimError: wrong array sizes, non-finite currents, unknown modes or a
                negative payout tension.
        """
        m = self.num_winches
        currents = np.asarray(cmd.currents, dtype=float)
        modes = np.asarray(cmd.modes)
        if currents.shape != (m,) or modes.shape != (m,):
            raise SimError(
                f"WinchCommand needs {m} currents and {m} modes, got shapes "
                f"{currents.shape} and {modes.shape}"
            )
        if not np.all(np.isfinite(currents)):
            raise SimError(f"WinchCommand currents must be finite [A], got {currents.tolist()}")
        bad = [int(v) for v in modes.tolist() if int(v) not in _MODES]
        if bad or not np.all(modes == modes.astype(np.int64)):
            raise SimError(
                f"unknown winch mode(s) {bad or modes.tolist()}; "
                f"valid: {sorted((int(m_), m_.name) for m_ in WinchMode)}"
            )
        payout = float(cmd.payout_tension)
        if not (payout >= 0.0 and np.isfinite(payout)):
            raise SimError(f"payout_tension must be a finite tension >= 0 [N], got {payout}")
        self.world.set_winch_command(currents, modes.astype(np.int64), payout)
