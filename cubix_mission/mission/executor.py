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

import logging
import time
import traceback
from typing import Any

from cubix_mission.errors import CubixError
from cubix_mission.interfaces import Clock, RobotBackend, WinchCommand
from cubix_mission.mission.commands_queue import CommandQueue
from cubix_mission.mission.context import ControlMode, Fault, RunContext, Site
from cubix_mission.mission.cycle import (
    MODES,
    NEEDS_PYTHON,
    NOT_SUPPORTED,
    build_cycle_program,
    finish_cycle,
)
from cubix_mission.mission.drones import DroneRuntime, create_drone_links
from cubix_mission.mission.model import Mission, OnFailure, StepSpec
from cubix_mission.mission.monitors import SafetyLimits, SafetyMonitors
from cubix_mission.mission.pause import RunCommands
from cubix_mission.mission.result import RunOutcome, RunResult
from cubix_mission.mission.steps import ParallelStep, Step, StepFailure, StepStatus, build_step
from cubix_mission.mission.steps.policy import attempts_of, timeout_message
from cubix_mission.mission.telemetry import Telemetry
from cubix_mission.progress import RunObserver, StepEvent
from cubix_mission.tension import STATUS_FAILED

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
        observer: told of each step event, fault and mission tick as they happen
            (:class:`cubix_mission.progress.RunObserver`), or None.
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
        compiled_cycles: bool = True,
        observer: RunObserver | None = None,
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
        self.monitors = SafetyMonitors(self.ctx, self.limits)
        #: the backend's compiled control cycle, if it has one and it is wanted
        self._run_compiled = (
            getattr(backend, "run_control_ticks", None) if compiled_cycles else None
        )
        self.dt = 1.0 / mission.control.rate_hz
        #: control ticks per mission tick (see the module docstring)
        self.cycle_ticks = control_ticks_per_cycle(
            mission.control.rate_hz, mission.log.state_rate_hz
        )
        self._timing: list[float] = []
        #: a failure that ends the run whatever the step's policy (the log cannot be written)
        self._fatal: str | None = None
        self.observer = observer
        self._faults_seen = 0
        #: operator commands (pause, resume, abort, safe stop): ``commands.queue.put``
        self.commands = RunCommands(self.ctx, CommandQueue(), step_event=self._step_event)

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
        self._t0, self._ticks, self._next_tick = t0, 0, t0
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
                self._step_event(spec, "failed", message, 1)  # /mission/step ends it too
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
        self.commands.close()
        return RunResult(
            outcome,
            message,
            ctx.clock.now() - t0,
            records,
            list(ctx.faults),
            self._timing,
            time.perf_counter() - wall0,
            {name: rt.metrics.to_dict() for name, rt in ctx.drones.items()},
        )

    def _run_with_policy(self, spec: StepSpec, records: list) -> StepStatus:
        attempts = attempts_of(spec)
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
            if status is StepStatus.SUCCEEDED or self.ctx.stop_requested or self._fatal:
                break
            if attempt < attempts:
                self._step_event(spec, "retrying", message, attempt)
        return status

    def _run_step(self, spec: StepSpec, attempt: int) -> tuple[StepStatus, str, float]:
        ctx = self.ctx
        step = build_step(spec)
        if isinstance(step, ParallelStep):  # its children's events: parent, depth, attempt
            step.on_child = lambda child, status, text, parent, depth, tries: self._step_event(
                child, status, text, tries, parent=parent, depth=depth
            )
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
        commands = self.commands
        commands.begin(spec, attempt)
        while status is StepStatus.RUNNING:
            failure = commands.service(step)  # pause, resume, abort, safe stop
            if failure is not None:  # ends the run whatever the step's policy
                self._fatal = self._fatal or f"step {spec.name} failed: {failure}"
                step.message, status = failure, StepStatus.FAILED
                break
            if ctx.stop_requested:
                step.message = f"aborted: {ctx.stop_requested}"
                status = StepStatus.FAILED
                break
            if not commands.paused:
                status = step.update(ctx)
            fault = self._tick(step)  # paused: the robot holds, every monitor runs
            if status is StepStatus.RUNNING and fault is not None:
                step.message = fault.message
                status = StepStatus.FAILED
            late = ctx.clock.now() > deadline + commands.paused_time  # timeout: paused too
            if status is StepStatus.RUNNING and not commands.paused and late:
                step.message = timeout_message(spec)
                ctx.fault("step_timeout", spec.name, step.message)
                status = StepStatus.FAILED
        commands.end()
        step.stop(ctx, status)
        label = "aborted" if ctx.stop_requested else status.value
        self._step_event(spec, label, step.message, attempt)
        return status, step.message, t_begin

    def _tick(self, step: Step | None) -> Fault | None:
        """One mission tick: drones, a control cycle, the slow monitors, telemetry."""
        ctx = self.ctx
        if ctx.drones:
            self._service_drones()
        fault = self._control_cycle(self.cycle_ticks)
        slow = self.monitors.slow(ctx.last_command)
        if slow is not None:
            ctx.brake()
            fault = fault or slow
        if self.telemetry is not None:
            try:
                self.telemetry.tick(ctx, ctx.last_command)
            except Exception as e:  # noqa: BLE001 - a full disk must not take the robot down
                fault = fault or self._log_failed(e)
        if self.observer is not None:
            while self._faults_seen < len(ctx.faults):
                self._faults_seen += 1
                self.observer.on_fault(ctx.faults[self._faults_seen - 1])
            self.observer.on_tick(ctx.clock.now())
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
        robot is braked from that tick on). A backend that runs cycles compiled
        (``run_control_ticks``) runs as many of them as it can; the Python ticks
        run the rest, with the same results."""
        done, fault = 0, None
        while done < n:
            if self._run_compiled is not None:
                ticks, f = self._compiled_ticks(n - done)
                done, fault = done + ticks, fault or f
            if done < n:  # a tick only Python runs (a fault hook acting, an OSQP fallback)
                f = self._control_tick()
                done, fault = done + 1, fault or f
        return fault

    def _compiled_ticks(self, n: int) -> tuple[int, Fault | None]:
        ctx = self.ctx
        program = build_cycle_program(ctx, self.monitors)
        if program is None:
            return 0, None
        c0 = time.perf_counter()
        ticks, code, kernel_code, state = self._run_compiled(program, n)
        if code == NOT_SUPPORTED:
            return 0, None
        per_tick = (time.perf_counter() - c0) / max(1, ticks + (code == NEEDS_PYTHON))
        if ticks:
            ctx.state = state
            self._advance_ticks(ticks)
        t_last = ctx.clock.now() - (0.0 if code == NEEDS_PYTHON else self.dt)
        finish_cycle(ctx, self.monitors, program, t_last, per_tick)
        ctx.last_control_us = per_tick * 1e6
        self._timing.extend([ctx.last_control_us] * ticks)
        if code != NEEDS_PYTHON:
            return ticks, None
        # the controller ran for the next tick; Python finishes it (OSQP fallback, a
        # refused input, or the unrealisable-wrench fault)
        if program.mode == MODES[ControlMode.POSE]:
            controller = ctx.pose_controller
            if kernel_code < 0:
                controller.raise_for(kernel_code, ctx.state, ctx.reference)
            if kernel_code == STATUS_FAILED:
                controller.fall_back_to_osqp()
            cmd = controller.publish(per_tick)
            ctx.last_command = cmd
        else:
            cmd = ctx.command(ctx.state)  # raises the controller's error
        self._timing.append(ctx.last_control_us)
        return ticks + 1, self._apply_command(cmd)

    def _control_tick(self) -> Fault | None:
        ctx = self.ctx
        ctx.advance_references(ctx.clock.now())
        c0 = time.perf_counter()
        cmd = ctx.command(ctx.state)
        ctx.last_control_us = (time.perf_counter() - c0) * 1e6
        self._timing.append(ctx.last_control_us)
        return self._apply_command(cmd)

    def _apply_command(self, cmd: WinchCommand) -> Fault | None:
        """The per-tick monitors on ``cmd``, then send it (the hold command after a
        fault), advance to the next tick and read the backend."""
        ctx = self.ctx
        fault = self.monitors.fast(cmd)
        if fault is not None:
            ctx.brake()
            cmd = WinchCommand.hold(ctx.robot.num_winches)
            ctx.last_command = cmd
        ctx.backend.command(cmd)
        self._advance_ticks(1)
        ctx.clock.sleep_until(self._next_tick)
        ctx.state = ctx.backend.read()
        return fault

    def _advance_ticks(self, ticks: int) -> None:
        """Count control ticks; the next one is at ``t0 + count dt`` (no accumulated
        rounding, so compiled and Python ticks agree on every tick's time)."""
        self._ticks += ticks
        self._next_tick = self._t0 + self._ticks * self.dt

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

    def _step_event(
        self, spec: StepSpec, status: str, message: str, attempt: int, parent=None, depth=0
    ) -> None:
        """Log a step transition and tell the observer (``parent``: the group's spec)."""
        log.info("step %s %s %s", spec.name, status, message)
        t, up = self.ctx.clock.now(), None if parent is None else parent.index
        if self.telemetry is not None:
            try:
                nested = {} if up is None else {"parent": up}  # older sinks: no parent
                self.telemetry.step_event(t, spec, status, message, attempt, **nested)
            except Exception as e:  # noqa: BLE001 - see _tick
                self._log_failed(e)
        if self.observer is not None:
            event = (t, spec.index, spec.name, spec.kind, status, message, attempt, up, depth)
            self.observer.on_step(StepEvent(*event))
