"""The base of the steps that fly a flying anchor (``docs/flying-anchors.md``).

The wire's end is clipped to its drone before the run (``drones[].carries``), and
while it is not anchored its winch pays out at a low back-tension
(``control.payout_tension``). A drone step's ``update`` only watches: the executor
runs every drone's pilot at its command rate
(:class:`cubix_mission.mission.drones.DroneRuntime`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.mission.context import RunContext
from cubix_mission.mission.steps.base import Step, StepFailure, StepParams
from cubix_mission.mission.steps.parsing import ParseContext, drone_name
from cubix_mission.yamlio import Reader
from drone.estimator import TagMap

__all__ = ["DroneStep", "DroneParams", "LINK_TIMEOUT", "tag_map", "exit_point"]

#: a drone link silent this long fails the step that flies it [s]
LINK_TIMEOUT = 2.0


@dataclass(frozen=True)
class DroneParams(StepParams):
    """``drone``: the drone's name."""

    drone: str

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> DroneParams | None:
        drone = drone_name(p, ctx)
        return None if drone is None else cls(drone)


class DroneStep(Step):
    """Shared: find the drone's runtime, watch its link."""

    Params = DroneParams

    def runtime(self, ctx: RunContext):
        name = self.params.drone
        rt = ctx.drones.get(name)
        if rt is None:
            raise StepFailure(f"drone {name} has no link in this run")
        return rt

    def setup(self, ctx: RunContext) -> None:
        crash = self.runtime(ctx).crash_fault(ctx)
        if crash:
            raise StepFailure(crash)

    def link_lost(self, ctx: RunContext, rt) -> str | None:
        """Why the drone is gone: crashed (at once), or its link silent for
        ``LINK_TIMEOUT``; None while it is there."""
        crash = rt.crash_fault(ctx)
        if crash:
            return crash
        rec = rt.last
        if rec is None or rec.state.ok:
            self._silent_since = None
            return None
        now = ctx.clock.now()
        self._silent_since = getattr(self, "_silent_since", None) or now
        if now - self._silent_since > LINK_TIMEOUT:
            silent = now - self._silent_since
            return f"drone {rt.name}: link lost for {silent:.1f} s ({rec.state.message})"
        return None

    # -- pause (cubix_mission.mission.pause) -------------------------------------------------
    def pause(self, ctx: RunContext) -> None:
        """The drone hovers where it is (its flight, if any, is set aside)."""
        rt = ctx.drones.get(self.params.drone)
        if rt is not None:
            rt.pilot.fly(None)

    def resume(self, ctx: RunContext, dt: float) -> None:
        """The flight the step flies (``self.flight``) goes on where it was, its clocks
        moved by the pause."""
        super().resume(ctx, dt)
        if getattr(self, "_silent_since", None) is not None:
            self._silent_since += dt
        flight = getattr(self, "flight", None)
        rt = ctx.drones.get(self.params.drone)
        if flight is not None and rt is not None:
            flight.shift_time(dt)
            rt.pilot.fly(flight)


def tag_map(ctx: RunContext, pillar: str) -> TagMap:
    """The tag map of the mission's pillar ``pillar``."""
    return TagMap.from_pillar(next(p for p in ctx.mission.environment.pillars if p.name == pillar))


def exit_point(ctx: RunContext, winch: int) -> np.ndarray:
    """Winch ``winch``'s exit point at the measured pose [m, world]."""
    s = ctx.state
    return s.rotation @ ctx.robot.exit_points_in_body[winch] + s.position_in_world
