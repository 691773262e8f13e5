"""A whole control cycle in one compiled call: sensors -> odometry -> controller ->
physics, ``n`` ticks at 1 kHz (docs/architecture.md, "two rates").

The executor's Python path runs the same kernels tick by tick (reference
sampling, :mod:`cubix_mission.control_kernels`, the winch command,
:func:`sim.physics_kernel.physics_step`, the sensors of :mod:`sim.sensors`, the
odometry filter of :mod:`cubix_mission.odometry_kernels`); this loop calls them
in the same order on the same arrays, so both give the same trajectory (tested
to 1e-9 m). It stops early, before anything Python must do:

- :data:`DONE`: all ``n`` ticks ran;
- :data:`PHYSICS_EVENT`: the tick's physics step reported an event (a wire broke,
  a drum reached an end stop, a contact began); the tick is complete, the
  caller records the events and runs on;
- :data:`ODOMETRY_STALE`: pose control with a stale odometry sample at the start
  of a tick: nothing of the tick ran (the executor's per-tick monitor will
  fault on it);
- :data:`NEEDS_PYTHON` (``events`` then holds the kernel's return code): the
  controller ran but the tick needs Python to finish it: the compiled QP did
  not converge (OSQP fallback), the kernel refused its input, or the
  unrealisable-wrench monitor fires (its fault message is built in Python).
  The command was not sent.

Signature (``m`` layout wires, ``w`` winches)::

    control_cycle(n, mode, k0, dt, odometry_every, pose, tension,
                  winch_index, payout_winches, reference, trajectory,
                  use_trajectory, ramps, monitor, phys, L0_previous, first_kick,
                  odometry, filt, body, measured, encoder_offsets,
                  encoder_resolution, lengths, rates, current_sigma,
                  current_noise, current_cursor, currents)
        -> (ticks, code, events)

- ``mode``: 0 brake, 1 direct tension, 2 pose (:data:`MODE_*`);
  ``winch_index`` (m,) the layout's winches (CURRENT), ``payout_winches`` the
  winches of wires a drone carries (PAYOUT at the world's payout tension), the
  others braked;
- ``pose`` the 8 pose-kernel arrays, ``tension`` the 6 direct-tension arrays
  (both always passed: the one of another mode is not touched);
- ``reference`` (24,) fixed pose reference (also written with the last one
  sampled), ``trajectory`` ``(knots, coefficients, rotations, holds)``;
- ``ramps`` (4, m) per layout wire ``[t0, duration, start, end]`` (``t0`` NaN:
  no ramp, the target stays);
- ``monitor`` (4,) ``[residual_force limit, residual_time, odometry timeout,
  residual_since (NaN: none)]``;
- ``phys`` the 25 world arrays after ``(h, kick, t)`` of ``physics_step``;
- ``odometry`` ``(params, state, noise, cursor, queue_times, queue_samples,
  queue_index, latest, enabled)`` of :func:`sim.sensors.odometry_sample`;
- ``filt`` ``(state, params)`` of the odometry filter; ``body`` (23,) its
  estimate; ``measured`` (2,) ``[odometry age, delivered sample count]``;
- ``encoder_offsets`` (w,) wire wound round a pillar behind an anchor (the
  encoders read free length + offset); encoder and current-sensor arrays as in
  :mod:`sim.sensors` (the caller reserves
  the noise: ``m`` current normals per tick and 16 odometry normals per sample).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cubix_mission import control_kernels as ck
from cubix_mission.mission.cycle import DONE, NEEDS_PYTHON, ODOMETRY_STALE, PHYSICS_EVENT
from cubix_mission.odometry_kernels import odometry_filter_estimate, odometry_filter_update
from cubix_mission.tension import STATUS_FAILED, STATUS_OPTIMAL
from cubix_mission.trajectory_kernel import sample_trajectory
from cubix_mission.winch import paid_out_from_encoder
from sim.physics_kernel import physics_step
from sim.sensors import current_measure, encoder_measure, odometry_deliver, odometry_sample
from sim.winches import (
    BRAKE,
    CURRENT,
    DRUM_SLIP,
    FLAG_VOLTAGE_LIMITED,
    IO_COMMANDED,
    IO_CURRENT,
    P_CAPACITY,
    P_MODEL_GROWTH,
    P_RADIUS,
    PAYOUT,
    encoder_lengths_in_place,
)

__all__ = [
    "control_cycle",
    "DONE",
    "PHYSICS_EVENT",
    "ODOMETRY_STALE",
    "NEEDS_PYTHON",
    "MODE_BRAKE",
    "MODE_TENSION",
    "MODE_POSE",
]

MODE_BRAKE, MODE_TENSION, MODE_POSE = 0, 1, 2


@njit(cache=True)
def _residual_fires(t, out, monitor):
    """The executor's unrealisable-wrench monitor (mission/monitors.py), one tick:
    True when it would fault now (the caller leaves the firing to Python)."""
    status = int(out[ck.O_STATUS])
    r0 = out[ck.O_RESIDUAL]
    r1 = out[ck.O_RESIDUAL + 1]
    r2 = out[ck.O_RESIDUAL + 2]
    if status != STATUS_OPTIMAL and math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) > monitor[0]:
        if math.isnan(monitor[3]):
            monitor[3] = t
        elif t - monitor[3] > monitor[1]:
            return True
    else:
        monitor[3] = math.nan
    return False


@njit(cache=True)
def control_cycle(  # noqa: PLR0913
    n, mode, k0, dt, odometry_every, pose, tension, winch_index, payout_winches, reference,
    trajectory, use_trajectory, ramps, monitor, phys, L0_previous, first_kick, odometry,
    filt, body, measured, encoder_offsets, encoder_resolution, lengths, rates, current_sigma,
    current_noise, current_cursor, currents,
):  # fmt: skip
    """Run up to ``n`` control ticks (module docstring)."""
    R, p, x_now, L0 = phys[0], phys[1], phys[3], phys[4]
    modes, drum, drum_io, drum_flags = phys[10], phys[11], phys[12], phys[13]
    w = modes.shape[0]
    knots, coefficients, rotations, holds = trajectory
    paid_out = np.empty(L0.shape[0])
    paid_out_previous = np.empty(L0.shape[0])
    for k in range(n):
        t = (k0 + k) * dt
        # -- references and the controller ---------------------------------------------
        if mode == MODE_POSE:
            if measured[0] > monitor[2]:
                return k, ODOMETRY_STALE, 0
            if use_trajectory:
                sample_trajectory(knots, coefficients, rotations, holds, t, reference)
            inputs = pose[2]
            for i in range(3):
                inputs[ck.I_POSITION + i] = body[i]
                inputs[ck.I_VELOCITY + i] = body[12 + i]
                inputs[ck.I_OMEGA + i] = body[15 + i]
            for i in range(4):
                inputs[ck.I_QUAT + i] = body[18 + i]
            for i in range(24):
                inputs[ck.I_REF_POSITION + i] = reference[i]
            for i in range(w):
                inputs[ck.I_WIRE_SPEEDS + i] = rates[i]
                inputs[ck.I_WIRE_SPEEDS + w + i] = lengths[i]
            code = ck.pose_control_kernel(
                pose[0], pose[1], pose[2], pose[3], pose[4], pose[5], pose[6], pose[7]
            )
            if code < 0 or code == STATUS_FAILED or _residual_fires(t, pose[4], monitor):
                return k, NEEDS_PYTHON, code
            wire_out = pose[5]
        elif mode == MODE_TENSION:
            targets = tension[3]
            for i in range(targets.shape[0]):
                if not math.isnan(ramps[0, i]):
                    a = 1.0
                    if ramps[1, i] > 0.0:
                        a = min(1.0, max(0.0, (t - ramps[0, i]) / ramps[1, i]))
                    targets[i] = (1.0 - a) * ramps[2, i] + a * ramps[3, i]
            inputs = tension[2]
            for i in range(w):
                inputs[ck.I_WIRE_SPEEDS + i] = rates[i]
                inputs[ck.I_WIRE_SPEEDS + w + i] = lengths[i]
            code = ck.direct_tension_kernel(
                tension[0], tension[1], tension[2], tension[3], tension[4], tension[5]
            )
            if code != 0:
                return k, NEEDS_PYTHON, code
            wire_out = tension[4]
        else:
            wire_out = pose[5]
        # -- the winch command (SimRobot.command -> WinchBank.set_command) -------------
        for i in range(w):
            drum_io[IO_COMMANDED, i] = 0.0
            modes[i] = BRAKE
        if mode != MODE_BRAKE:
            for j in range(winch_index.shape[0]):
                drum_io[IO_COMMANDED, winch_index[j]] = wire_out[ck.W_CURRENT, j]
                modes[winch_index[j]] = CURRENT
        for j in range(payout_winches.shape[0]):  # wires a drone carries pay out
            modes[payout_winches[j]] = PAYOUT
        if mode == MODE_BRAKE and payout_winches.shape[0] == 0:  # every drum braked
            for i in range(w):
                drum_io[IO_CURRENT:, i] = 0.0
                drum_flags[FLAG_VOLTAGE_LIMITED, i] = False
        # -- physics (SimWorld.step with one substep) ----------------------------------
        for i in range(L0.shape[0]):
            L0_previous[i] = L0[i]
        kick = 0.5 * dt if first_kick[0] else dt
        first_kick[0] = False
        now = (k0 + k + 1) * dt
        events = physics_step(dt, kick, now, *phys)
        if (k0 + k + 1) % odometry_every == 0:
            odometry_sample(
                now, R, p, x_now[0:3], x_now[3:6], True, odometry[8][0], odometry[0],
                odometry[1], odometry[2], odometry[3], odometry[4], odometry[5], odometry[6],
            )  # fmt: skip
        # -- sensors and odometry (SimRobot.read) --------------------------------------
        latest = odometry[7]
        odometry_deliver(now, odometry[4], odometry[5], odometry[6], latest)
        delivered = odometry[6][2]
        if delivered != measured[1]:
            measured[1] = delivered
            odometry_filter_update(filt[0], filt[1], latest)
        odometry_filter_estimate(filt[0], filt[1], now, body)
        measured[0] = now - latest[0]
        for i in range(L0.shape[0]):  # paid-out length: free length + wound round a pillar
            paid_out[i] = L0[i] + encoder_offsets[i]
            # (the wire that slid round a pillar this step left the offset for L0)
            paid_out_previous[i] = L0_previous[i] + encoder_offsets[i] + drum[DRUM_SLIP, i]
        encoder_lengths_in_place(paid_out, drum, phys[14])  # motor turns on a layered drum
        encoder_lengths_in_place(paid_out_previous, drum, phys[14])
        encoder_measure(paid_out, paid_out_previous, dt, encoder_resolution, lengths, rates)
        # the driver turns motor turns into wire with the description's drum law
        paid_out_from_encoder(lengths, rates, phys[14][P_RADIUS], phys[14][P_MODEL_GROWTH],
                              phys[14][P_CAPACITY])  # fmt: skip
        current_measure(drum_io[IO_CURRENT], current_sigma, current_noise, current_cursor, currents)
        if events != 0:
            return k + 1, PHYSICS_EVENT, events
    return n, DONE, 0
