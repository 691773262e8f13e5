"""``SimRobot``: the :class:`cubix_mission.interfaces.RobotBackend` of the simulator.

The controller sees the simulated body only as it would see hardware: the pose
and twist come from the tracking-camera odometry (delivered samples, with their
noise, drift and latency), run through the robot-side odometry pipeline of
:mod:`cubix_mission.odometry` (camera -> body centre with the lever-arm term,
constant-velocity Kalman filter, prediction to the current time, which also
compensates the camera's latency); the wire lengths and speeds come from the
motor encoders, the currents from the current sensors. Nothing in
:meth:`SimRobot.read` comes from the world's truth. ``filter_odometry=False``
uses the latest raw sample instead (measured: 1.04 mm vs 0.83 mm RMS tracking
on a 0.45 m lift with the filter).

Per tick, :meth:`SimRobot.read` runs compiled kernels on arrays (delivery of
the latency queue, one filter update per new sample, the prediction) and
allocates only the :class:`~cubix_mission.interfaces.RobotState`;
:meth:`SimRobot.command` checks a well-formed command in one compiled pass and
builds error messages only for a bad one.

The odometry frame is the camera's pose at start-up; the backend places it in
the world from the start pose it was created with (as a mission's known start
state would on hardware).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cubix_mission.interfaces import RobotState, WinchCommand, WinchMode
from cubix_mission.odometry import OdometryFilter
from cubix_mission.odometry_kernels import BODY_SIZE, compute_body_from_camera, filter_params
from cubix_mission.spatial import invert_transform
from sim.wires import SimError
from sim.world import SimWorld

__all__ = ["SimRobot"]

_MODES = {int(mode) for mode in WinchMode}
_MODE_MIN, _MODE_MAX = min(_MODES), max(_MODES)
if len(_MODES) != _MODE_MAX - _MODE_MIN + 1:  # the compiled check needs a range
    raise RuntimeError(f"WinchMode values must be consecutive, got {sorted(_MODES)}")


@njit(cache=True)
def _command_is_valid(currents, modes, payout_tension, mode_min, mode_max):
    """Finite currents, known modes and a finite payout tension >= 0 (integer modes)."""
    for i in range(currents.shape[0]):
        if not np.isfinite(currents[i]) or modes[i] < mode_min or modes[i] > mode_max:
            return False
    return payout_tension >= 0.0 and np.isfinite(payout_tension)


class SimRobot:
    """The simulated CubiX body as a robot backend.

    Args:
        world: the world it lives in (also the run's clock).
        filter_odometry: run the odometry filter (else the latest raw sample).
    """

    def __init__(self, world: SimWorld, filter_odometry: bool = True) -> None:
        self.world = world
        self.num_winches = world.num_winches
        self._sample_number = 0  # the odometry delivery processed last
        self._body = np.empty(BODY_SIZE)  # body state in the kernels' layout
        T_cb = world.robot.transform_camera_to_body
        self.filter = (
            OdometryFilter(T_cb, world.transform_odom_to_world) if filter_odometry else None
        )
        # raw path: the mounting in the kernels' layout (noises unused)
        self._mounting = filter_params(
            invert_transform(T_cb), world.transform_odom_to_world, (1.0,) * 6, True, 1, 1, 1, 1
        )

    def read(self) -> RobotState:
        """Latest sensor state: odometry (never truth), encoders, measured currents."""
        w = self.world
        now = w.now()
        odometry = w.odometry
        number = odometry.poll(now)
        if number == 0:  # not reachable: the start-up sample is available at t = 0
            raise SimError("no odometry sample yet")
        sample = odometry.latest_array
        body = self._body
        if number != self._sample_number:
            # The camera delivers at 200 Hz; process each sample once, not every tick.
            self._sample_number = number
            if self.filter is not None:
                self.filter.update_from_array(sample)
            else:
                compute_body_from_camera(sample, self._mounting, body)
        if self.filter is not None:
            self.filter.estimate_into(now, body)
        age = now - float(sample[0])
        lengths, speeds = w.encoder_readings()
        b = body.copy()  # one allocation; the state's vectors are views of it
        return RobotState(
            t=now,
            position_in_world=b[0:3],
            quat_xyzw=b[18:22],
            linear_velocity_in_world=b[12:15],
            angular_velocity_in_world=b[15:18],
            wire_lengths=lengths,
            wire_speeds=speeds,
            winch_currents=w.current_sensor.measure(w.winches.currents),
            odometry_ok=age <= w.odometry_config.timeout,
            odometry_age=age,
        )

    def command(self, cmd: WinchCommand) -> None:
        """Apply a winch command from the next physics step; it holds until replaced.

        Raises:
            SimError: wrong array sizes, non-finite currents, unknown modes or a
                negative payout tension.
        """
        m = self.num_winches
        currents, modes, payout = cmd.currents, cmd.modes, cmd.payout_tension
        if (
            type(currents) is np.ndarray
            and type(modes) is np.ndarray
            and currents.shape == (m,)
            and modes.shape == (m,)
            and currents.dtype == np.float64
            and modes.dtype == np.int64
            and type(payout) in (float, int, np.float64)
            and _command_is_valid(currents, modes, payout, _MODE_MIN, _MODE_MAX)
        ):
            self.world.set_winch_command(currents, modes, payout)
            return
        self._command_checked(cmd)

    def _command_checked(self, cmd: WinchCommand) -> None:
        """The general path: convert, validate with messages, apply."""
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
