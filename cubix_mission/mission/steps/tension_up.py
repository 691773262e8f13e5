"""``tension_up``: wind the wires at a low tension until they are taut."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.mission.context import RunContext
from cubix_mission.mission.steps.base import Step, StepFailure, StepParams, StepStatus
from cubix_mission.mission.steps.checks import unattached_wires
from cubix_mission.mission.steps.parsing import ParseContext, all_set, wire_list
from cubix_mission.yamlio import Reader

__all__ = ["TensionUpStep"]


@dataclass(frozen=True)
class TensionUpParams(StepParams):
    """Attributes:
    wires: the wires to wind.
    tension: winding tension [N], within the tension range.
    settle_speed: a wire slower than this is still [m/s].
    settle_time: every wire still this long means taut [s].
    max_reel_in: a wire reeling in more has lost its anchor [m].
    damping: wire-speed damping while winding [N s/m].
    """

    wires: tuple[str, ...]
    tension: float
    settle_speed: float
    settle_time: float
    max_reel_in: float
    damping: float

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> TensionUpParams | None:
        wires = wire_list(p, ctx)
        tension = p.number("tension", 10.0, lo=ctx.f_min, hi=ctx.f_max, unit="N")
        settle_speed = p.number("settle_speed", 0.003, lo=0.0, lo_open=True, hi=1.0, unit="m/s")
        settle_time = p.number("settle_time", 0.5, lo=0.0, lo_open=True, hi=600.0, unit="s")
        max_reel_in = p.number("max_reel_in", 1.0, lo=0.0, lo_open=True, hi=10.0, unit="m")
        damping = p.number("damping", 100.0, lo=0.0, hi=1000.0, unit="N s/m")
        values = (wires, tension, settle_speed, settle_time, max_reel_in, damping)
        if not all_set(*values):
            return None
        return cls(tuple(wires), tension, settle_speed, settle_time, max_reel_in, damping)


class TensionUpStep(Step):
    """Wind the named wires at a low tension until taut.

    Succeeds when every wire's length has stopped changing (|speed| below
    ``settle_speed`` for ``settle_time``); fails when a wire reels in more than
    ``max_reel_in`` (its anchor did not hold).
    """

    kind = "tension_up"
    Params = TensionUpParams
    params: TensionUpParams
    default_timeout = 30.0
    drives_body = True

    def least_duration(self) -> float:
        return self.params.settle_time

    def preflight(self, plan, verdict) -> None:
        problem = unattached_wires(self.params.wires, plan.attached, self.kind)
        if problem:
            verdict.fail(problem)

    def setup(self, ctx: RunContext) -> None:
        problem = unattached_wires(self.params.wires, ctx.attached, self.kind)
        if problem:
            raise StepFailure(problem)

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        p = self.params
        ctx.set_tension_targets({w: p.tension for w in p.wires})
        # Wind against a wire-speed damping: the drum reaches only a few cm/s while the
        # wire is slack, so it does not snap the wire when it comes taut.
        self._saved_damping = ctx.set_tension_damping(p.damping)
        self._winches = [ctx.mission.wire(w).winch for w in p.wires]
        self._l0 = ctx.state.wire_lengths[self._winches].copy()
        self._still_since: float | None = None

    def stop(self, ctx: RunContext, status: StepStatus) -> None:
        ctx.set_tension_damping(self._saved_damping)

    def shift_time(self, dt: float) -> None:
        super().shift_time(dt)
        if self._still_since is not None:
            self._still_since += dt

    def update(self, ctx: RunContext) -> StepStatus:
        p = self.params
        speeds = np.abs(ctx.state.wire_speeds[self._winches])
        reeled = self._l0 - ctx.state.wire_lengths[self._winches]
        if np.any(reeled > p.max_reel_in):
            i = int(np.argmax(reeled))
            return self.fail(
                f"wire {p.wires[i]} reeled in {reeled[i]:.2f} m without becoming taut "
                f"(limit {p.max_reel_in} m): its anchor did not hold"
            )
        now = ctx.clock.now()
        if np.all(speeds < p.settle_speed) and self.elapsed(ctx) > 0.2:
            if self._still_since is None:
                self._still_since = now
            elif now - self._still_since >= p.settle_time:
                ctx.taut.update(p.wires)
                self._calibrate_deployed(ctx)
                return self.succeed(
                    f"{len(self._winches)} wires taut at {p.tension:.0f} N; "
                    f"reeled in {', '.join(f'{x:.3f}' for x in reeled)} m"
                )
        else:
            self._still_since = None
        return StepStatus.RUNNING

    def _calibrate_deployed(self, ctx: RunContext) -> None:
        """A wire a drone wrapped round a pillar is paid out beyond its anchor (the loop):
        once taut, its encoder length minus the exit-to-anchor distance is that part."""
        s = ctx.state
        for name in self.params.wires:
            if name in ctx.deployed and name in ctx.attached:
                wire = ctx.attached[name]
                exit_w = (
                    s.rotation @ ctx.robot.exit_points_in_body[wire.winch] + s.position_in_world
                )
                geometric = float(np.linalg.norm(wire.anchor_position - exit_w))
                ctx.length_offsets[name] = float(s.wire_lengths[wire.winch]) - geometric
