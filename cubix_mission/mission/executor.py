"""Mission executor: sequences the steps, runs the control loop, logs everything.

Two rates (docs/architecture.md). The **mission layer** ticks at
:data:`MISSION_RATE_HZ` (100 Hz): drones' guidance, the active step's
``update``, the slower safety monitors and the telemetry. Each mission tick
runs a **control cycle** of ``rate_hz / MISSION_RATE_HZ`` control ticks (10 at
the default 1 kHz): sample the references at the tick's time (the step's
trajectory, tension ramps), compute and send the winch command, check the
per-tick monitors (stale odometry, unrealisable wrench), and
``clock.sleep_until`` the next tick (on the simulator this advances physics),
then read the backend. A backend that can run a whole cycle in one compiled
call (the simulator, ``run_control_cycle``) does; otherwise the executor runs
the ticks one by one, with the same results. Each step has a timeout and an ``on_failure`` policy
(abort, continue, retry N times). A stop request (SIGINT/SIGTERM) ends the
current step and puts the robot in its safe state: all drums braked, which
holds a suspended robot on its wires and keeps a grounded one in place.
"""

from __future__ import annotations

import enum
import logging
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cubix_mission.errors import CubixError
from cubix_mission.interfaces import Clock, RobotBackend, WinchCommand, WinchMode
from cubix_mission.mission import drone_steps  # noqa: F401 - registers the drone step kinds
from cubix_mission.mission.context import ControlMode, Fault, RunContext, Site
from cubix_mission.mission.drones import DroneRuntime, create_drone_links
from cubix_mission.mission.model import Mission, OnFailure, StepSpec
from cubix_mission.mission.steps import Step, StepFailure, StepStatus, build_step
from cubix_mission.mission.telemetry import Telemetry
from cubix_mission.spatial import log_so3
from cubix_mission.tension import TensionStatus

__all__ = ["MISSION_RATE_HZ", "RunOutcome", "RunResult", "SafetyLimits", "Executor"]

log = logging.getLogger(__name__)

#: Rate of the mission layer: steps, slow monitors, telemetry [Hz].
MISSION_RATE_HZ = 100.0


def control_ticks_per_cycle(rate_hz: float, state_rate_hz: float) -> int:
    """Control ticks per mission tick: ``rate_hz / 100`` (at least 1), and no more than
    one cycle per ``/cubix/state`` sample so the log keeps its configured rate."""
    n = max(1, int(round(rate_hz / MISSION_RATE_HZ)))
    if state_rate_hz > 0:
        n = min(n, max(1, int(rate_hz // state_rate_hz)))
    return n


class RunOutcome(enum.Enum):
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    STOPPED = "stopped"  #: interrupted by the operator (SIGINT/SIGTERM)


@dataclass
class RunResult:
    outcome: RunOutcome
    message: str
    duration: float
    steps: list[dict[str, Any]] = field(default_factory=list)
    faults: list[Fault] = field(default_factory=list)
    control_step_us: list[float] = field(default_factory=list)
    wall_time: float = 0.0


@dataclass(frozen=True)
class SafetyLimits:
    """Runtime monitor thresholds.

    Attributes:
        residual_force: residual force that counts as "wrench not realised" [N].
        residual_time: how long it may persist before the step fails [s].
        length_tolerance: allowed mismatch of a taut wire's encoder length and its
            geometric length from odometry [m] ...
        length_tolerance_rel: ... plus this fraction of the length.
        tracking_error, tracking_angle, tracking_time: pose error [m], [rad] that,
            held for ``tracking_time`` [s] under pose control, is a fault.
        current_shortfall, current_time: a winch whose measured current stays more
            than max(shortfall [A], 30 %) below its command for ``current_time`` [s].
        clamp_time: a commanded current held at the driver limit this long [s].
    """

    residual_force: float = 2.0
    residual_time: float = 0.5
    length_tolerance: float = 0.05
    length_tolerance_rel: float = 0.02
    tracking_error: float = 0.03
    tracking_angle: float = 0.0873
    tracking_time: float = 1.0
    current_shortfall: float = 0.3
    current_time: float = 0.25
    clamp_time: float = 0.5


class Executor:
    """Runs a :class:`Mission` on a backend.

    Args:
        mission: the loaded mission.
        backend: the robot.
        clock: time source (the simulator world in simulation).
        site: wire/payload actions (the world in simulation).
        telemetry: logging sink (None: no log).
        drones: drone name -> :class:`drone.link.DroneLink`; None builds the mission's
            links by type (:func:`cubix_mission.mission.drones.create_drone_links`, with
            ``site`` as the world).
        truth: callable returning ground truth (simulation only) or None.
    """

    def __init__(
        self,
        mission: Mission,
        backend: RobotBackend,
        clock: Clock,
        site: Site | None = None,
        telemetry: Telemetry | None = None,
        limits: SafetyLimits | None = None,
        drones: dict | None = None,
    ) -> None:
        self.mission = mission
        self.ctx = RunContext(mission, backend, clock, site)
        #: drone name -> DroneLink (built by type: cubix_mission.mission.drones); None
        #: builds the mission's drones' links with the site as the world
        if drones is None and mission.drones:
            drones = create_drone_links(mission, site)
        for name, link in (drones or {}).items():
            self.ctx.drones[name] = DroneRuntime(mission.drone(name), link)
        self.telemetry = telemetry
        self.limits = limits or SafetyLimits()
        self.dt = 1.0 / mission.control.rate_hz
        self._residual_since: float | None = None
        self._since: dict[str, float] = {}
        self._short_flags = np.zeros(mission.robot.num_winches, dtype=bool)
        #: control ticks per mission tick (see the module docstring)
        self.cycle_ticks = control_ticks_per_cycle(
            mission.control.rate_hz, mission.log.state_rate_hz
        )
        self._timing: list[float] = []
        #: a failure that ends the run whatever the step's policy (the log cannot be written)
        self._fatal: str | None = None

    def request_stop(self, reason: str) -> None:
        """Ask the run to stop safely at the next tick (signal-handler safe)."""
        self.ctx.stop_requested = reason

    def emergency_brake(self, reason: str) -> None:
        """Brake every winch now, without the safe stop's hold (a second stop signal),
        and record why; never raises."""
        ctx = self.ctx
        ctx.safe_stopped = True
        ctx.brake()
        self._send_brake()
        ctx.fault("safe_stop", "executor", f"emergency brake (all winches braked): {reason}")
        if self.telemetry is not None:
            try:
                self.telemetry.tick(ctx, ctx.last_command, force=True)
            except Exception as e:  # noqa: BLE001 - the log may be what failed
                log.error("could not log the emergency brake: %s", e)

    # -- main loop -------------------------------------------------------------------------
    def run(self) -> RunResult:
        ctx = self.ctx
        wall0 = time.perf_counter()
        t0 = ctx.clock.now()
        ctx.state = ctx.backend.read()
        self._next_tick = t0
        records: list[dict[str, Any]] = []
        outcome, message = RunOutcome.SUCCEEDED, "all steps succeeded"
        steps = self.mission.steps
        if not self._connect_drones():
            outcome, message = RunOutcome.FAILED, "a drone link did not connect"
            steps = ()
        for spec in steps:
            try:
                status = self._run_with_policy(spec, records)
            except Exception as e:  # noqa: BLE001 - a bug must still end in the safe state
                detail = traceback.format_exc()
                log.error("internal error in step %s:\n%s", spec.name, detail)
                ctx.fault(
                    "internal_error",
                    spec.name,
                    f"{type(e).__name__}: {e}",
                    severity="fatal",
                    traceback=detail,
                )
                outcome = RunOutcome.FAILED
                message = f"internal error in step {spec.name}: {type(e).__name__}: {e}"
                records.append(
                    {
                        "index": spec.index,
                        "name": spec.name,
                        "kind": spec.kind,
                        "status": "failed",
                        "message": message,
                        "attempt": 1,
                        "t_start": ctx.clock.now(),
                        "t_end": ctx.clock.now(),
                    }
                )
                break
            if self._fatal is not None:
                outcome, message = RunOutcome.FAILED, self._fatal
                break
            if ctx.stop_requested:
                outcome, message = RunOutcome.STOPPED, f"stopped: {ctx.stop_requested}"
                break
            if status is StepStatus.FAILED and spec.on_failure is not OnFailure.CONTINUE:
                outcome = RunOutcome.FAILED
                message = f"step {spec.name} failed: {records[-1]['message']}"
                break
            if ctx.clock.now() - t0 > self.mission.max_duration:
                ctx.fault(
                    "mission_timeout",
                    "executor",
                    f"mission ran longer than max_duration {self.mission.max_duration} s",
                )
                outcome, message = RunOutcome.FAILED, "mission exceeded max_duration"
                break
        if outcome is RunOutcome.SUCCEEDED:
            # a finished mission keeps its last mode briefly so the log shows the end state
            try:
                self._hold_for(0.2)
            except Exception as e:  # noqa: BLE001 - still ends in the safe state
                outcome, message = RunOutcome.FAILED, f"internal error after the last step: {e}"
        if outcome is RunOutcome.SUCCEEDED and self._fatal is not None:
            outcome, message = RunOutcome.FAILED, self._fatal
        if outcome is not RunOutcome.SUCCEEDED:
            self._safe_stop(message)
        if any(r["status"] == "failed" for r in records) and outcome is RunOutcome.SUCCEEDED:
            message = "all required steps succeeded (some failures were allowed to continue)"
        for rt in ctx.drones.values():
            try:
                rt.close()
            except Exception as e:  # noqa: BLE001 - the run is over; report, don't raise
                log.error("closing drone %s: %s", rt.name, e)
        return RunResult(
            outcome,
            message,
            ctx.clock.now() - t0,
            records,
            list(ctx.faults),
            self._timing,
            time.perf_counter() - wall0,
        )

    def _run_with_policy(self, spec: StepSpec, records: list) -> StepStatus:
        attempts = 1 + (spec.retries if spec.on_failure is OnFailure.RETRY else 0)
        status = StepStatus.FAILED
        for attempt in range(1, attempts + 1):
            status, message, t_begin = self._run_step(spec, attempt)
            records.append(
                {
                    "index": spec.index,
                    "name": spec.name,
                    "kind": spec.kind,
                    "status": status.value,
                    "message": message,
                    "attempt": attempt,
                    "t_start": t_begin,
                    "t_end": self.ctx.clock.now(),
                }
            )
            if status is StepStatus.SUCCEEDED or self.ctx.stop_requested:
                break
            if attempt < attempts:
                self._step_event(spec, "retrying", message, attempt)
        return status

    def _run_step(self, spec: StepSpec, attempt: int) -> tuple[StepStatus, str, float]:
        ctx = self.ctx
        step = build_step(spec)
        t_begin = ctx.clock.now()
        self._step_event(spec, "started", "", attempt)
        try:
            step.setup(ctx)
            step.start(ctx)
        except StepFailure as e:
            self._step_event(spec, "failed", str(e), attempt)
            return StepStatus.FAILED, str(e), t_begin
        deadline = t_begin + spec.timeout
        status = StepStatus.RUNNING
        while status is StepStatus.RUNNING:
            if ctx.stop_requested:
                step.message = f"aborted: {ctx.stop_requested}"
                status = StepStatus.FAILED
                break
            status = step.update(ctx)
            fault = self._tick(step)
            if status is StepStatus.RUNNING and fault is not None:
                step.message = fault.message
                status = StepStatus.FAILED
            if status is StepStatus.RUNNING and ctx.clock.now() > deadline:
                step.message = f"timed out after {spec.timeout:.1f} s"
                ctx.fault("step_timeout", spec.name, step.message)
                status = StepStatus.FAILED
        step.stop(ctx)
        label = "aborted" if ctx.stop_requested else status.value
        self._step_event(spec, label, step.message, attempt)
        return status, step.message, t_begin

    def _tick(self, step: Step | None) -> Fault | None:
        """One mission tick: drones, a control cycle, the slow monitors, telemetry."""
        ctx = self.ctx
        if ctx.drones:
            self._service_drones()
        fault = self._control_cycle(self.cycle_ticks)
        slow = self._monitor_slow(ctx.last_command)
        if slow is not None:
            ctx.brake()
            fault = fault or slow
        if self.telemetry is not None:
            try:
                self.telemetry.tick(ctx, ctx.last_command)
            except Exception as e:  # noqa: BLE001 - a full disk must not take the robot down
                fault = fault or self._log_failed(e)
        return fault

    def _log_failed(self, error: Exception) -> Fault:
        """The log cannot be written (disk full, I/O error): stop logging, stop the robot.
        The fault is kept in the run result; the log is closed best-effort by its owner."""
        self.telemetry = None
        message = f"log write failed: {type(error).__name__}: {error}"
        self._fatal = self._fatal or message
        log.error("%s; stopping the robot", message)
        self.ctx.brake()
        return self.ctx.fault("log_write_failed", "log", message, severity="fatal")

    def _control_cycle(self, n: int) -> Fault | None:
        """``n`` control ticks; returns the first fault a per-tick monitor raised (the
        robot is braked from that tick on)."""
        fault = None
        for _ in range(n):
            f = self._control_tick()
            fault = fault or f
        return fault

    def _control_tick(self) -> Fault | None:
        ctx = self.ctx
        state = ctx.state
        ctx.advance_references(ctx.clock.now())
        c0 = time.perf_counter()
        cmd = ctx.command(state)
        ctx.last_control_us = (time.perf_counter() - c0) * 1e6
        self._timing.append(ctx.last_control_us)
        fault = self._monitor_fast(cmd)
        if fault is not None:
            ctx.brake()
            cmd = WinchCommand.hold(ctx.robot.num_winches)
            ctx.last_command = cmd
        ctx.backend.command(cmd)
        self._next_tick += self.dt
        ctx.clock.sleep_until(self._next_tick)
        ctx.state = ctx.backend.read()
        return fault

    def _hold_for(self, duration: float) -> None:
        end = self.ctx.clock.now() + duration
        while self.ctx.clock.now() < end:
            self._tick(None)

    def _safe_stop(self, reason: str) -> None:
        """Brake every drum, carried wires included, tell the drones to hover, and keep
        logging for a moment so the log shows the result.

        It cannot fail: the brake command goes to the backend first and directly; an
        exception while holding (a backend that cannot read, a broken log) ends the
        hold with the drums braked and is recorded, never raised."""
        ctx = self.ctx
        ctx.safe_stopped = True
        ctx.brake()
        self._send_brake()
        for rt in ctx.drones.values():
            try:
                rt.pilot.fly(None)  # drones hover where they are (their wires tether them)
            except Exception as e:  # noqa: BLE001 - the winches are braked already
                log.error("drone %s did not take the hover command: %s", rt.name, e)
        ctx.fault(
            "safe_stop",
            "executor",
            f"safe stop (all winches braked): {reason}",
            severity="warning" if ctx.stop_requested else "error",
        )
        try:
            self._hold_for(0.5)
        except Exception as e:  # noqa: BLE001 - e.g. a non-finite state after a huge gust
            self._send_brake()
            log.error("error while holding the safe stop: %s", e)
            ctx.fault(
                "safe_stop_error",
                "executor",
                f"error while holding the safe stop (winches braked): {type(e).__name__}: {e}",
            )
            if self.telemetry is not None:
                try:
                    self.telemetry.tick(ctx, ctx.last_command, force=True)
                except Exception as e2:  # noqa: BLE001
                    self._log_failed(e2)

    def _send_brake(self) -> None:
        """Command every winch braked, straight to the backend (best effort)."""
        ctx = self.ctx
        cmd = WinchCommand.hold(ctx.robot.num_winches)
        try:
            ctx.backend.command(cmd)
            ctx.last_command = cmd
        except Exception as e:  # noqa: BLE001 - nothing more can be done from here
            log.critical("the brake command was refused by the backend: %s", e)

    # -- monitors ------------------------------------------------------------------------------
    def _monitor_fast(self, cmd: WinchCommand) -> Fault | None:
        """The monitors of every control tick: stale odometry under pose control, and a
        reference wrench the wires cannot realise for ``residual_time``."""
        ctx = self.ctx
        now = ctx.clock.now()
        lim = self.limits
        state = ctx.state
        if not state.odometry_ok and ctx.mode is ControlMode.POSE:
            return ctx.fault(
                "odometry_lost",
                "odometry",
                f"odometry stale for {state.odometry_age:.3f} s during pose control",
            )
        out = cmd.info.get("control")
        if ctx.mode is ControlMode.POSE and out is not None and out.tension is not None:
            sol = out.tension
            if sol.status is not TensionStatus.OPTIMAL and sol.residual_force > lim.residual_force:
                if self._residual_since is None:
                    self._residual_since = now
                elif now - self._residual_since > lim.residual_time:
                    self._residual_since = None
                    high = [ctx.layout.names[i] for i in np.nonzero(sol.saturated_high)[0]]
                    return ctx.fault(
                        "wrench_unreachable",
                        "tension",
                        f"reference wrench not realisable for {lim.residual_time} s: residual "
                        f"{sol.residual_force:.1f} N; wires on f_max: {', '.join(high) or 'none'}",
                        residual=sol.residual.tolist(),
                    )
            else:
                self._residual_since = None
        return None

    def _monitor_slow(self, cmd: WinchCommand | None) -> Fault | None:
        """The monitors of the mission rate (their thresholds are tenths of a second):
        tracking, currents, clamped currents, wire lengths; ``cmd`` is the last command
        sent, the one the state just read responded to."""
        ctx = self.ctx
        if cmd is None:
            return None
        now = ctx.clock.now()
        fault = (
            self._check_tracking(now)
            or self._check_currents(cmd, now)
            or self._check_clamp(cmd, now)
        )
        if fault is None and ctx.taut and ctx.mode in (ControlMode.POSE, ControlMode.TENSION):
            fault = self._check_wire_lengths(ctx.state)
        return fault

    def _persisting(self, key: str, condition: bool, now: float, limit: float) -> bool:
        """True once ``condition`` has held for ``limit`` seconds (then re-armed)."""
        if not condition:
            self._since.pop(key, None)
            return False
        since = self._since.setdefault(key, now)
        if now - since >= limit:
            self._since.pop(key, None)
            return True
        return False

    def _check_tracking(self, now: float) -> Fault | None:
        """Pose error beyond the limits for too long while the wrench *is* realised:
        the model (mass, friction, efficiency) or the hardware does not do what the
        controller expects."""
        ctx, lim = self.ctx, self.limits
        if ctx.mode is not ControlMode.POSE or ctx.reference is None:
            self._since.pop("tracking", None)
            return None
        s = ctx.state
        err = float(np.linalg.norm(ctx.reference.position - s.position_in_world))
        ang = float(np.linalg.norm(log_so3(ctx.reference.rotation @ s.rotation.T)))
        bad = err > lim.tracking_error or ang > lim.tracking_angle
        if self._persisting("tracking", bad, now, lim.tracking_time):
            return ctx.fault(
                "tracking_lost",
                "controller",
                f"pose error {err * 1000:.0f} mm / {np.degrees(ang):.1f} deg for "
                f"{lim.tracking_time} s (limits {lim.tracking_error * 1000:.0f} mm, "
                f"{np.degrees(lim.tracking_angle):.0f} deg): model mismatch or a mechanical fault",
                position_error=err,
                angle_error=ang,
            )
        return None

    def _check_clamp(self, cmd: WinchCommand, now: float) -> Fault | None:
        """The controller asking for more current than the driver limit for too long:
        the wires are asked for more tension than the winches can give."""
        out = cmd.info.get("control")
        clamped = out is not None and out.clamped is not None and bool(np.any(out.clamped))
        if self._persisting("clamp", clamped, now, self.limits.clamp_time):
            names = [self.ctx.layout.names[i] for i in np.flatnonzero(out.clamped)]
            return self.ctx.fault(
                "current_clamped",
                "controller",
                f"motor current clamped to the driver limit for {self.limits.clamp_time} s on "
                f"wires {', '.join(names)}: tension demand beyond the winches",
            )
        return None

    def _check_currents(self, last: WinchCommand | None, now: float) -> Fault | None:
        """A motor that cannot follow its commanded current (driver saturation,
        supply sag): measured current short of the command for too long."""
        ctx, lim = self.ctx, self.limits
        if last is None or ctx.mode is ControlMode.BRAKE:
            return None
        measured = np.abs(ctx.state.winch_currents)
        commanded = np.abs(last.currents)
        current_mode = last.modes == int(WinchMode.CURRENT)
        short = current_mode & (
            measured < commanded - np.maximum(lim.current_shortfall, 0.3 * commanded)
        )
        for w in np.flatnonzero(short | self._short_flags):
            key = f"current{w}"
            if self._persisting(key, bool(short[w]), now, lim.current_time):
                return ctx.fault(
                    "motor_saturation",
                    f"winch {w}",
                    f"winch {w} delivers {measured[w]:.2f} A of {commanded[w]:.2f} A commanded "
                    f"for {lim.current_time} s: driver or motor saturated",
                    winch=int(w),
                    measured=float(measured[w]),
                    commanded=float(commanded[w]),
                )
        self._short_flags = short
        return None

    def _check_wire_lengths(self, state) -> Fault | None:
        """Compare each taut wire's encoder length with the exit-to-anchor distance
        seen by odometry. An intact taut wire is shorter by only its stretch
        (f / EA, < 1 % at f_max); much longer means slack, much shorter means the
        drum reeled in wire the anchor no longer holds (broken wire, slipped anchor)."""
        ctx = self.ctx
        lim = self.limits
        R = state.rotation
        p = state.position_in_world
        for name in ctx.taut:
            wire = ctx.attached.get(name)
            if wire is None:
                continue
            exit_w = R @ ctx.robot.exit_points_in_body[wire.winch] + p
            geometric = float(np.linalg.norm(wire.anchor_position - exit_w))
            # a deployed wire: the part wound round the pillar is not free wire
            encoder = float(state.wire_lengths[wire.winch]) - ctx.length_offsets.get(name, 0.0)
            tol = lim.length_tolerance + lim.length_tolerance_rel * geometric
            if encoder > geometric + tol:
                return ctx.fault(
                    "wire_slack",
                    name,
                    f"wire {name} is slack: {encoder:.3f} m paid out for {geometric:.3f} m "
                    "to its anchor",
                    encoder_length=encoder,
                    geometric_length=geometric,
                )
            if encoder < geometric - tol:
                return ctx.fault(
                    "anchor_lost",
                    name,
                    f"wire {name} reeled in to {encoder:.3f} m but its anchor is {geometric:.3f} m "
                    "away: the wire broke or its anchor slipped",
                    encoder_length=encoder,
                    geometric_length=geometric,
                )
        return None

    # -- drones ------------------------------------------------------------------------------
    def _connect_drones(self) -> bool:
        ctx = self.ctx
        for rt in ctx.drones.values():
            try:
                rt.connect()
            except CubixError as e:
                ctx.fault("drone_link", f"drone/{rt.name}", f"drone {rt.name}: {e}")
                return False
        return True

    def _service_drones(self) -> None:
        """Each drone's guidance at its command rate (DroneRuntime.service)."""
        ctx = self.ctx
        now = ctx.clock.now()
        for rt in ctx.drones.values():
            try:
                rt.service(now)
            except CubixError as e:
                ctx.fault(
                    "drone_link", f"drone/{rt.name}", f"drone {rt.name}: {e}", severity="warning"
                )

    def _step_event(self, spec: StepSpec, status: str, message: str, attempt: int) -> None:
        log.info("step %s %s %s", spec.name, status, message)
        if self.telemetry is not None:
            try:
                self.telemetry.step_event(self.ctx.clock.now(), spec, status, message, attempt)
            except Exception as e:  # noqa: BLE001 - see _tick
                self._log_failed(e)
