"""What a compiled control cycle needs from the run context, and what it gives back.

A backend that can run several control ticks in one compiled call (the simulator:
``run_control_ticks(program, n)``, :func:`sim.control_cycle.control_cycle`) gets
a :class:`CycleProgram`: the control mode, the controller's kernel arrays, the
reference source (a fixed pose or the step's trajectory, packed), the tension
ramps and the per-tick monitor's state. After the call, :func:`finish_cycle`
writes the results back into the context exactly as the Python ticks would
have left it: the state, the last command, the reference, the tension targets
and the monitor's timer.

:func:`build_cycle_program` returns None when the context needs the Python
ticks: a tension solver other than the compiled one. (The backend decides for
its own side: the simulator ends a batch at each drone step and steps its drones
in Python after it.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cubix_mission import control_kernels as ck
from cubix_mission.interfaces import WinchCommand
from cubix_mission.mission.context import ControlMode, RunContext
from cubix_mission.mission.monitors import SafetyMonitors
from cubix_mission.tension import qp_work_size
from cubix_mission.trajectory import reference_from_packed
from cubix_mission.trajectory_kernel import REFERENCE_SIZE

__all__ = [
    "CycleProgram",
    "build_cycle_program",
    "finish_cycle",
    "MODES",
    "DONE",
    "PHYSICS_EVENT",
    "ODOMETRY_STALE",
    "NEEDS_PYTHON",
    "NOT_SUPPORTED",
]

Array = NDArray[np.float64]

#: Stop codes of a compiled cycle (sim.control_cycle): all ticks ran; a physics event
#: (recorded by the backend, which ran on); pose control met a stale odometry sample
#: (nothing of that tick ran); the controller ran but Python must finish the tick;
#: the backend cannot run this cycle compiled (nothing ran).
DONE, PHYSICS_EVENT, ODOMETRY_STALE, NEEDS_PYTHON, NOT_SUPPORTED = 0, 1, 2, 3, -1

#: control mode -> the cycle's mode code (sim.control_cycle.MODE_*)
MODES = {ControlMode.BRAKE: 0, ControlMode.TENSION: 1, ControlMode.POSE: 2}


@dataclass
class CycleProgram:
    """The arrays of one compiled control cycle (see :mod:`sim.control_cycle`)."""

    mode: int
    pose: tuple
    tension: tuple
    winch_index: NDArray[np.int64]
    payout_winches: NDArray[np.int64]
    payout_tension: float
    reference: Array
    trajectory: tuple
    use_trajectory: bool
    ramps: Array
    monitor: Array


def _dummies(num_winches: int) -> tuple[tuple, tuple, tuple]:
    """Kernel arguments of the right types for a controller the mode does not use."""
    params = np.zeros(ck.NUM_PARAMS)
    wires = np.zeros((ck.NUM_WIRE_ROWS, 1))
    inputs = np.zeros(ck.NUM_INPUTS + 2 * num_winches)
    wire_out = np.zeros((ck.NUM_WIRE_OUT, 1))
    flags = np.zeros((3, 1), dtype=np.bool_)
    pose = (params, wires, inputs, np.zeros(7), np.zeros(ck.NUM_OUT), wire_out, flags,
            np.zeros(qp_work_size(1)))  # fmt: skip
    tension = (params, wires, inputs, np.zeros(1), wire_out, flags)
    trajectory = (np.zeros(2), np.zeros((1, 4, 6)), np.zeros((1, 3, 3)), np.zeros((2, 12)))
    return pose, tension, trajectory


_DUMMIES: dict[int, tuple[tuple, tuple, tuple]] = {}


def _pack_reference(reference, out: Array) -> None:
    out[0:3] = reference.position
    out[3:12] = np.asarray(reference.rotation).ravel()
    out[12:15] = reference.linear_velocity
    out[15:18] = reference.angular_velocity
    out[18:21] = reference.linear_acceleration
    out[21:24] = reference.angular_acceleration


def build_cycle_program(ctx: RunContext, monitors: SafetyMonitors) -> CycleProgram | None:
    """The program of the next cycle, or None if only the Python ticks can run it."""
    n = ctx.robot.num_winches
    payout = []
    if not ctx.safe_stopped:  # as RunContext.command: carried wires pay out
        payout = [ctx.mission.wire(w).winch for w in ctx.carried if w not in ctx.attached]
    if n not in _DUMMIES:
        _DUMMIES[n] = _dummies(n)
    pose, tension, trajectory = _DUMMIES[n]
    reference = np.zeros(REFERENCE_SIZE)
    use_trajectory = False
    winch_index = np.zeros(0, dtype=np.int64)
    ramps = np.full((4, 1), math.nan)
    mode = ctx.mode
    if mode is ControlMode.POSE and ctx.pose_controller is not None:
        controller = ctx.pose_controller
        if not controller.compiled:
            return None
        pose, winch_index = controller.kernel_arrays, controller.winch_index
        _pack_reference(ctx.reference, reference)
        if ctx.reference_source is not None:
            trajectory, use_trajectory = ctx.reference_source.packed, True
    elif mode is ControlMode.TENSION and ctx.tension_controller is not None:
        controller = ctx.tension_controller
        tension, winch_index = controller.kernel_arrays, controller.winch_index
        names = ctx.layout.names
        targets = controller.targets
        ramps = np.full((4, len(names)), math.nan)
        for i, name in enumerate(names):
            targets[i] = ctx.tension_targets.get(name, ctx.f_min)
            ramp = ctx.tension_ramps.get(name)
            if ramp is not None:
                ramps[:, i] = (ramp.t0, ramp.duration, ramp.start, ramp.end)
    else:
        mode = ControlMode.BRAKE
    since = monitors.residual_since
    lim = monitors.limits
    monitor = np.array(
        [lim.residual_force, lim.residual_time, math.inf, math.nan if since is None else since]
    )
    return CycleProgram(
        MODES[mode], pose, tension, winch_index, np.array(payout, dtype=np.int64),
        ctx.payout_tension, reference, trajectory, use_trajectory, ramps, monitor,
    )  # fmt: skip


def finish_cycle(
    ctx: RunContext,
    monitors: SafetyMonitors,
    program: CycleProgram,
    t_last: float,
    tick_time: float,
) -> WinchCommand:
    """Write a cycle's results back into the context; returns the last command (also
    ``ctx.last_command``). ``t_last`` is the time of the last tick that ran [s],
    ``tick_time`` the wall time of one tick of the cycle [s]."""
    since = float(program.monitor[3])
    monitors.residual_since = None if math.isnan(since) else since
    if program.mode == MODES[ControlMode.POSE]:
        ctx.reference = reference_from_packed(program.reference, t_last)
        cmd = ctx.pose_controller.publish(tick_time)
    elif program.mode == MODES[ControlMode.TENSION]:
        controller = ctx.tension_controller
        targets = controller.targets
        for i, name in enumerate(ctx.layout.names):
            if name in ctx.tension_ramps:
                ctx.tension_targets[name] = float(targets[i])
        cmd = controller.publish()
    else:
        cmd = WinchCommand.hold(ctx.robot.num_winches)
    if program.payout_winches.size:
        ctx.pay_out_carried(cmd)
    ctx.last_command = cmd
    return cmd
