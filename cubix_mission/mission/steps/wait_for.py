"""``wait_for``: wait until the body has settled within bounds, for ``hold`` seconds.

Conditions (at least one; all given must hold at once):

- ``pose_error`` [m]: the body within this distance of the pose reference (the
  last ``move`` or ``hold`` target), and ``angle_error_deg`` [deg] in orientation;
- ``speed`` [m/s]: the body slower than this;
- ``wire_speed`` [m/s]: every attached wire's length changing slower than this.

It succeeds once the conditions have held for ``hold`` [s]; it never succeeds by
waiting alone, so its ``timeout`` (default 30 s) and ``on_failure`` decide what a
body that does not settle means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.mission.context import ControlMode, RunContext
from cubix_mission.mission.steps.base import Step, StepFailure, StepParams, StepStatus
from cubix_mission.mission.steps.parsing import ParseContext
from cubix_mission.spatial import log_so3
from cubix_mission.yamlio import Reader

__all__ = ["WaitForStep"]


def pose_reference_problem(attached, pose) -> str | None:
    """``pose_error`` compares with the pose reference: it needs the pose controller
    (attached wires) and a pose reference (``pose`` None: direct tension control
    drives the body)."""
    if not attached:
        return "pose_error needs the pose controller: no wires attached"
    if pose is None:
        return (
            "pose_error needs a pose reference, but direct tension control drives the "
            "body here (a move or hold before it sets one)"
        )
    return None


@dataclass(frozen=True)
class WaitForParams(StepParams):
    """Bounds (None: not checked): ``pose_error`` [m], ``angle_error`` [rad]
    (``angle_error_deg`` in YAML), ``speed`` [m/s], ``wire_speed`` [m/s]; ``hold`` [s]."""

    pose_error: float | None
    angle_error: float | None
    speed: float | None
    wire_speed: float | None
    hold: float

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> WaitForParams | None:
        pose_error = p.number("pose_error", None, lo=0.0, lo_open=True, hi=10.0, unit="m")
        angle = p.number("angle_error_deg", None, lo=0.0, lo_open=True, hi=180.0, unit="deg")
        speed = p.number("speed", None, lo=0.0, lo_open=True, hi=10.0, unit="m/s")
        wire_speed = p.number("wire_speed", None, lo=0.0, lo_open=True, hi=10.0, unit="m/s")
        hold = p.number("hold", 0.5, lo=0.0, hi=600.0, unit="s")
        if angle is not None and not p.has("pose_error"):
            p.error("angle_error_deg [deg] needs a pose_error [m] as well", "angle_error_deg")
            return None
        if pose_error is None and speed is None and wire_speed is None:
            bounds = ("pose_error", "speed", "wire_speed")
            if not any(p.has(k) and p.raw(k, None) is not None for k in bounds):
                p.error(f"expected at least one condition: {', '.join(bounds)}")
            return None  # else a condition's own problem is reported at its line
        if hold is None:
            return None
        angle_error = None if angle is None else float(np.radians(angle))
        return cls(pose_error, angle_error, speed, wire_speed, hold)


class WaitForStep(Step):
    """Wait until the conditions hold for ``hold`` seconds (module docstring)."""

    kind = "wait_for"
    Params = WaitForParams
    params: WaitForParams
    default_timeout = 30.0

    def least_duration(self) -> float:
        return self.params.hold

    def preflight(self, plan, verdict) -> None:
        if self.params.pose_error is not None:
            problem = pose_reference_problem(plan.attached, plan.pose)
            if problem:
                verdict.fail(problem)

    def setup(self, ctx: RunContext) -> None:
        if self.params.pose_error is not None:
            reference = ctx.reference if ctx.mode is ControlMode.POSE else None
            problem = pose_reference_problem(ctx.attached, reference)
            if problem:
                raise StepFailure(problem)

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        self._since: float | None = None

    def errors(self, ctx: RunContext) -> dict[str, float]:
        """Each condition's measured value, by its field name [m, rad, m/s]."""
        p, s = self.params, ctx.state
        out: dict[str, float] = {}
        if p.pose_error is not None:
            ref = ctx.reference if ctx.mode is ControlMode.POSE else None
            if ref is None:
                out["pose_error"] = float("inf")  # nothing to compare with yet
            else:
                out["pose_error"] = float(np.linalg.norm(ref.position - s.position_in_world))
                rotation_error = np.asarray(ref.rotation) @ s.rotation.T
                out["angle_error"] = float(np.linalg.norm(log_so3(rotation_error)))
        if p.speed is not None:
            out["speed"] = float(np.linalg.norm(s.linear_velocity_in_world))
        if p.wire_speed is not None:
            winches = list(ctx.layout.winches)
            speeds = np.abs(s.wire_speeds[winches]) if winches else np.zeros(0)
            out["wire_speed"] = float(speeds.max(initial=0.0))
        return out

    def shift_time(self, dt: float) -> None:
        super().shift_time(dt)
        if self._since is not None:
            self._since += dt

    def update(self, ctx: RunContext) -> StepStatus:
        p = self.params
        errors = self.errors(ctx)
        met = all(
            errors[name] <= bound
            for name, bound in (
                ("pose_error", p.pose_error),
                ("angle_error", p.angle_error),
                ("speed", p.speed),
                ("wire_speed", p.wire_speed),
            )
            if bound is not None and name in errors
        )
        now = ctx.clock.now()
        if not met:
            self._since = None
            return StepStatus.RUNNING
        if self._since is None:
            self._since = now
        if now - self._since >= p.hold:
            shown = ", ".join(f"{k} {v:.4g}" for k, v in errors.items())
            return self.succeed(f"held {p.hold:g} s within bounds ({shown})")
        return StepStatus.RUNNING
