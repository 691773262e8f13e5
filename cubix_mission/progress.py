"""What a run shows while it runs: step lines, a progress bar, or NDJSON events.

The executor calls a :class:`RunObserver` (``Executor(..., observer=...)``): at each
step transition (nested steps of a ``parallel`` group included) and once per mission
tick. The two observers here are what ``cubix-mission run`` prints
(:class:`TerminalProgress`) and what ``run --json`` writes (:class:`JsonEvents`);
docs/cli.md describes both outputs. An observer never raises into the control loop:
a write that fails (a closed pipe) stops its output, not the run.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from typing import IO, TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:  # the executor imports this module: no import of the mission package here
    from cubix_mission.mission.model import Mission, StepSpec

__all__ = [
    "StepEvent",
    "RunObserver",
    "planned_step_duration",
    "EtaTracker",
    "TerminalProgress",
    "JsonEvents",
]

#: terminal updates (the progress bar) per second of wall time at most [Hz]
BAR_RATE_HZ = 10.0
BAR_WIDTH = 24
#: run time before the real-time factor is shown [s]
RTF_AFTER = 1.0
#: events that end a step
END_STATUSES = ("succeeded", "failed", "aborted")


@dataclass(frozen=True, slots=True)
class StepEvent:
    """One step transition, as written to ``/mission/step`` (plus its nesting depth).

    Attributes:
        t: run time [s].
        index: position of the step in its list (top level, or its ``parallel`` group).
        name, kind: the step's name and kind.
        status: started / succeeded / failed / aborted / retrying.
        message: detail, empty if none.
        attempt: attempt number (of the top-level step), 1 for the first try.
        parent: index of the enclosing ``parallel`` group, None at the top level.
        depth: 0 at the top level, 1 inside a group, ...
    """

    t: float
    index: int
    name: str
    kind: str
    status: str
    message: str
    attempt: int
    parent: int | None = None
    depth: int = 0

    def record(self) -> dict[str, Any]:
        """The ``/mission/step`` message of this event (``parent`` only when nested)."""
        out = asdict(self)
        del out["depth"]
        if self.parent is None:
            del out["parent"]
        return out


class RunObserver(Protocol):
    """Told about the run as it happens. Methods must be cheap and must not raise."""

    def on_step(self, event: StepEvent) -> None:
        """A step (or a nested step) started, ended or will be retried."""

    def on_tick(self, t: float) -> None:
        """A mission tick ended at run time ``t`` [s] (100 Hz of run time)."""

    def on_fault(self, fault: Any) -> None:
        """A fault was recorded (:class:`cubix_mission.mission.context.Fault`)."""


def planned_step_duration(spec: StepSpec) -> float | None:
    """Run time a step is planned to take [s]: move ``duration + settle``, tension
    ``ramp + hold``, hold ``duration``, a group its longest child; None (unknown) for
    the other kinds (taking up slack, drone flights, ...)."""
    p = spec.params
    if spec.kind == "move":
        return p["duration"] + p["settle"]
    if spec.kind == "tension":
        return p["ramp"] + p["hold"]
    if spec.kind == "hold":
        return p["duration"]
    if spec.kind == "parallel":
        children = [planned_step_duration(c) for c in spec.children]
        return None if None in children else max(children, default=0.0)
    if spec.kind in ("attach_anchor", "attach_payload", "release_payload"):
        return 0.0  # done in one tick
    return None


class EtaTracker:
    """Run time left by the plan, from the top-level step events."""

    def __init__(self, mission: Mission) -> None:
        self.planned = [planned_step_duration(s) for s in mission.steps]
        known = [d for d in self.planned if d is not None]
        self.total = sum(known)
        self.current = -1
        self.current_start = 0.0

    def on_step(self, event: StepEvent) -> None:
        if event.depth == 0 and event.status == "started":
            self.current, self.current_start = event.index, event.t

    def remaining(self, t: float) -> tuple[float, bool]:
        """``(seconds, exact)``: planned run time left [s]; ``exact`` is False when a
        step of unknown duration is still to come (the seconds are a lower bound)."""
        left, exact = 0.0, True
        for i in range(max(self.current, 0), len(self.planned)):
            d = self.planned[i]
            if d is None:
                exact = False
                continue
            left += max(0.0, d - (t - self.current_start)) if i == self.current else d
        return left, exact

    def fraction(self, t: float) -> float:
        """Share of the planned run time done, 0..1."""
        if self.total <= 0:
            return 0.0
        return min(1.0, max(0.0, 1.0 - self.remaining(t)[0] / self.total))


def _fmt_eta(left: float, exact: bool, rtf: float) -> str:
    if not exact and left == 0.0:
        return "eta ?"
    bound = "" if exact else ">"
    wall = f" (~{left / rtf:.1f} s wall)" if math.isfinite(rtf) and rtf > 0 else ""
    return f"eta {bound}{left:.1f} s sim{wall}"


class TerminalProgress:
    """Human progress: a line per step transition and per fault, as they happen; on a
    terminal also a progress bar, redrawn at most :data:`BAR_RATE_HZ` times a second.

    Args:
        mission: the mission (planned durations, step names).
        stream: where to write (stdout by default).
        bar: draw the bar; None: if ``stream`` is a terminal.
    """

    def __init__(self, mission: Mission, stream: IO[str] | None = None, bar: bool | None = None):
        self.stream = stream if stream is not None else sys.stdout
        self.eta = EtaTracker(mission)
        self.bar = _isatty(self.stream) if bar is None else bar
        self.wall0 = time.perf_counter()
        self.t0: float | None = None
        self._next_draw = 0.0
        self._bar_shown = False
        self._name = ""
        self._broken = False
        #: faults reported so far
        self.faults_seen = 0
        #: (parent, index, depth) -> run time the step started [s]
        self._starts: dict[tuple, float] = {}

    def rtf(self, t: float) -> float:
        """Real-time factor so far: run time over wall time since the first step started;
        NaN (unknown) for the first :data:`RTF_AFTER` of run time, which the loading of
        the compiled core dominates."""
        wall = time.perf_counter() - self.wall0
        if self.t0 is None or wall <= 0 or t - self.t0 < RTF_AFTER:
            return math.nan
        return (t - self.t0) / wall

    def on_step(self, event: StepEvent) -> None:
        if self.t0 is None:
            self.t0, self.wall0 = event.t, time.perf_counter()
        self.eta.on_step(event)
        if event.depth == 0 and event.status == "started":
            self._name = event.name
        rtf = self.rtf(event.t)
        left, exact = self.eta.remaining(event.t)
        index = f"{event.index:>3}" if event.parent is None else f"{event.parent}.{event.index}"
        indent = "    " * event.depth
        dur = ""
        if event.status in END_STATUSES:
            dur = f"{event.t - self._start_of(event):7.2f} s"
        rtf_text = f"{rtf:5.1f}x" if math.isfinite(rtf) else "   --"
        msg = f"  {event.message}" if event.message else ""
        self._line(
            f"t={event.t:7.2f} s {indent}[{event.status:>9}] {index} "
            f"{event.name:<{max(8, 24 - len(indent))}} "
            f"{dur:>9}  rtf {rtf_text}  {_fmt_eta(left, exact, rtf)}{msg}"
        )
        self._remember(event)

    def _start_of(self, event: StepEvent) -> float:
        return self._starts.get((event.parent, event.index, event.depth), event.t)

    def _remember(self, event: StepEvent) -> None:
        if event.status == "started":
            self._starts[(event.parent, event.index, event.depth)] = event.t

    def on_fault(self, fault: Any) -> None:
        self.faults_seen += 1
        self._line(f"t={fault.t:7.2f} s fault {fault.kind} ({fault.source}): {fault.message}")

    def on_tick(self, t: float) -> None:
        if not self.bar or self._broken:
            return
        now = time.perf_counter()
        if now < self._next_draw:
            return
        self._next_draw = now + 1.0 / BAR_RATE_HZ
        frac = self.eta.fraction(t)
        filled = int(round(frac * BAR_WIDTH))
        rtf = self.rtf(t)
        left, exact = self.eta.remaining(t)
        text = (
            f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {frac * 100:3.0f}%  t={t:.1f} s  "
            f"{_fmt_eta(left, exact, rtf)}  {self._name}"
        )
        self._write(f"\r\x1b[K{text}")
        self._bar_shown = True

    def close(self) -> None:
        """Clear the progress bar (before the summary)."""
        if self._bar_shown:
            self._write("\r\x1b[K")
            self._bar_shown = False

    def _line(self, text: str) -> None:
        prefix = "\r\x1b[K" if self._bar_shown else ""
        self._bar_shown = False
        self._next_draw = 0.0  # redraw the bar under the new line at the next tick
        self._write(f"{prefix}{text}\n")

    def _write(self, text: str) -> None:
        if self._broken:
            return
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # the reader went away: the run goes on
            self._broken = True


def _isatty(stream: IO[str]) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class JsonEvents:
    """``run --json``: one JSON object per line on ``stream`` (docs/cli.md)."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self._broken = False
        #: faults reported so far
        self.faults_seen = 0

    def emit(self, event: str, **fields: Any) -> None:
        if self._broken:
            return
        try:
            self.stream.write(json.dumps({"event": event, **fields}, default=_plain) + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            self._broken = True

    def on_step(self, event: StepEvent) -> None:
        self.emit("step", **event.record())

    def on_tick(self, t: float) -> None:
        pass

    def on_fault(self, fault: Any) -> None:
        self.faults_seen += 1
        self.emit(
            "fault",
            t=fault.t,
            kind=fault.kind,
            source=fault.source,
            severity=fault.severity,
            message=fault.message,
            data=fault.data,
        )


def _plain(value: Any) -> Any:
    """JSON for what ``json`` does not know (numpy scalars and arrays, paths)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)
