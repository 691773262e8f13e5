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

import math
from typing import Any

import numpy as np
from numba import njit

from cubix_mission.interfaces import RobotState, WinchCommand, WinchMode
from cubix_mission.mission.cycle import DONE, NOT_SUPPORTED, PHYSICS_EVENT
from cubix_mission.odometry import OdometryFilter
from cubix_mission.odometry_kernels import BODY_SIZE, compute_body_from_camera, filter_params
from cubix_mission.spatial import invert_transform
from cubix_mission.winch import paid_out_from_encoder
from sim.control_cycle import control_cycle
from sim.sensors import NOISE_PER_SAMPLE
from sim.winches import P_CAPACITY, P_MODEL_GROWTH, P_RADIUS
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
        self._body = np.zeros(BODY_SIZE)  # body state in the kernels' layout
        # the last reading (read() and run_control_ticks() keep it here)
        self._age = 0.0
        self._lengths = np.zeros(self.num_winches)
        self._rates = np.zeros(self.num_winches)
        self._currents = np.zeros(self.num_winches)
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
        self._age = now - float(sample[0])
        self._read_encoders()
        self._currents = w.current_sensor.measure(w.winches.currents)
        return self._state(now)

    def _state(self, now: float) -> RobotState:
        """The :class:`RobotState` of the last reading (kept in this backend's arrays)."""
        b = self._body.copy()  # one allocation; the state's vectors are views of it
        return RobotState(
            t=now,
            position_in_world=b[0:3],
            quat_xyzw=b[18:22],
            linear_velocity_in_world=b[12:15],
            angular_velocity_in_world=b[15:18],
            wire_lengths=self._lengths.copy(),
            wire_speeds=self._rates.copy(),
            winch_currents=self._currents.copy(),
            odometry_ok=self._age <= self.world.odometry_config.timeout,
            odometry_age=self._age,
        )

    def _steps_to_drones(self, n: int) -> int:
        """How many of the next ``n`` steps run before the drones' next step, that one
        included (the drone fleet, its cameras and the wire wraps step in Python after
        every ``fleet.step`` world steps: :meth:`_drones_after_batch`)."""
        fleet = self.world._fleet
        if fleet is None or not fleet.drones:
            return n
        every = fleet._every
        return min(n, every - self.world._k % every)

    def _drones_after_batch(self) -> None:
        """The drone step that follows the batch's last world step, as
        :meth:`sim.world.SimWorld.step` takes it after that step's physics, and the
        encoders read again after it (a wire caught or let go round a pillar moves its
        length between the free wire and the encoder offset), so the state is
        :meth:`read`'s after a Python step to the bit. The odometry sample and the
        measured currents of that step do not depend on the drones. (A batch that stops
        there for Python, ``NEEDS_PYTHON``, ran the next tick's controller on the
        encoders read before the drone step; they differ from those after it only when
        the step catches or lets go a wire, and then by rounding.)"""
        w = self.world
        fleet = w._fleet
        if fleet is None or not fleet.due(w._k):
            return
        fleet.step()
        self._read_encoders()

    def _read_encoders(self) -> None:
        """Paid-out lengths and rates from the encoders, through the driver's drum law
        (the description's)."""
        w = self.world
        self._lengths, self._rates = w.encoder_readings()
        k = w.winches.kernel_params
        paid_out_from_encoder(
            self._lengths, self._rates, k[P_RADIUS], k[P_MODEL_GROWTH], k[P_CAPACITY]
        )

    def _quiet_steps(self, n: int) -> int:
        """How many of the next ``n`` steps no pre-step hook acts at (a hook without
        ``quiet_until`` may act at any step)."""
        w = self.world
        horizon = math.inf
        for hook in w.pre_step_hooks:
            quiet_until = getattr(hook, "quiet_until", None)
            if quiet_until is None:
                return 0
            horizon = min(horizon, quiet_until(w._k * w.dt))
        if horizon == math.inf:
            return n
        # the hook runs at step j with t = j dt and acts once t >= horizon - 1e-12
        first_active = math.ceil((horizon - 1e-12) / w.dt - 1e-9)
        return max(0, first_active - w._k)

    def run_control_ticks(self, program: Any, n: int) -> tuple[int, int, int, RobotState | None]:
        """Run up to ``n`` control ticks of ``program`` in one compiled call
        (:func:`sim.control_cycle.control_cycle`; ``program`` is a
        :class:`cubix_mission.mission.cycle.CycleProgram`).

        Returns:
            ``(ticks, code, kernel_code, state)``: the ticks completed (fewer than
            ``n`` with ``DONE`` when a fault hook acts at the next step), the
            :mod:`sim.control_cycle` stop code (``NOT_SUPPORTED``: nothing ran, the
            world needs its Python step: a fault hook acting now, substeps,
            a falling payload; a paced world waits for the wall clock after the
            batch), the controller kernel's code for
            ``NEEDS_PYTHON``, and the state read after the last completed tick (None if
            none ran).
        """
        w = self.world
        n = min(n, self._quiet_steps(n), self._steps_to_drones(n))
        if (
            n <= 0
            or w.substeps != 1
            or self.filter is None
            or any(not box.resting for box in w.payloads.values())
        ):
            return 0, NOT_SUPPORTED, 0, None
        disturbances = w.disturbances
        if disturbances.active:  # batches end where the wind and jumps update
            n = min(n, disturbances.steps_to_next(w._k))
            if disturbances.due(w._k):
                disturbances.update(w)
        w._apply_model_scale()
        odometry, current = w.odometry, w.current_sensor
        odometry.noise.reserve(NOISE_PER_SAMPLE * (n // w._odometry_every + 1))
        current.block.reserve(self.num_winches * n)
        measured = np.array([self._age, float(self._sample_number)])
        first_kick = np.array([w._first_kick])
        enabled = np.array([odometry.enabled])
        program.monitor[2] = w.odometry_config.timeout
        if program.payout_winches.size:
            w.winches.payout_tension = program.payout_tension
        phys = w._integrator.kernel_arrays()
        odo = (
            odometry.params, odometry.state, odometry.noise.values, odometry.noise.cursor,
            odometry.queue_times, odometry.queue_samples, odometry.queue_index,
            odometry.latest_array, enabled,
        )  # fmt: skip
        f = self.filter
        done, code, kernel_code = 0, DONE, 0
        while done < n:
            ticks, code, kernel_code = control_cycle(
                n - done, program.mode, w._k, w.dt, w._odometry_every, program.pose,
                program.tension, program.winch_index, program.payout_winches,
                program.reference, program.trajectory, program.use_trajectory, program.ramps,
                program.monitor, phys, w._L0_previous, first_kick, odo, (f.state, f.params),
                self._body, measured, w.encoder_offsets, w.encoders.resolution,
                self._lengths, self._rates, current.noise, current.block.values,
                current.block.cursor, self._currents,
            )  # fmt: skip
            w._k += ticks
            w._now = w._k * w.dt
            done += ticks
            if code != PHYSICS_EVENT:
                break
            w._record_events(kernel_code, w._now)
        w._first_kick = bool(first_kick[0])
        self._age = float(measured[0])
        self._sample_number = int(measured[1])
        if done:
            self._drones_after_batch()
        if done and w.real_time_pacing > 0.0:
            w._pace()  # the batch ran at once: wait for the wall clock
        return done, code, kernel_code, (self._state(w._now) if done else None)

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
