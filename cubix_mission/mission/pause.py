"""Pause, resume, abort and safe stop of a running mission (the executor's side).

The executor calls :meth:`RunCommands.service` at every mission tick of a step
(100 Hz) with the step that runs. It drains the :class:`CommandQueue`, answers each
command and logs it on ``/mission/command``:

- ``pause``: the step is no longer updated, the robot holds: under pose control the
  reference stays where it was sampled last, with zero velocity (the trajectory is
  set aside); under direct tension the tensions of that tick are held (the ramps are
  set aside); braked drums stay braked; a drone flying for the step (``deploy_anchor``,
  ``release_anchor``, alone or in a ``parallel`` group) hovers where it is, its
  flight set aside (:meth:`Step.pause`). Every safety monitor keeps running (the
  control cycle, the slow monitors, the telemetry go on). Refused while a drone
  takes off or lands (:meth:`Step.pause_refusal`), when no step runs, or when
  already paused. On a simulated
  world (a :class:`~cubix_mission.interfaces.PacedClock`) the pause is paced at real
  time, so it lasts on the wall clock what it lasts in run time. ``/mission/step``
  gets a ``paused`` event.
- ``resume``: the step goes on where it was: its time anchors (its start, its
  trajectory's start, its ramps' ``t0``, its timers, a drone's flight clocks;
  :meth:`Step.resume`) and its timeout move by the pause's length; a hovering drone
  takes up its flight again. ``/mission/step`` gets ``resumed``.
- ``abort``: the operator's stop (as Ctrl-C): the step ends ``aborted``, the run
  safe-stops, outcome ``stopped`` (exit 130).
- ``safe_stop``: the step fails, the run safe-stops whatever the step's policy,
  outcome ``failed`` (exit 1).

A pause longer than ``pause_limit`` [s] of run time ends the same way as
``safe_stop``, with a ``pause_limit`` fault saying so.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from cubix_mission.interfaces import PacedClock
from cubix_mission.mission.commands_queue import COMMANDS, Command, CommandQueue
from cubix_mission.mission.context import ControlMode, RunContext
from cubix_mission.mission.steps import Step
from cubix_mission.schemas import topics
from cubix_mission.trajectory import Reference

__all__ = ["RunCommands", "DEFAULT_PAUSE_LIMIT", "pause_refusal"]

log = logging.getLogger(__name__)

#: longest pause before the run safe-stops [s] (``run --pause-limit``)
DEFAULT_PAUSE_LIMIT = 60.0


def pause_refusal(step: Step | None) -> str | None:
    """Why ``step`` cannot be paused now, or None (:meth:`Step.pause_refusal`)."""
    if step is None:
        return "no step is running"
    return step.pause_refusal()


def _hold_reference(ref: Any) -> Reference:
    """``ref``'s pose with zero velocity and acceleration (a pose to hold)."""
    zero = np.zeros(3)
    return Reference(
        float(ref.t),
        np.array(ref.position, float),
        np.array(ref.rotation, float),
        zero.copy(),
        zero.copy(),
        zero.copy(),
        zero.copy(),
    )


class RunCommands:
    """The executor's command handling (module docstring).

    Args:
        ctx: the run.
        queue: where the commands arrive.
        pause_limit: longest pause [s] before the run safe-stops.
        step_event: ``(spec, status, message, attempt)``: the executor's step event
            (``/mission/step`` and the observer).
    """

    def __init__(
        self,
        ctx: RunContext,
        queue: CommandQueue,
        pause_limit: float = DEFAULT_PAUSE_LIMIT,
        step_event: Callable[..., None] | None = None,
    ) -> None:
        self.ctx = ctx
        self.queue = queue
        self.pause_limit = float(pause_limit)
        self.step_event = step_event
        self.paused_since: float | None = None
        #: run time paused in the current step so far [s] (moves its deadline)
        self.paused_time = 0.0
        self._spec = None
        self._attempt = 1
        self._saved: dict[str, Any] = {}

    @property
    def paused(self) -> bool:
        return self.paused_since is not None

    def begin(self, spec: Any, attempt: int) -> None:
        """A step attempt starts (its pause time starts at 0)."""
        self._spec, self._attempt, self.paused_time = spec, attempt, 0.0

    def end(self) -> None:
        """The attempt ended (also while paused: it failed or was stopped)."""
        if self.paused:
            self._unpace()
            self.paused_since = None
            self._saved = {}
        self._spec = None

    def close(self, reason: str = "the run has ended") -> None:
        """Refuse what is still queued and all later commands."""
        for command in self.queue.close(reason):
            self._answer(command, False, reason)

    # -- the tick --------------------------------------------------------------------------
    def service(self, step: Step | None) -> str | None:
        """Take the queued commands; returns why the run must safe-stop now (a
        ``safe_stop`` command, a pause past its limit), else None."""
        failure = None
        for command in self.queue.drain():
            failure = self._handle(command, step) or failure
        if failure is None and self.paused:
            held = self.ctx.clock.now() - self.paused_since
            if held > self.pause_limit:
                failure = (
                    f"paused for {held:.1f} s, longer than the pause limit "
                    f"{self.pause_limit:g} s: safe stop"
                )
                self.ctx.fault("pause_limit", "executor", failure, pause_s=held)
        return failure

    def _handle(self, command: Command, step: Step | None) -> str | None:
        name, ctx = command.name, self.ctx
        if name not in COMMANDS:
            self._answer(command, False, f"unknown command (choices: {', '.join(COMMANDS)})")
            return None
        if name == "abort":
            if ctx.stop_requested:
                self._answer(command, False, f"already stopping: {ctx.stop_requested}")
                return None
            ctx.stop_requested = f"abort from {command.source}"
            self._answer(command, True, "aborting: safe stop")
            return None
        if name == "safe_stop":
            self._answer(command, True, "safe stop")
            return f"safe stop commanded from {command.source}"
        if name == "pause":
            why = "already paused" if self.paused else pause_refusal(step)
            if why is None and ctx.stop_requested:
                why = f"stopping: {ctx.stop_requested}"
            if why is not None:
                self._answer(command, False, why)
                return None
            self._pause(step)
            self._answer(command, True, f"paused {step.spec.name}")
            self._event("paused", f"from {command.source}")
            return None
        # resume
        if not self.paused or step is None:
            self._answer(command, False, "not paused")
            return None
        held = self._resume(step)
        self._answer(command, True, f"resumed {step.spec.name} after {held:.2f} s")
        self._event("resumed", f"from {command.source} after {held:.2f} s")
        return None

    # -- holding -----------------------------------------------------------------------------
    def _pause(self, step: Step) -> None:
        ctx = self.ctx
        self.paused_since = ctx.clock.now()
        self._saved = {"source": None, "ramps": {}}
        step.pause(ctx)  # what the step drives beyond the references (drones hover)
        if ctx.mode is ControlMode.POSE and ctx.reference is not None:
            self._saved["source"] = ctx.reference_source
            ctx.reference_source = None
            ctx.reference = _hold_reference(ctx.reference)
        elif ctx.mode is ControlMode.TENSION and ctx.tension_ramps:
            ctx.advance_references(self.paused_since)  # the targets of this tick, held
            self._saved["ramps"] = dict(ctx.tension_ramps)
            ctx.tension_ramps.clear()
        self._pace()

    def _resume(self, step: Step) -> float:
        ctx, saved = self.ctx, self._saved
        now = ctx.clock.now()
        held = now - self.paused_since
        step.resume(ctx, held)
        source = saved.get("source")
        if source is not None and ctx.mode is ControlMode.POSE:
            ctx.reference_source = source.with_start_time(source.start_time + held)
            ctx.advance_references(now)
        ramps = saved.get("ramps") or {}
        if ramps and ctx.mode is ControlMode.TENSION:
            ctx.tension_ramps.update({w: replace(r, t0=r.t0 + held) for w, r in ramps.items()})
            ctx.advance_references(now)
        self.paused_time += held
        self._unpace()  # before _saved goes: it holds the pacing to restore
        self.paused_since, self._saved = None, {}
        return held

    def _pace(self) -> None:
        clock = self.ctx.clock
        if isinstance(clock, PacedClock):
            self._saved["pacing"] = clock.real_time_pacing
            current = clock.real_time_pacing
            clock.real_time_pacing = 1.0 if current <= 0.0 else min(current, 1.0)

    def _unpace(self) -> None:
        clock = self.ctx.clock
        if "pacing" in self._saved and isinstance(clock, PacedClock):
            clock.real_time_pacing = self._saved["pacing"]

    # -- records -------------------------------------------------------------------------------
    def _event(self, status: str, message: str) -> None:
        if self.step_event is not None and self._spec is not None:
            self.step_event(self._spec, status, message, self._attempt)

    def _answer(self, command: Command, accepted: bool, message: str) -> None:
        t = self.ctx.clock.now()
        record = {
            "t": t,
            "command": command.name[:32],
            "source": command.source[:32],
            "accepted": bool(accepted),
            "message": message,
            "step": "" if self._spec is None else self._spec.name,
        }
        self.ctx.pending_messages.append((topics.COMMAND, t, record))
        log.info("command %s from %s %s: %s", command.name, command.source,
                 "accepted" if accepted else "refused", message)  # fmt: skip
        command.answer(accepted, message)
